"""The ``torch`` engine: a built graph as a planned step over a few whole tensors, for B copies at once.

Planning (once) places every signal in a state tensor (B, size), as columns:
one tensor ACC for every summed input (``.in``, ``.proj``, direct ``.J``; an
ensemble group's inputs side by side, column 0 always 0.0), one for the
functions of t and noise, one per host or constant source, node, connection
function, layer output, and per group of ensembles (one neuron kind and its
constants, at one same-step level) one each for the activities, voltages and
the kind's two extra states. Beside them: synapse outputs ``Y`` (B, ny), probe
filters ``P`` (B, np), the neuron layers' summed rates, state-space synapse
states, PES decoders (B, out, n) and traces. A step writes each tensor whole
(or adds into ACC), so it is a short list of torch ops, the same on CPU and CUDA,
following the cpu engine's semantics (nspec/targets/cpu/engine.py):

1. host values stay in their tensors until set again; functions of t and noise
   are read from a table evaluated TABLE_STEPS steps ahead;
2. ACC is zeroed and ``Y`` (last step's synapse outputs) added into it with one
   index_add: the one-step delay of a synapse;
3. level by level through the same-step graph (nspec.ir.verify.same_step_edges):
   input projections, each group's encoding (one matmul with its block-diagonal
   encoders, or a padded gather for many small ensembles) and neuron step (the
   kind's kernel, nspec/targets/torch/neurons.py), layer ops, pass-through and
   sum nodes, then the level's ``synapse: null`` connections as one dense
   matrix per provider tensor; host functions (nodes, connection functions)
   run on numpy between levels;
4. synapse inputs ``U`` are one matmul per provider tensor; lowpass states take
   y <- c y + (1 - c) u in one op, other kinds y = Cs x + Ds u, x <- A x + B u
   per group of one (kind, params) (nspec.kinds.synapses);
5. PES moves learned decoders (after this step read them);
6. probes filter and record (one gather per tensor, one update).

The copies share the network (weights, gains, initial voltages) and differ in
their host inputs and, with PES, in their learned decoders. The step is split
into segments at the host functions; each segment is a function of the state
tensors only, so ``compile=True`` turns each into an ahead-of-time compiled
kernel (torch.export and AOTInductor, see :class:`Compiled`), built once per
graph and options and kept in torch's inductor cache directory. Options:
``device`` (cpu, cuda, cuda:1, ...), ``dtype`` (float32 by default, float64),
``batch`` B, ``layer_mode``: ``spiking`` (each layer neuron steps its own model)
or ``rate`` (each layer neuron is its exact rate curve, as in training),
``compile``, ``threads`` (torch's CPU threads while a step runs, 1).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from graphlib import TopologicalSorter
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ... import expr, seeds
from .. import check_finite_run
from ..simulator import SimulatorBase, initial_voltages
from ...noise import KINDS as NOISE_KINDS, Noise
from ...ir import PES, Connection, Ensemble, Graph, Node, Probe, Sink, Source, Synapse
from ...kinds.synapses import discretise, kind_of, step_form
from ...ir import layers as L
from ...ir.verify import same_step_edges
from ...nef.projection import project
from . import layers as TL
from . import neurons as N

TABLE_STEPS = 1024


# -- columns -----------------------------------------------------------------------------
def _cols(pos, device) -> slice | torch.Tensor:
    """Columns as a slice where they are one contiguous range, else an index tensor."""
    pos = np.asarray(pos, np.int64).ravel()
    if pos.size and np.array_equal(pos, np.arange(pos[0], pos[0] + pos.size)):
        return slice(int(pos[0]), int(pos[0]) + pos.size)
    return torch.as_tensor(pos, dtype=torch.long, device=device)


def _take(a: torch.Tensor, cols) -> torch.Tensor:
    return a[:, cols] if type(cols) is slice else a.index_select(1, cols)


def _add(a: torch.Tensor, cols, u: torch.Tensor) -> None:
    if type(cols) is slice:
        a[:, cols].add_(u)
    else:
        a.index_add_(1, cols, u)


SMALL = 16  # compiled: a linear map with at most this many inputs or outputs is a fused multiply and sum


def _linear(x: torch.Tensor, W: torch.Tensor, bias=None, fused: bool = False) -> torch.Tensor:
    """x @ W.T (+ bias); ``fused`` (a compiled step) writes a thin map as a product and a sum, which
    inductor fuses into the neighbouring kernels (a BLAS call on so thin a matrix costs more)."""
    if fused and min(W.shape) <= SMALL:
        y = (x.unsqueeze(1) * W).sum(2)
        return y if bias is None else y + bias
    return F.linear(x, W, bias)


class Store:
    """Where every signal lives: a state tensor (B, size) and its columns there.

    A step writes each tensor whole (an ensemble group's activities, a node's output) or,
    for the accumulators (every ``.in``, ``.proj`` and direct ``.J``: tensor ACC, column 0
    always 0.0), adds into it; so a compiled step updates its inputs in place."""

    def __init__(self) -> None:
        self.at: dict[str, tuple[int, int, int]] = {}  # name -> (tensor, lo, hi)
        self.sizes: list[int] = []

    def new(self, signals) -> int:
        t, lo = len(self.sizes), 0
        for name, size in signals:
            self.at[name] = (t, lo, lo + size)
            lo += size
        self.sizes.append(lo)
        return t

    def pos(self, name: str, index=None) -> tuple[int, np.ndarray]:
        t, lo, hi = self.at[name]
        p = np.arange(lo, hi, dtype=np.int64)
        return t, (p if index is None else p[list(index)])

    def slice(self, name: str) -> tuple[int, slice]:
        t, lo, hi = self.at[name]
        return t, slice(lo, hi)


ACC = 0


class Linear:
    """u = sum over provider tensors of S[t][:, P] @ W, each part adding into its target columns.

    Built from (target positions, (provider tensor, positions), M (targets, providers)) entries:
    one dense part per provider tensor, W kept (targets, providers) for torch's linear."""

    def __init__(self, entries: list, T, device):
        groups: dict[int, list] = {}
        for target, (t, p), M in entries:
            if len(target) and len(p):
                groups.setdefault(t, []).append((np.asarray(target), np.asarray(p), M))
        self.parts = []
        for t, es in groups.items():
            P = np.unique(np.concatenate([e[1] for e in es]))
            Tp = np.unique(np.concatenate([e[0] for e in es]))
            W = np.zeros((Tp.size, P.size))
            for tg, p, M in es:
                np.add.at(W, np.ix_(np.searchsorted(Tp, tg), np.searchsorted(P, p)), np.asarray(M, float))
            self.parts.append((t, _cols(P, device), T(W), _cols(Tp, device)))

    def add_into(self, S: list, out: torch.Tensor, fused: bool) -> None:
        for t, P, W, Tc in self.parts:
            _add(out, Tc, _linear(_take(S[t], P), W, fused=fused))

    def value(self, S: list, like: torch.Tensor, n: int, fused: bool) -> torch.Tensor:
        """(B, n): the sum into n slots (every target is a slot 0 .. n - 1)."""
        if len(self.parts) == 1 and type(self.parts[0][3]) is slice and self.parts[0][3] == slice(0, n):
            t, P, W, _ = self.parts[0]
            return _linear(_take(S[t], P), W, fused=fused)
        out = like.new_zeros((like.shape[0], n))
        self.add_into(S, out, fused)
        return out


# -- the plan -----------------------------------------------------------------------------
DENSE_SLACK = 1 << 16  # block-diagonal encoders may hold this many more entries than their blocks


@dataclass
class Group:
    """Ensembles of one neuron kind with the same constants at one level: one encoding, one neuron step.

    Its activities and states are tensors ``act``, ``v``, ``s1``, ``s2`` (B, n)."""

    kind: str
    c: tuple  # the kind's step constants
    n: int
    x: object  # input columns of ACC
    enc: torch.Tensor  # (n, inputs) block-diagonal, or (n, dmax) padded with gather
    gather: torch.Tensor | None  # (n dmax,) ACC columns of the padded gather (0: the zero column)
    bias: torch.Tensor
    direct: object  # ACC columns of the direct inputs (.J), 0 where a member has none; or None
    act: int
    v: int
    s1: int
    s2: int


@dataclass
class Level:
    fx_links: Linear | None = None  # same-step links from connection functions the previous level ran
    projections: list = field(default_factory=list)  # (in cols, out cols, means, scales), in ACC
    groups: list[Group] = field(default_factory=list)
    layers: list = field(default_factory=list)  # (op, fn, (t, in cols), out t, kernel, bias, k, states)
    nodes: list = field(default_factory=list)  # (kind, in cols, out t)
    links: Linear | None = None
    learned: list = field(default_factory=list)  # (D index, pre t, target cols)
    host_nodes: list = field(default_factory=list)  # (expr, in cols, out t, size)
    host_functions: list = field(default_factory=list)  # (expr, (t, pre cols), out t, size)

    @property
    def host(self) -> bool:
        return bool(self.host_nodes or self.host_functions)


def _levels(g: Graph) -> dict[str, int]:
    """Longest same-step path to every op (0 for ops nothing same-step writes into)."""
    preds: dict[str, set[str]] = {o.name: set() for o in g.ops}
    for a, bs in same_step_edges(g).items():
        for b in bs:
            preds[b].add(a)
    level: dict[str, int] = {}
    for n in TopologicalSorter(preds).static_order():
        level[n] = 1 + max((level[p] for p in preds[n]), default=-1)
    return level


class Network(torch.nn.Module):
    """The planned step; ``forward()`` advances every copy by one step (host parts included)."""

    def __init__(self, graph: Graph, batch: int = 1, device="cpu", dtype=torch.float32, layer_mode: str = "spiking",
                 compile: bool = False, threads: int = 1):
        super().__init__()
        if layer_mode not in ("spiking", "rate"):
            raise ValueError(f"layer_mode is 'spiking' or 'rate', not {layer_mode!r}")
        self.graph, self.B, self.device, self.dtype = graph, int(batch), torch.device(device), dtype
        self.dt = graph.dt
        self.layer_mode = layer_mode
        self.params = dict(graph.params)
        self.n_steps = 0
        self.fused = bool(compile)  # the step is written for inductor (see _linear)
        self.threads = int(threads)
        self._plan()
        self.reset()
        with self.threads_set():
            self.compiled = Compiled(self) if compile else None
        self._tensors = self.tensors()

    def T(self, a) -> torch.Tensor:
        return torch.as_tensor(np.array(a, dtype=float), dtype=self.dtype, device=self.device)

    def _c(self, pos):
        return _cols(pos, self.device)

    def _acc(self, name: str, index=None):
        t, p = self.store.pos(name, index)
        if t != ACC:  # the plan puts every summed input in the accumulator
            raise RuntimeError(f"{name} is planned outside the accumulator")
        return p

    # -- planning ------------------------------------------------------------------------
    def _plan(self) -> None:
        g = self.graph
        st = self.store = Store()
        level = _levels(g)
        ens = g.of_type(Ensemble)
        sizes = g.signal_sizes()
        self.direct = {c.post for c in g.of_type(Connection) if c.weights is not None or c.post_neurons}
        self.fx_conns = [c for c in g.of_type(Connection) if c.function is not None and not c.from_ensemble]
        by_group: dict[tuple, list[Ensemble]] = {}
        for e in ens:
            c = N.params(e.neuron.kind, e.neuron.params(), self.dt)
            by_group.setdefault((level[e.name], e.neuron.kind, c), []).append(e)
        self.group_keys = sorted(by_group, key=lambda k: (k[0], k[1], str(k[2])))
        # ACC: column 0, then each group's inputs side by side, its direct inputs, every other summed input
        acc = [("", 1)]
        for key in self.group_keys:
            acc += [(f"{e.name}.proj" if e.projection is not None else f"{e.name}.in",
                     e.represented if e.projection is not None else sizes[f"{e.name}.in"]) for e in by_group[key]]
        for key in self.group_keys:
            acc += [(f"{e.name}.J", e.n_neurons) for e in by_group[key] if e.name in self.direct]
        named = {name for name, _ in acc}
        acc += [(s.name, s.size) for s in g.signals if s.name.endswith(".in") and s.name not in named]
        st.new(acc)
        sources = g.of_type(Source)
        self.timed_src = [o for o in sources if o.source == "function" or o.source in NOISE_KINDS]
        self.timed_t = st.new([(o.name, o.size) for o in self.timed_src]) if self.timed_src else None
        for o in sources:
            if o not in self.timed_src:
                st.new([(o.name, o.size)])
        for n in g.of_type(Node):
            st.new([(n.name, n.size_out)])
        for c in self.fx_conns:
            st.new([(f"{c.name}.fx", c.mid_size)])
        self.layer_ops = [o for o in g.ops if isinstance(o, L.LayerOp)]
        for o in self.layer_ops:
            st.new([(o.output, sizes[o.output])])
        self.neuron_layers = [o for o in self.layer_ops if isinstance(o, L.LayerNeuron)]
        self.layer_states = {o.name: tuple(st.new([(f"{o.output}:{s}", o.size)]) for s in ("v", "s1", "s2"))
                             for o in self.neuron_layers}
        self.group_tensors = {}
        for key in self.group_keys:
            self.group_tensors[key] = tuple(st.new([(f"{e.name}.{part}", e.n_neurons) for e in by_group[key]])
                                            for part in ("act", "state", "s1", "s2"))

        self.levels = [Level() for _ in range(2 + max(level.values(), default=0))]  # a spare for fx links
        for key in self.group_keys:
            lvl = self.levels[key[0]]
            lvl.groups.append(self._group(key, by_group[key]))
            for e in by_group[key]:
                if e.projection is not None:
                    lvl.projections.append((self._c(self._acc(f"{e.name}.in")), self._c(self._acc(f"{e.name}.proj")),
                                            self.T(e.projection.means), self.T(e.projection.scales)))
        self.constants = [(st.at[o.name][0], self.T(np.broadcast_to(o.value, (o.size,)))) for o in sources
                          if o.source == "constant"]
        self.host = {o.name: st.at[o.name][0] for o in sources if o.source in ("host", "sensor")}
        self.timed = [(expr.parse(o.function, {"t"} | set(self.params)) if o.source == "function"
                       else Noise(o, self.dt), o.size) for o in self.timed_src]
        names = {"x", "t"} | set(self.params)
        for n in g.of_type(Node):
            lvl = self.levels[level[n.name]]
            src, dst = self._c(self._acc(f"{n.name}.in")), st.at[n.name][0]
            if n.function:
                lvl.host_nodes.append((expr.parse(n.function, names), src, dst, n.size_out))
            else:
                lvl.nodes.append((n.node, src, dst))
        for c in self.fx_conns:
            t, p = st.pos(c.pre, c.pre_index)
            self.levels[level[c.name]].host_functions.append(
                (expr.parse(c.function, {"x"} | set(self.params)), (t, self._c(p)), st.at[f"{c.name}.fx"][0],
                 c.mid_size))
        for o in self.layer_ops:
            w = (self.T(o.kernel), None if o.bias is None else self.T(o.bias)) if isinstance(o, L.WeightedLayerOp) \
                else (None, None)
            k = self.neuron_layers.index(o) if isinstance(o, L.LayerNeuron) else None
            t, p = st.pos(o.input)
            self.levels[level[o.name]].layers.append((o, TL.LAYER_KERNELS[type(o).__name__], (t, self._c(p)),
                                                      st.at[o.output][0], *w, k, self.layer_states.get(o.name)))
        self._plan_connections(level)
        self._plan_probes()
        self.outputs = {o.name: slice(*st.at[f"{o.name}.in"][1:]) for o in g.of_type(Sink)
                        if o.sink in ("output", "actuator")}
        out = [self._acc(f"{name}.in") for name in self.outputs]
        self.output_cols = self._c(np.concatenate(out)) if out else None
        # segments: runs of levels ending where host Python runs
        self.segments: list[tuple[int, int]] = []
        lo = 0
        for i, lvl in enumerate(self.levels):
            if lvl.host:
                self.segments.append((lo, i + 1))
                lo = i + 1
        self.segments.append((lo, len(self.levels)))

    def _group(self, key: tuple, members: list[Ensemble]) -> Group:
        _, kind, c = key
        n = sum(e.n_neurons for e in members)
        ins = [self._acc(f"{e.name}.proj" if e.projection is not None else f"{e.name}.in") for e in members]
        d = [len(p) for p in ins]
        blocks = sum(di * e.n_neurons for di, e in zip(d, members))
        encs = [(np.asarray(e.encoders) * (np.asarray(e.gain) / e.radius)[:, None]) for e in members]  # (n_i, d_i)
        gather = None
        if sum(d) * n <= 2 * blocks + DENSE_SLACK:
            E = np.zeros((n, sum(d)))
            r = k = 0
            for di, Ei in zip(d, encs):
                E[k:k + len(Ei), r:r + di] = Ei
                r, k = r + di, k + len(Ei)
        else:  # many small ensembles: (B, n, dmax) gathered inputs times padded encoders
            dmax = max(d)
            cols = np.zeros((n, dmax), np.int64)  # ACC column 0 holds 0.0
            E = np.zeros((n, dmax))
            k = 0
            for p, Ei in zip(ins, encs):
                cols[k:k + len(Ei), :len(p)] = p
                E[k:k + len(Ei), :len(p)] = Ei
                k += len(Ei)
            gather = torch.as_tensor(cols.ravel(), device=self.device)
        direct = None
        if any(e.name in self.direct for e in members):
            direct = self._c(np.concatenate([self._acc(f"{e.name}.J") if e.name in self.direct
                                             else np.zeros(e.n_neurons, np.int64) for e in members]))
        return Group(kind, c, n, self._c(np.concatenate(ins)), self.T(E), gather,
                     self.T(np.concatenate([e.bias for e in members])), direct, *self.group_tensors[key])

    def _matrix(self, c: Connection):
        """(M, (provider tensor, positions), ACC target positions): u = M . provider goes to target."""
        st = self.store
        if c.weights is not None:
            return np.asarray(c.weights), st.pos(f"{c.pre}.act"), self._acc(f"{c.post}.J")
        out = len(c.post_index) if c.post_index is not None else c.post_size
        T = np.asarray(c.transform) if c.transform is not None else np.eye(out, c.mid_size)
        target = self._acc(f"{c.post}.J" if c.post_neurons else f"{c.post}.in", c.post_index)
        if c.from_ensemble:
            return T @ np.asarray(c.decoders), st.pos(f"{c.pre}.act"), target
        if c.function is not None:
            return T, st.pos(f"{c.name}.fx"), target
        return T, st.pos(c.pre, c.pre_index), target

    def _provider(self, name: str) -> tuple[int, object]:
        t, p = self.store.pos(name)
        return t, self._c(p)

    def _plan_connections(self, level: dict[str, int]) -> None:
        links: list[list] = [[] for _ in self.levels]
        syn, y_pos, decay = [], [], []
        self.D0: dict[str, np.ndarray] = {}
        self.syn_learned: list[tuple] = []
        conns = self.graph.of_type(Connection)
        groups: dict[Synapse, list[int]] = {}  # state-space synapses by (kind, params): their y slots
        for c in conns:
            if isinstance(c.synapse, Synapse):
                groups.setdefault(c.synapse, [])
        lowpass = [c for c in conns if c.synapse is not None and not isinstance(c.synapse, Synapse)]
        ordered = lowpass + [c for s in groups for c in conns if c.synapse == s]  # each kind's slots contiguous
        for c in [c for c in conns if c.synapse is None] + ordered:
            if c.learned:  # the NEF build folded any transform into these decoders
                self.D0[c.name] = np.asarray(c.decoders)
                k = list(self.D0).index(c.name)
                pre = self._provider(f"{c.pre}.act")
                target = self._acc(f"{c.post}.in", c.post_index)
            else:
                M, provider, target = self._matrix(c)
            if c.synapse is None:
                lvl = level[c.name] + (1 if c in self.fx_conns else 0)
                if c.learned:
                    self.levels[lvl].learned.append((k, pre, self._c(target)))
                else:
                    links[lvl].append(((target, provider, M), c in self.fx_conns))
                continue
            base = len(y_pos)
            y_pos.extend(target)
            slots = np.arange(base, base + len(target))
            if isinstance(c.synapse, Synapse):
                groups[c.synapse].extend(slots)
            else:
                decay.extend([math.exp(-self.dt / c.synapse)] * len(target))
            if c.learned:
                self.syn_learned.append((k, pre, self._c(slots)))
            else:
                syn.append((slots, provider, M))
        for lvl, entries in zip(self.levels, links):
            fx = [e for e, is_fx in entries if is_fx]
            rest = [e for e, is_fx in entries if not is_fx]
            lvl.fx_links = Linear(fx, self.T, self.device) if fx else None
            lvl.links = Linear(rest, self.T, self.device) if rest else None
        self.ny = len(y_pos)
        self.y_cols = self._c(y_pos)
        self.n_low = len(decay)
        self.y_decay = self.T(decay)
        self.y_keep = self.T(1.0 - np.asarray(decay, float))
        self.syn = Linear(syn, self.T, self.device)
        self.state_space = []
        for s, slots in groups.items():
            A, Bm, Cs, Ds = step_form(discretise(*kind_of(s), self.dt))
            self.state_space.append((slice(slots[0], slots[-1] + 1), self.T(A), self.T(Bm), self.T(Cs), float(Ds),
                                     A.shape[0]))
        self.learners = []
        D_names = list(self.D0)
        for r in self.graph.of_type(PES):
            t, err = self.store.pos(r.error, r.error_index)
            self.learners.append((D_names.index(r.connection), self._provider(f"{r.pre}.act"), (t, self._c(err)),
                                  math.exp(-self.dt / r.pre_synapse) if r.pre_synapse else 0.0,
                                  r.learning_rate * self.dt / r.n_pre, r.n_pre))

    def _plan_probes(self) -> None:
        """Filtered probes first, then the unfiltered ones (copied each step); columns gathered by tensor."""
        probes = sorted(self.graph.of_type(Probe), key=lambda p: not p.synapse)
        at, decay, gain = [], [], []
        self.probe_slices: dict[str, slice] = {}
        for p in probes:
            t, pos = self.store.pos(p.target, p.index)
            self.probe_slices[p.name.removeprefix("probe:")] = slice(len(at), len(at) + len(pos))
            at.extend((t, q) for q in pos)
            gain.extend([1.0 if p.gain is None else p.gain] * len(pos))
            if p.synapse:
                decay.extend([math.exp(-self.dt / p.synapse)] * len(pos))
        self.n_probe = len(at)
        self.n_filtered = len(decay)
        # one gather per run of columns from the same tensor
        self.probe_parts = []
        i = 0
        while i < len(at):
            j = i
            while j < len(at) and at[j][0] == at[i][0]:
                j += 1
            self.probe_parts.append((at[i][0], self._c([q for _, q in at[i:j]])))
            i = j
        self.probe_decay = self.T(decay)
        self.probe_keep = self.T(1.0 - np.asarray(decay, float))
        self.probe_gain = self.T(gain) if any(g != 1.0 for g in gain) else None  # a spiking layer's spikes in Hz
        self.probes = self.graph.of_type(Probe)

    # -- state -------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0: signals, neuron and synapse states, learned decoders, probe filters.

        With ``seed``, initial voltages are drawn from it (as the cpu engine's reset(seed))."""
        B, st = self.B, self.store
        init = [np.zeros(n) for n in st.sizes]

        def put(name, value):
            t, lo, hi = st.at[name]
            init[t][lo:hi] = value

        spiking = [e for e in self.graph.of_type(Ensemble) if e.neuron.spiking]
        for k, e in enumerate(spiking):  # the cpu engine's initial voltages (nspec.seeds)
            put(f"{e.name}.state", seeds.rng(e.seed, seeds.INITIAL_VOLTAGES).uniform(0.0, 1.0, size=e.n_neurons)
                if seed is None else initial_voltages(e.n_neurons, seed, seeds.RESET_ENSEMBLES, k))
        for k, o in enumerate(self.neuron_layers):
            put(f"{o.output}:v", L.initial_voltage(o) if seed is None or not o.neuron.spiking else
                initial_voltages(o.size, seed, seeds.RESET_LAYERS, k))
        for t, value in self.constants:
            init[t][:] = value.cpu().double().numpy()
        z = lambda *shape: torch.zeros((B, *shape), dtype=self.dtype, device=self.device)  # noqa: E731
        S = [self.T(a).expand(B, -1).clone() for a in init]
        extra = [z(self.ny), z(self.n_probe), torch.zeros(len(self.neuron_layers), dtype=self.dtype,
                                                          device=self.device)]
        ssx = [z(n_states, sl.stop - sl.start) for sl, _, _, _, _, n_states in self.state_space]
        D = [self.T(self.D0[name]).expand(B, -1, -1).clone() for name in self.D0]
        traces = [z(n_pre) for *_, n_pre in self.learners]
        fresh = S + extra + ssx + D + traces
        if hasattr(self, "S"):  # in place: a compiled step keeps running on the same tensors
            for old, new in zip(self.tensors(), fresh):
                old.copy_(new)
        else:
            self.S, (self.Y, self.P, self.rates), self.ssx, self.traces = S, extra, ssx, traces
            self.D = dict(zip(self.D0, D))
        self.n_steps = 0
        self._table, self._table_start = None, 0

    def tensors(self) -> list[torch.Tensor]:
        """Every state tensor, in the order the segments take them."""
        return [*self.S, self.Y, self.P, self.rates, *self.ssx, *self.D.values(), *self.traces]

    # -- host values ------------------------------------------------------------------
    def set_inputs(self, inputs: dict | None) -> None:
        """Host values checked and flattened by nspec.targets.simulator.HostInputs: (size,) or (B, size)."""
        for name, value in (inputs or {}).items():  # copy_ converts the dtype and broadcasts (size,) to the copies
            a = np.ascontiguousarray(value, dtype=np.float64)
            self.S[self.host[name]].copy_(torch.from_numpy(a if a.flags.writeable else a.copy()))

    def _numpy(self, t: torch.Tensor) -> np.ndarray:
        return t.detach().to("cpu", torch.float64, copy=True).numpy()

    def _row(self) -> torch.Tensor:
        """The timed sources' values for the coming step (a row of the table, evaluated ahead)."""
        if not self.timed:
            return self.rates[:0]
        k = self.n_steps + 1 - self._table_start
        if self._table is None or not 0 <= k < TABLE_STEPS:
            self._table_start, k = self.n_steps + 1, 0
            steps = np.arange(self._table_start, self._table_start + TABLE_STEPS)
            env = {"t": (steps * self.dt)[:, None], **self.params}
            self._table = self.T(np.concatenate([np.broadcast_to(fn(steps) if type(fn) is Noise else fn(env),
                                                                 (TABLE_STEPS, size)) for fn, size in self.timed],
                                                axis=1))
        return self._table[k]

    # -- one step ---------------------------------------------------------------------
    def segment(self, i: int, row: torch.Tensor, tensors: list[torch.Tensor]) -> torch.Tensor:
        """Run segment ``i`` of the step on the state tensors (in place); the last returns the probe row."""
        n = len(self.S)
        S, (Y, P, rates) = tensors[:n], tensors[n:n + 3]
        k = n + 3 + len(self.ssx)
        ssx, D, traces = tensors[n + 3:k], tensors[k:k + len(self.D)], tensors[k + len(self.D):]
        lo, hi = self.segments[i]
        if i == 0:
            if self.timed_t is not None:
                S[self.timed_t].copy_(row.expand_as(S[self.timed_t]))
            acc = S[ACC]
            acc.zero_()
            if self.ny:
                _add(acc, self.y_cols, Y)
        for lvl in self.levels[lo:hi]:
            self._level(lvl, S, D, rates)
        if i < len(self.segments) - 1:
            return rates[:0]
        return self._end(S, Y, P, ssx, D, traces)

    def _level(self, lvl: Level, S: list, D, rates) -> None:
        acc = S[ACC]
        if lvl.fx_links is not None:
            lvl.fx_links.add_into(S, acc, self.fused)
        for src, dst, means, scales in lvl.projections:
            acc[:, dst] = project(_take(acc, src), means, scales, xp=torch)
        for g in lvl.groups:
            if g.gather is None:
                J = _linear(_take(acc, g.x), g.enc, g.bias, self.fused)
            else:
                J = (acc.index_select(1, g.gather).view(acc.shape[0], g.n, -1) * g.enc).sum(2) + g.bias
            if g.direct is not None:
                J = J + _take(acc, g.direct)
            v, s1, s2 = S[g.v], S[g.s1], S[g.s2]
            out, nv, n1, n2 = N.step(g.kind, J, v, s1, s2, g.c, self.dt)
            S[g.act].copy_(out)
            for old, new in ((v, nv), (s1, n1), (s2, n2)):
                if new is not old:
                    old.copy_(new)
        for o, fn, (t, src), dst, kernel, bias, k, states in lvl.layers:
            x = _take(S[t], src)
            if k is None:
                S[dst].copy_(fn(x, o, kernel, bias))
            elif self.layer_mode == "rate":
                y, r = fn(x, o, self.dt)
                rates[k] += r.sum()
                S[dst].copy_(y)
            else:
                v, s1, s2 = (S[j] for j in states)
                r, nv, n1, n2 = N.step(o.neuron.kind, o.scale * x, v, s1, s2,
                                       N.params(o.neuron.kind, o.neuron.params(), self.dt), self.dt)
                for old, new in ((v, nv), (s1, n1), (s2, n2)):
                    if new is not old:
                        old.copy_(new)
                rates[k] += r.sum()
                S[dst].copy_(r / o.scale)
        for kind, src, dst in lvl.nodes:
            x = _take(acc, src)
            S[dst].copy_(x.sum(dim=1, keepdim=True) if kind == "sum" else x)
        if lvl.links is not None:
            lvl.links.add_into(S, acc, self.fused)
        for k, (t, pre), target in lvl.learned:
            _add(acc, target, (D[k] * _take(S[t], pre).unsqueeze(1)).sum(dim=2))  # (float64 bmm is slow on CPU)

    def _end(self, S, Y, P, ssx, D, traces) -> torch.Tensor:
        if self.ny:
            U = self.syn.value(S, Y, self.ny, self.fused)
            for k, (t, pre), slots in self.syn_learned:
                _add(U, slots, (D[k] * _take(S[t], pre).unsqueeze(1)).sum(dim=2))
            if self.n_low:
                Y[:, :self.n_low].mul_(self.y_decay).add_(U[:, :self.n_low] * self.y_keep)
            for (sl, A, Bm, Cs, Ds, _), x in zip(self.state_space, ssx):
                u = U[:, sl]
                Y[:, sl] = torch.einsum("i,bik->bk", Cs, x) + Ds * u
                x.copy_(torch.einsum("ij,bjk->bik", A, x) + Bm[None, :, None] * u[:, None, :])
        for (k, (t, pre), (te, err), decay, scale, _), tr in zip(self.learners, traces):
            tr.mul_(decay).add_(_take(S[t], pre), alpha=1.0 - decay)
            D[k].sub_(scale * _take(S[te], err).unsqueeze(2) * tr.unsqueeze(1))
        if not self.n_probe:
            return P.clone()
        parts = [_take(S[t], cols) for t, cols in self.probe_parts]
        x = parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)
        if self.probe_gain is not None:
            x = x * self.probe_gain
        f = self.n_filtered
        if f == self.n_probe:
            P.mul_(self.probe_decay).add_(x * self.probe_keep)
        elif f:
            P.copy_(torch.cat([P[:, :f] * self.probe_decay + x[:, :f] * self.probe_keep, x[:, f:]], dim=1))
        else:
            P.copy_(x)
        return P.clone()

    def _host(self, lvl: Level) -> None:
        S, acc = self.S, self.S[ACC]
        t = (self.n_steps + 1) * self.dt
        for fn, src, dst, size in lvl.host_nodes:
            y = fn({"x": self._numpy(_take(acc, src)), "t": t, **self.params})
            S[dst].copy_(self.T(np.broadcast_to(y, (self.B, size))))
        for fn, (tp, pre), dst, size in lvl.host_functions:
            y = fn({"x": self._numpy(_take(S[tp], pre)), **self.params})
            S[dst].copy_(self.T(np.broadcast_to(y, (self.B, size))))

    @contextmanager
    def threads_set(self):
        """torch's CPU threads set to ``threads`` (and back after): a step's ops are small, and on a loaded
        machine torch's threads spend more time waiting for each other than computing."""
        before = torch.get_num_threads()
        if before != self.threads:
            torch.set_num_threads(self.threads)
        try:
            yield
        finally:
            if before != self.threads:
                torch.set_num_threads(before)

    def forward(self) -> torch.Tensor:
        """One step; returns the probe row (B, probes), a new tensor. (No state tensor requires grad.)"""
        row, tensors = self._row(), self._tensors
        if self.compiled is not None:
            loaders = self.compiled.loaders
            out = loaders[0].run([row, *tensors])[0]
            for i in range(1, len(loaders)):
                self._host(self.levels[self.segments[i - 1][1] - 1])
                out = loaders[i].run([row, *tensors])[0]
        else:
            out = self.segment(0, row, tensors)
            for i in range(1, len(self.segments)):
                self._host(self.levels[self.segments[i - 1][1] - 1])
                out = self.segment(i, row, tensors)
        self.n_steps += 1
        return out

    def layer_rate_sums(self) -> dict[str, float]:
        r = self._numpy(self.rates)
        return {o.name: float(r[k]) for k, o in enumerate(self.neuron_layers)}


class Compiled:
    """Each segment of the step compiled ahead of time (torch.export, then AOTInductor) and run by its loader.

    A package is built once for a graph and the step's options (batch, dtype, device, layer
    mode, threads) and kept in nspec's folder for them (:func:`_cache_dir`),
    named by a hash of the graph (every array in full), those options, torch's version and
    this target's source, so a later process only loads it. The compiled segments compute
    the step's operations in the same order, but inductor may contract and vectorise them
    differently (expm1 as exp - 1, for one): they are tested against the eager step."""

    def __init__(self, net: Network):
        with warnings.catch_warnings():  # torch's own deprecations (its pytree specs), not the user's to act on
            warnings.simplefilter("ignore", FutureWarning)
            self._build(net)

    def _build(self, net: Network):
        folder = _cache_dir()
        key = _key(net)
        paths = [folder / f"step-{key}-{i}.pt2" for i in range(len(net.segments))]
        if not all(p.exists() for p in paths):
            from torch._inductor import aoti_compile_and_package  # tens of seconds to import on a loaded machine

            folder.mkdir(parents=True, exist_ok=True)
            tensors, row = net.tensors(), net._row()
            saved = [t.clone() for t in tensors]
            for i, path in enumerate(paths):
                if path.exists():
                    continue
                ep = torch.export.export(_Segment(net, i), (row.clone(), *tensors))
                tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.pt2")
                try:
                    aoti_compile_and_package(ep, package_path=str(tmp))
                    tmp.replace(path)  # atomically: a process running beside this one sees all or nothing
                finally:
                    tmp.unlink(missing_ok=True)
            for t, s in zip(tensors, saved):  # tracing may have written the real tensors
                t.copy_(s)
        # the package's own loader, without importing torch._inductor (which aoti_load_package does)
        self.loaders = [torch._C._aoti.AOTIModelPackageLoader(str(p), "model", False, 1, -1) for p in paths]


def _cache_dir() -> Path:
    """Where compiled steps are kept: $NSPEC_TORCH_CACHE_DIR, else ~/.cache/nspec/torch.

    A package holds a shared library that loading runs, so the folder must be this user's own:
    it is made private (0700), and one that is a link, someone else's, or writable by others is
    refused (NS485) rather than read."""
    import stat

    from ...diagnostics import Diagnostic, NSpecError

    env = os.environ.get("NSPEC_TORCH_CACHE_DIR")
    root = Path(env).absolute() if env else Path.home() / ".cache" / "nspec" / "torch"
    why = None
    try:
        root.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = root.lstat()
        if not stat.S_ISDIR(st.st_mode):
            why = "it is not a folder"
        elif hasattr(os, "getuid") and st.st_uid != os.getuid():
            why = "another user owns it"
        elif st.st_mode & 0o022:
            why = "others can write to it"
    except OSError as e:
        why = e.strerror or type(e).__name__
    if why is not None:
        raise NSpecError([Diagnostic(
            "NS485", f"compiled torch steps cannot be kept in {root} ({why})",
            notes=("set NSPEC_TORCH_CACHE_DIR to a folder of your own, or run without compile: true",))])
    return root


def _key(net: Network) -> str:
    """What a compiled step depends on: the graph (arrays in full), the options, torch, this target's code."""
    from ...ir.printer import format_graph

    h = hashlib.sha256()
    h.update(f"{torch.__version__} {net.B} {net.dtype} {net.device} {net.layer_mode} {net.threads}\n".encode())
    h.update(format_graph(net.graph).encode())
    for o in net.graph.ops:
        for f in dataclasses.fields(o):
            v = getattr(o, f.name)
            if isinstance(v, np.ndarray):
                h.update(np.ascontiguousarray(v).tobytes())
    h.update(_SOURCE)
    return h.hexdigest()[:32]


_SOURCE = b"".join((Path(__file__).parent / name).read_bytes() for name in ("engine.py", "neurons.py", "layers.py"))


class _Segment(torch.nn.Module):
    def __init__(self, net: Network, i: int):
        super().__init__()
        self.net, self.i = net, i

    def forward(self, row, *tensors):
        return (self.net.segment(self.i, row, list(tensors)),)


class Simulator(SimulatorBase):
    """``step(inputs) -> outputs`` and ``run(duration) -> probes`` for B copies; arrays lead with the batch.

    The shared API (``data`` as (B, steps, size) arrays, ``trange``, ``reset``,
    ``close``, host input checks) is :class:`nspec.targets.simulator.SimulatorBase`'s.
    """

    def __init__(self, graph: Graph, batch: int = 1, device="cpu", dtype="float32", layer_mode: str = "spiking",
                 compile: bool = False, threads: int = 1):
        dt = {"float32": torch.float32, "float64": torch.float64}[str(dtype)]
        self.net = Network(graph, batch, device, dt, layer_mode, compile, threads)
        self._graph = graph
        self.batch = self.net.B
        net = self.net
        self.probe_names = [p.name.removeprefix("probe:") for p in net.probes]
        self.input_names = list(net.host)
        self.output_names = list(net.outputs)
        self._init_api(graph.dt, {p.name.removeprefix("probe:"): (self.batch, 0, self._probe_size(p))
                                  for p in net.probes},
                       [o for o in graph.of_type(Source) if o.name in net.host], batch=self.batch,
                       probe_ops=net.probes)

    @staticmethod
    def _probe_size(p: Probe) -> int:
        return len(p.index) if p.index is not None else p.size

    @property
    def n_steps(self) -> int:
        self._check_open()
        return self.net.n_steps

    @property
    def time(self) -> float:
        return self.n_steps * self.dt

    def _reset(self, seed: int | None) -> None:
        self.net.reset(seed)

    def _free(self) -> None:
        self._flush_steps()
        self.net = None  # its tensors go with it

    def _set_inputs(self, inputs: dict) -> None:
        self.net.set_inputs(inputs)

    def _split(self, rows: torch.Tensor) -> dict[str, np.ndarray]:
        """(B, steps, probes) -> each probe's (B, steps, size) as float64 numpy."""
        a = self.net._numpy(rows)
        return {name: a[:, :, s] for name, s in self.net.probe_slices.items()}

    def _flush_steps(self) -> None:
        if not self._pending:
            return
        rows, first = self._pending, self._pending_first
        self._pending = []
        chunk = self._split(torch.stack(rows, dim=1))
        chunk["t"] = np.arange(first + 1, first + len(rows) + 1) * self.dt
        self._data.append(chunk)

    def layer_rates(self) -> dict[str, float]:
        """Mean firing rate (Hz, over neurons, copies and steps so far) of every neuron layer, by op name."""
        self._check_open()
        steps = max(self.net.n_steps, 1)
        n = {o.name: o.size for o in self.net.neuron_layers}
        return {k: v / (steps * self.batch * n[k]) for k, v in self.net.layer_rate_sums().items()}

    def _step(self) -> dict[str, np.ndarray]:
        """Advance one dt; inputs are (B, size) or (size,) for all copies; returns (B, size) outputs."""
        net = self.net
        with net.threads_set():
            row = net()
        if not self._pending:
            self._pending_first = net.n_steps - 1
        self._pending.append(row)
        if len(self._pending) >= 1024:
            self._flush_steps()
        if not net.outputs:
            return {}
        out, lo = net._numpy(_take(net.S[ACC], net.output_cols)), 0
        values = {}
        for name, s in net.outputs.items():
            values[name], lo = out[:, lo:lo + s.stop - s.start], lo + s.stop - s.start
        return values

    def _weights(self, c: Connection) -> np.ndarray:
        """(B, ...): each copy's learned decoders as PES left them, else the built matrix for every copy."""
        if c.name in self.net.D:
            return self.net._numpy(self.net.D[c.name])
        return np.repeat(self._built_weights(c)[None], self.batch, axis=0)

    def probes(self) -> dict[str, np.ndarray]:
        """Every probe's value after the last step(), (B, size) each."""
        self._check_open()
        P = self.net._numpy(self.net.P)
        return {name: P[:, s].copy() for name, s in self.net.probe_slices.items()}

    def _run_steps(self, steps: int, progress: bool) -> dict[str, np.ndarray]:
        """Probe data (B, steps, size) and 't' (steps,)."""
        net = self.net
        first = net.n_steps
        bar = None
        if progress and steps >= 2000:
            from tqdm import tqdm

            bar = tqdm(total=steps, unit="step", unit_scale=True, leave=False)
        rows = []
        with net.threads_set():
            for i in range(steps):
                rows.append(net())
                if bar is not None and i % 500 == 499:
                    bar.update(500)
        if bar is not None:
            bar.close()
        if rows:
            out = self._split(torch.stack(rows, dim=1))
        else:
            out = {name: np.zeros((self.batch, 0, s.stop - s.start)) for name, s in net.probe_slices.items()}
        check_finite_run(net.graph, out, first, step_axis=1)
        out["t"] = np.arange(first + 1, first + steps + 1) * self.dt
        return out
