"""The ``torch`` engine: a built graph as a planned step over a few packed tensors, for B copies at once.

Planning (once) lays every signal out as columns of one buffer ``buf`` (B, N),
as the cpu engine does (nspec/targets/cpu/engine.py): sources, node outputs,
layer outputs, and per group of ensembles (one neuron kind and its constants,
at one same-step level) their activities, voltages and the kind's extra states
side by side, then every summed input (``.in``, direct ``.J``) in one
contiguous range, a group's inputs together. Column 0 always holds 0.0. The
other state is a handful of tensors: synapse outputs ``Y`` (B, ny), probe
filters ``P`` (B, np), state-space synapse states, PES decoders (B, out, n)
and traces, and the neuron layers' summed rates. A step is then a short list
of torch ops, the same on CPU and CUDA:

1. host values stay in their columns until set again; functions of t and noise
   are read from a table evaluated TABLE_STEPS steps ahead;
2. the accumulators are zeroed and ``Y`` (last step's synapse outputs) is added
   into them with one index_add: the one-step delay of a synapse;
3. level by level through the same-step graph (nspec.ir.verify.same_step_edges):
   input projections, each group's encoding (one matmul with its block-diagonal
   encoders, or a padded gather for many small ensembles) and neuron step (the
   kind's kernel, nspec/targets/torch/neurons.py), layer ops, pass-through and
   sum nodes, then the level's ``synapse: null`` connections as a few dense
   matrices (one per provider, or one for all where that costs no more);
   host functions (nodes, connection functions) run on numpy between levels;
4. synapse inputs ``U`` are a few matmuls over the buffer; lowpass states take
   y <- c y + (1 - c) u in one op, other kinds y = Cs x + Ds u, x <- A x + B u
   per group of one (kind, params) (nspec.kinds.synapses);
5. PES moves learned decoders (after this step read them);
6. probes filter and record (one gather, one update).

The copies share the network (weights, gains, initial voltages) and differ in
their host inputs and, with PES, in their learned decoders. The step is split
into segments at the host functions; each segment is a function of the state
tensors only, so ``compile=True`` turns each into an ahead-of-time compiled
kernel (torch.export and AOTInductor, see :class:`Compiled`), built once per
graph, batch, dtype and device and kept in torch's inductor cache directory.
Options: ``device`` (cpu, cuda, cuda:1, ...), ``dtype`` (float32 by default,
float64), ``batch`` B, ``layer_mode``: ``spiking`` (each layer neuron steps its
own model) or ``rate`` (each layer neuron is its exact rate curve, as in
training), ``compile``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from graphlib import TopologicalSorter

import numpy as np
import torch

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
DENSE_SLACK = 1 << 16  # a merged dense matrix may hold this many more entries than its parts


# -- columns -----------------------------------------------------------------------------
def _cols(pos, device) -> slice | torch.Tensor:
    """Buffer columns as a slice where they are one contiguous range, else an index tensor."""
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


class Layout:
    """Column ranges of every signal and state in the buffer; column 0 holds 0.0."""

    def __init__(self) -> None:
        self.offsets: dict[str, tuple[int, int]] = {}
        self.size = 1

    def add(self, name: str, size: int) -> int:
        lo = self.size
        self.offsets[name] = (lo, lo + size)
        self.size += size
        return lo

    def pos(self, name: str, index=None) -> np.ndarray:
        lo, hi = self.offsets[name]
        p = np.arange(lo, hi, dtype=np.int64)
        return p if index is None else p[list(index)]

    def slice(self, name: str) -> slice:
        lo, hi = self.offsets[name]
        return slice(lo, hi)


class Linear:
    """u = sum of buf[:, P] @ W over a few dense parts, each adding into its target columns.

    Built from (target positions, provider positions, M (targets, providers)) entries: one
    part per provider signal, merged into one part where the merged matrix is no more than
    twice their sizes (+ DENSE_SLACK)."""

    def __init__(self, entries: list[tuple[np.ndarray, np.ndarray, np.ndarray]], T, device):
        groups: dict[bytes, list] = {}
        for e in entries:
            if e[0].size and e[1].size:
                groups.setdefault(np.asarray(e[1]).tobytes(), []).append(e)
        parts = [self._dense(es) for es in groups.values()]
        merged = self._dense([e for es in groups.values() for e in es]) if len(parts) > 1 else None
        if merged is not None and merged[2].size <= 2 * sum(p[2].size for p in parts) + DENSE_SLACK:
            parts = [merged]
        self.parts = [(_cols(P, device), T(W), _cols(Tp, device)) for P, Tp, W in parts]
        self.targets = [Tp for P, Tp, W in parts]

    @staticmethod
    def _dense(entries):
        P = np.unique(np.concatenate([e[1] for e in entries]))
        Tp = np.unique(np.concatenate([e[0] for e in entries]))
        W = np.zeros((P.size, Tp.size))
        for t, p, M in entries:
            np.add.at(W, np.ix_(np.searchsorted(P, p), np.searchsorted(Tp, t)), np.asarray(M, float).T)
        return P, Tp, W

    def add_into(self, buf: torch.Tensor, out: torch.Tensor) -> None:
        for P, W, Tc in self.parts:
            _add(out, Tc, _take(buf, P) @ W)

    def value(self, buf: torch.Tensor, n: int) -> torch.Tensor:
        """(B, n): the sum into n slots (every target is a slot 0 .. n - 1)."""
        if len(self.parts) == 1 and type(self.parts[0][2]) is slice and self.parts[0][2] == slice(0, n):
            P, W, _ = self.parts[0]
            return _take(buf, P) @ W
        out = buf.new_zeros((buf.shape[0], n))
        self.add_into(buf, out)
        return out


# -- the plan -----------------------------------------------------------------------------
@dataclass
class Group:
    """Ensembles of one neuron kind with the same constants at one level: one encoding, one neuron step."""

    kind: str
    c: tuple  # the kind's step constants
    n: int
    x: object  # input columns
    enc: torch.Tensor  # (inputs, n) block-diagonal, or (n, dmax) padded with gather
    gather: torch.Tensor | None  # (n dmax,) columns of the padded gather
    bias: torch.Tensor
    direct: object  # columns of the direct inputs (.J), or None
    act: slice
    v: slice
    s1: slice
    s2: slice


@dataclass
class Level:
    fx_links: Linear | None = None  # same-step links from connection functions the previous level ran
    projections: list = field(default_factory=list)  # (in cols, out slice, means, scales)
    groups: list[Group] = field(default_factory=list)
    layers: list = field(default_factory=list)  # (op, fn, in cols, out slice, kernel, bias, k or None)
    nodes: list = field(default_factory=list)  # (kind, in slice, out slice)
    links: Linear | None = None
    learned: list = field(default_factory=list)  # (D index, pre cols, target cols)
    host_nodes: list = field(default_factory=list)  # (expr, in slice, out slice, size)
    host_functions: list = field(default_factory=list)  # (expr, pre cols, out slice, size)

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
                 compile: bool = False):
        super().__init__()
        if layer_mode not in ("spiking", "rate"):
            raise ValueError(f"layer_mode is 'spiking' or 'rate', not {layer_mode!r}")
        self.graph, self.B, self.device, self.dtype = graph, int(batch), torch.device(device), dtype
        self.dt = graph.dt
        self.layer_mode = layer_mode
        self.params = dict(graph.params)
        self.n_steps = 0
        self._plan()
        self.reset()
        self.compiled = Compiled(self) if compile else None

    def T(self, a) -> torch.Tensor:
        return torch.as_tensor(np.array(a, dtype=float), dtype=self.dtype, device=self.device)

    def _c(self, pos):
        return _cols(pos, self.device)

    # -- planning ------------------------------------------------------------------------
    def _plan(self) -> None:
        g = self.graph
        lay = self.layout = Layout()
        level = _levels(g)
        ens = g.of_type(Ensemble)
        self.direct = {c.post for c in g.of_type(Connection) if c.weights is not None or c.post_neurons}
        self.fx_conns = [c for c in g.of_type(Connection) if c.function is not None and not c.from_ensemble]
        sources = g.of_type(Source)
        self.timed_src = [o for o in sources if o.source == "function" or o.source in NOISE_KINDS]
        for o in self.timed_src:  # contiguous: one copy from the table a step
            lay.add(o.name, o.size)
        for o in sources:
            if o not in self.timed_src:
                lay.add(o.name, o.size)
        for n in g.of_type(Node):
            lay.add(n.name, n.size_out)
        for c in self.fx_conns:
            lay.add(f"{c.name}.fx", c.mid_size)
        for e in ens:
            if e.projection is not None:
                lay.add(f"{e.name}.proj", e.represented)
        self.layer_ops = [o for o in g.ops if isinstance(o, L.LayerOp)]
        sizes = g.signal_sizes()
        for o in self.layer_ops:
            lay.add(o.output, sizes[o.output])
        neuron_layers = [o for o in self.layer_ops if isinstance(o, L.LayerNeuron)]
        for o in neuron_layers:
            for s in ("v", "s1", "s2"):
                lay.add(f"{o.output}:{s}", o.size)
        by_group: dict[tuple, list[Ensemble]] = {}
        for e in ens:
            c = N.params(e.neuron.kind, e.neuron.params(), self.dt)
            by_group.setdefault((level[e.name], e.neuron.kind, c), []).append(e)
        self.group_keys = sorted(by_group, key=lambda k: (k[0], k[1], str(k[2])))
        for key in self.group_keys:
            for part in ("act", "state", "s1", "s2"):
                for e in by_group[key]:
                    lay.add(f"{e.name}.{part}", e.n_neurons)
        self.acc_lo = lay.size
        for key in self.group_keys:  # a group's inputs side by side
            for e in by_group[key]:
                lay.add(f"{e.name}.in", sizes[f"{e.name}.in"])
        for s in g.signals:  # every other summed input, also of a pruned object that is probed
            if s.name.endswith(".in") and s.name not in lay.offsets:
                lay.add(s.name, s.size)
        for key in self.group_keys:
            for e in by_group[key]:
                if e.name in self.direct:
                    lay.add(f"{e.name}.J", e.n_neurons)
        self.acc_hi = lay.size

        n_levels = 1 + max(level.values(), default=0)
        self.levels = [Level() for _ in range(n_levels + 1)]  # one spare: fx links of the last level
        for key in self.group_keys:
            lvl = self.levels[key[0]]
            lvl.groups.append(self._group(key[1], key[2], by_group[key]))
            for e in by_group[key]:
                if e.projection is not None:
                    lvl.projections.append((lay.slice(f"{e.name}.in"), lay.slice(f"{e.name}.proj"),
                                            self.T(e.projection.means), self.T(e.projection.scales)))
        self.constants = [(lay.slice(o.name), self.T(np.broadcast_to(o.value, (o.size,)))) for o in sources
                          if o.source == "constant"]
        self.host = {o.name: lay.slice(o.name) for o in sources if o.source in ("host", "sensor")}
        self.timed = [(expr.parse(o.function, {"t"} | set(self.params)) if o.source == "function"
                       else Noise(o, self.dt), o.size) for o in self.timed_src]
        self.timed_cols = slice(self.acc_lo, self.acc_lo)
        if self.timed_src:
            self.timed_cols = slice(lay.offsets[self.timed_src[0].name][0], lay.offsets[self.timed_src[-1].name][1])
        # nodes and host functions
        names = {"x", "t"} | set(self.params)
        for n in g.of_type(Node):
            lvl = self.levels[level[n.name]]
            if n.function:
                lvl.host_nodes.append((expr.parse(n.function, names), lay.slice(f"{n.name}.in"), lay.slice(n.name),
                                       n.size_out))
            else:
                lvl.nodes.append((n.node, lay.slice(f"{n.name}.in"), lay.slice(n.name)))
        for c in self.fx_conns:
            self.levels[level[c.name]].host_functions.append(
                (expr.parse(c.function, {"x"} | set(self.params)), self._c(lay.pos(c.pre, c.pre_index)),
                 lay.slice(f"{c.name}.fx"), c.mid_size))
        # layer ops
        self.neuron_layers = neuron_layers
        for o in self.layer_ops:
            w = (self.T(o.kernel), None if o.bias is None else self.T(o.bias)) if isinstance(o, L.WeightedLayerOp) \
                else (None, None)
            k = neuron_layers.index(o) if isinstance(o, L.LayerNeuron) else None
            self.levels[level[o.name]].layers.append((o, TL.LAYER_KERNELS[type(o).__name__],
                                                      self._c(lay.pos(o.input)), lay.slice(o.output), *w, k))
        self._plan_connections(level)
        self._plan_probes()
        self.outputs = {o.name: lay.slice(f"{o.name}.in") for o in g.of_type(Sink)
                        if o.sink in ("output", "actuator")}
        out = [lay.pos(f"{name}.in") for name in self.outputs]
        self.output_cols = self._c(np.concatenate(out)) if out else None
        # segments: runs of levels ending where host Python runs
        self.segments: list[tuple[int, int]] = []
        lo = 0
        for i, lvl in enumerate(self.levels):
            if lvl.host:
                self.segments.append((lo, i + 1))
                lo = i + 1
        self.segments.append((lo, len(self.levels)))

    def _group(self, kind: str, c: tuple, members: list[Ensemble]) -> Group:
        lay = self.layout
        n = sum(e.n_neurons for e in members)
        ins = [lay.pos(f"{e.name}.proj" if e.projection is not None else f"{e.name}.in") for e in members]
        d = [len(p) for p in ins]
        blocks = sum(di * e.n_neurons for di, e in zip(d, members))
        encs = [(np.asarray(e.encoders) * (np.asarray(e.gain) / e.radius)[:, None]) for e in members]  # (n_i, d_i)
        gather = None
        if sum(d) * n <= 2 * blocks + DENSE_SLACK:
            E = np.zeros((sum(d), n))
            r = k = 0
            for di, Ei in zip(d, encs):
                E[r:r + di, k:k + len(Ei)] = Ei.T
                r, k = r + di, k + len(Ei)
            enc = self.T(E)
        else:  # many small ensembles: (B, n, dmax) gathered inputs times padded encoders
            dmax = max(d)
            cols = np.zeros((n, dmax), np.int64)  # column 0 holds 0.0
            E = np.zeros((n, dmax))
            k = 0
            for p, Ei in zip(ins, encs):
                cols[k:k + len(Ei), :len(p)] = p
                E[k:k + len(Ei), :len(p)] = Ei
                k += len(Ei)
            gather, enc = torch.as_tensor(cols.ravel(), device=self.device), self.T(E)
        direct = None
        if any(e.name in self.direct for e in members):
            direct = self._c(np.concatenate([lay.pos(f"{e.name}.J") if e.name in self.direct
                                             else np.zeros(e.n_neurons, np.int64) for e in members]))
        first, last = members[0].name, members[-1].name
        span = lambda part: slice(lay.offsets[f"{first}.{part}"][0], lay.offsets[f"{last}.{part}"][1])  # noqa: E731
        return Group(kind, c, n, self._c(np.concatenate(ins)), enc, gather,
                     self.T(np.concatenate([e.bias for e in members])), direct,
                     span("act"), span("state"), span("s1"), span("s2"))

    def _matrix(self, c: Connection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, provider positions, target positions): u = M . buf[provider] goes to target."""
        lay = self.layout
        if c.weights is not None:
            return np.asarray(c.weights), lay.pos(f"{c.pre}.act"), lay.pos(f"{c.post}.J")
        out = len(c.post_index) if c.post_index is not None else c.post_size
        T = np.asarray(c.transform) if c.transform is not None else np.eye(out, c.mid_size)
        target = lay.pos(f"{c.post}.J" if c.post_neurons else f"{c.post}.in", c.post_index)
        if c.from_ensemble:
            return T @ np.asarray(c.decoders), lay.pos(f"{c.pre}.act"), target
        if c.function is not None:
            return T, lay.pos(f"{c.name}.fx"), target
        return T, lay.pos(c.pre, c.pre_index), target

    def _plan_connections(self, level: dict[str, int]) -> None:
        lay = self.layout
        links: list[list] = [[] for _ in self.levels]
        syn, y_pos, decay = [], [], []
        self.D0: dict[str, np.ndarray] = {}
        self.syn_learned: list[tuple] = []
        groups: dict[Synapse, list[int]] = {}  # state-space synapses by (kind, params): their y slots
        lowpass = [c for c in self.graph.of_type(Connection) if c.synapse is not None and not isinstance(c.synapse, Synapse)]
        other = [c for c in self.graph.of_type(Connection) if isinstance(c.synapse, Synapse)]
        for c in other:
            groups.setdefault(c.synapse, [])
        ordered = lowpass + [c for s in groups for c in other if c.synapse == s]  # each kind's slots contiguous
        same_step = [c for c in self.graph.of_type(Connection) if c.synapse is None]
        for c in same_step + ordered:
            if c.learned:  # the NEF build folded any transform into these decoders
                self.D0[c.name] = np.asarray(c.decoders)
                k = list(self.D0).index(c.name)
                pre = self._c(lay.pos(f"{c.pre}.act"))
                target = lay.pos(f"{c.post}.in", c.post_index)
            else:
                M, cols, target = self._matrix(c)
            if c.synapse is None:
                lvl = level[c.name] + (1 if c in self.fx_conns else 0)
                if c.learned:
                    self.levels[lvl].learned.append((k, pre, self._c(target)))
                else:
                    links[lvl].append((target, cols, M, c in self.fx_conns))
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
                syn.append((slots, cols, M))
        for lvl, entries in zip(self.levels, links):
            fx = [e[:3] for e in entries if e[3]]
            rest = [e[:3] for e in entries if not e[3]]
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
            self.learners.append((D_names.index(r.connection), self._c(lay.pos(f"{r.pre}.act")),
                                  self._c(lay.pos(r.error, r.error_index)),
                                  math.exp(-self.dt / r.pre_synapse) if r.pre_synapse else 0.0,
                                  r.learning_rate * self.dt / r.n_pre, r.n_pre))

    def _plan_probes(self) -> None:
        """Filtered probes first, then the unfiltered ones (copied each step)."""
        probes = sorted(self.graph.of_type(Probe), key=lambda p: not p.synapse)
        pos, decay = [], []
        self.probe_slices: dict[str, slice] = {}
        for p in probes:
            at = self.layout.pos(p.target, p.index)
            self.probe_slices[p.name.removeprefix("probe:")] = slice(len(pos), len(pos) + len(at))
            pos.extend(at)
            if p.synapse:
                decay.extend([math.exp(-self.dt / p.synapse)] * len(at))
        self.n_probe = len(pos)
        self.n_filtered = len(decay)
        self.probe_cols = self._c(pos) if pos else None
        self.probe_decay = self.T(decay)
        self.probe_keep = self.T(1.0 - np.asarray(decay, float))
        self.probes = self.graph.of_type(Probe)

    # -- state -------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0: signals, neuron and synapse states, learned decoders, probe filters.

        With ``seed``, initial voltages are drawn from it (as the cpu engine's reset(seed))."""
        B, lay = self.B, self.layout
        z = lambda *shape: torch.zeros((B, *shape), dtype=self.dtype, device=self.device)  # noqa: E731
        v0 = np.zeros(lay.size)
        spiking = [e for e in self.graph.of_type(Ensemble) if e.neuron.spiking]
        for k, e in enumerate(spiking):  # the cpu engine's initial voltages (nspec.seeds)
            v0[lay.slice(f"{e.name}.state")] = seeds.rng(e.seed, seeds.INITIAL_VOLTAGES).uniform(
                0.0, 1.0, size=e.n_neurons) if seed is None else \
                initial_voltages(e.n_neurons, seed, seeds.RESET_ENSEMBLES, k)
        for k, o in enumerate(self.neuron_layers):
            v0[lay.slice(f"{o.output}:v")] = L.initial_voltage(o) if seed is None or not o.neuron.spiking else \
                initial_voltages(o.size, seed, seeds.RESET_LAYERS, k)
        for s, value in self.constants:
            v0[s] = value.cpu().double().numpy()
        buf = self.T(v0).expand(B, -1).clone()
        state = {"buf": buf, "Y": z(self.ny), "P": z(self.n_probe),
                 "rates": torch.zeros(len(self.neuron_layers), dtype=self.dtype, device=self.device)}
        if hasattr(self, "state"):  # in place: a compiled step keeps running on the same tensors
            for k, t in state.items():
                self.state[k].copy_(t)
            for x in self.ssx:
                x.zero_()
            for name, D in self.D.items():
                D.copy_(self.T(self.D0[name]).expand(B, -1, -1))
            for tr in self.traces:
                tr.zero_()
        else:
            self.state = state
            self.ssx = [z(n_states, sl.stop - sl.start) for sl, _, _, _, _, n_states in self.state_space]
            self.D = {name: self.T(D).expand(B, -1, -1).clone() for name, D in self.D0.items()}
            self.traces = [z(n_pre) for *_, n_pre in self.learners]
        self.n_steps = 0
        self._table, self._table_start = None, 0

    def tensors(self) -> list[torch.Tensor]:
        """Every state tensor, in the order the segments take them."""
        s = self.state
        return [s["buf"], s["Y"], s["P"], s["rates"], *self.ssx, *self.D.values(), *self.traces]

    # -- host values ------------------------------------------------------------------
    def set_inputs(self, inputs: dict | None) -> None:
        """Host values checked and flattened by nspec.targets.simulator.HostInputs: (size,) or (B, size)."""
        buf = self.state["buf"]
        for name, value in (inputs or {}).items():
            buf[:, self.host[name]] = torch.as_tensor(np.array(value, dtype=float), dtype=self.dtype,
                                                      device=self.device)

    def _numpy(self, t: torch.Tensor) -> np.ndarray:
        return t.detach().to("cpu", torch.float64, copy=True).numpy()

    def _row(self) -> torch.Tensor:
        """The timed sources' values for the coming step (a row of the table, evaluated ahead)."""
        if not self.timed:
            return self._no_row
        k = self.n_steps + 1 - self._table_start
        if self._table is None or not 0 <= k < TABLE_STEPS:
            self._table_start, k = self.n_steps + 1, 0
            steps = np.arange(self._table_start, self._table_start + TABLE_STEPS)
            env = {"t": (steps * self.dt)[:, None], **self.params}
            self._table = self.T(np.concatenate([np.broadcast_to(fn(steps) if type(fn) is Noise else fn(env),
                                                                 (TABLE_STEPS, size)) for fn, size in self.timed],
                                                axis=1))
        return self._table[k]

    @property
    def _no_row(self) -> torch.Tensor:
        return self.state["rates"][:0]

    # -- one step ---------------------------------------------------------------------
    def segment(self, i: int, row: torch.Tensor, tensors: list[torch.Tensor]) -> torch.Tensor:
        """Run segment ``i`` of the step on the state tensors (in place); the last returns the probe row."""
        buf, Y, P, rates = tensors[:4]
        k = 4 + len(self.ssx)
        ssx, D, traces = tensors[4:k], tensors[k:k + len(self.D)], tensors[k + len(self.D):]
        lo, hi = self.segments[i]
        if i == 0:
            if self.timed:
                buf[:, self.timed_cols] = row
            if self.acc_hi > self.acc_lo:
                buf[:, self.acc_lo:self.acc_hi].zero_()
            if self.ny:
                _add(buf, self.y_cols, Y)
        for lvl in self.levels[lo:hi]:
            self._level(lvl, buf, D, rates)
        if i < len(self.segments) - 1:
            return buf[:, :0]
        return self._end(buf, Y, P, ssx, D, traces)

    def _level(self, lvl: Level, buf, D, rates) -> None:
        if lvl.fx_links is not None:
            lvl.fx_links.add_into(buf, buf)
        for src, dst, means, scales in lvl.projections:
            buf[:, dst] = project(buf[:, src], means, scales, xp=torch)
        for g in lvl.groups:
            if g.gather is None:
                J = torch.addmm(g.bias, _take(buf, g.x), g.enc) if g.enc.shape[0] else g.bias.expand(buf.shape[0], -1)
            else:
                x = buf.index_select(1, g.gather).view(buf.shape[0], g.n, -1)
                J = (x * g.enc).sum(2) + g.bias
            if g.direct is not None:
                J = J + _take(buf, g.direct)
            v, s1, s2 = buf[:, g.v], buf[:, g.s1], buf[:, g.s2]
            out, nv, n1, n2 = N.step(g.kind, J, v, s1, s2, g.c, self.dt)
            buf[:, g.act] = out
            for old, new in ((v, nv), (s1, n1), (s2, n2)):
                if new is not old:
                    old.copy_(new)
        for o, fn, src, dst, kernel, bias, k in lvl.layers:
            x = _take(buf, src)
            if k is None:
                buf[:, dst] = fn(x, o, kernel, bias)
            elif self.layer_mode == "rate":
                y, r = fn(x, o, self.dt)
                rates[k] += r.sum()
                buf[:, dst] = y
            else:
                v = buf[:, self.layout.slice(f"{o.output}:v")]
                s1 = buf[:, self.layout.slice(f"{o.output}:s1")]
                s2 = buf[:, self.layout.slice(f"{o.output}:s2")]
                r, nv, n1, n2 = N.step(o.neuron.kind, o.scale * x, v, s1, s2,
                                       N.params(o.neuron.kind, o.neuron.params(), self.dt), self.dt)
                for old, new in ((v, nv), (s1, n1), (s2, n2)):
                    if new is not old:
                        old.copy_(new)
                rates[k] += r.sum()
                buf[:, dst] = r / o.scale
        for kind, src, dst in lvl.nodes:
            buf[:, dst] = buf[:, src].sum(dim=1, keepdim=True) if kind == "sum" else buf[:, src]
        if lvl.links is not None:
            lvl.links.add_into(buf, buf)
        for k, pre, target in lvl.learned:
            _add(buf, target, (D[k] * _take(buf, pre).unsqueeze(1)).sum(dim=2))  # (torch's float64 bmm is slow on CPU)

    def _end(self, buf, Y, P, ssx, D, traces) -> torch.Tensor:
        if self.ny:
            U = self.syn.value(buf, self.ny)
            for k, pre, slots in self.syn_learned:
                _add(U, slots, (D[k] * _take(buf, pre).unsqueeze(1)).sum(dim=2))
            if self.n_low:
                Y[:, :self.n_low].mul_(self.y_decay).add_(U[:, :self.n_low] * self.y_keep)
            for (sl, A, Bm, Cs, Ds, _), x in zip(self.state_space, ssx):
                u = U[:, sl]
                Y[:, sl] = torch.einsum("i,bik->bk", Cs, x) + Ds * u
                x.copy_(torch.einsum("ij,bjk->bik", A, x) + Bm[None, :, None] * u[:, None, :])
        for (k, pre, err, decay, scale, _), tr in zip(self.learners, traces):
            tr.mul_(decay).add_(_take(buf, pre), alpha=1.0 - decay)
            D[k].sub_(scale * _take(buf, err).unsqueeze(2) * tr.unsqueeze(1))
        if not self.n_probe:
            return P.clone()
        x = _take(buf, self.probe_cols)
        f = self.n_filtered
        if f:
            P[:, :f].mul_(self.probe_decay).add_(x[:, :f] * self.probe_keep)
        if f < self.n_probe:
            P[:, f:] = x[:, f:]
        return P.clone()

    def _host(self, lvl: Level) -> None:
        buf = self.state["buf"]
        t = (self.n_steps + 1) * self.dt
        for fn, src, dst, size in lvl.host_nodes:
            y = fn({"x": self._numpy(buf[:, src]), "t": t, **self.params})
            buf[:, dst] = self.T(np.broadcast_to(y, (self.B, size)))
        for fn, pre, dst, size in lvl.host_functions:
            y = fn({"x": self._numpy(_take(buf, pre)), **self.params})
            buf[:, dst] = self.T(np.broadcast_to(y, (self.B, size)))

    @torch.no_grad()
    def forward(self) -> torch.Tensor:
        """One step; returns the probe row (B, probes), a new tensor."""
        row, tensors = self._row(), self.tensors()
        run = self.compiled.run if self.compiled is not None else None
        last = len(self.segments) - 1
        for i, (lo, hi) in enumerate(self.segments):
            out = run(i, row, tensors) if run is not None else self.segment(i, row, tensors)
            if i < last:
                self._host(self.levels[hi - 1])
        self.n_steps += 1
        return out

    def layer_rate_sums(self) -> dict[str, float]:
        r = self._numpy(self.state["rates"])
        return {o.name: float(r[k]) for k, o in enumerate(self.neuron_layers)}


class Compiled:
    """Each segment of the step compiled ahead of time (torch.export, then AOTInductor) and run by its loader.

    A package is built once for a (graph, batch, dtype, device, layer mode) and kept under
    torch's inductor cache directory (``TORCHINDUCTOR_CACHE_DIR``), named by a hash of the
    segment's exported program, so a later process loads it in well under a second. The
    compiled segments compute the same operations as the eager ones (inductor may fuse and
    reorder float operations: agreement is tested, not bitwise)."""

    def __init__(self, net: Network):
        from torch._inductor import aoti_compile_and_package, aoti_load_package
        from torch._inductor.runtime.cache_dir_utils import cache_dir

        self.loaders = []
        tensors, row = net.tensors(), net._row()
        if row.numel() == 0:
            row = row.clone()
        folder = __import__("pathlib").Path(cache_dir()) / "nspec"
        folder.mkdir(parents=True, exist_ok=True)
        saved = [t.clone() for t in tensors]
        for i in range(len(net.segments)):
            module = _Segment(net, i)
            ep = torch.export.export(module, (row, *tensors))
            key = hashlib.sha256(f"{torch.__version__} {net.device} {ep.graph_module.code}".encode())
            for name, c in sorted(ep.constants.items()) + sorted(ep.state_dict.items()):
                key.update(name.encode())
                key.update(c.detach().cpu().contiguous().numpy().tobytes())
            path = folder / f"step-{key.hexdigest()[:24]}.pt2"
            if not path.exists():
                tmp = path.with_suffix(f".{__import__('os').getpid()}.tmp.pt2")
                aoti_compile_and_package(ep, package_path=str(tmp))
                tmp.replace(path)
            self.loaders.append(aoti_load_package(str(path)).loader)
        for t, s in zip(tensors, saved):  # export traced on the real tensors: back to the state before it
            t.copy_(s)

    def run(self, i: int, row: torch.Tensor, tensors: list) -> torch.Tensor:
        return self.loaders[i].run([row, *tensors])[0]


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
                 compile: bool = False):
        dt = {"float32": torch.float32, "float64": torch.float64}[str(dtype)]
        self.net = Network(graph, batch, device, dt, layer_mode, compile)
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
        row = net()
        if not self._pending:
            self._pending_first = net.n_steps - 1
        self._pending.append(row)
        if len(self._pending) >= 1024:
            self._flush_steps()
        if not net.outputs:
            return {}
        out, lo = net._numpy(_take(net.state["buf"], net.output_cols)), 0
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
        P = self.net._numpy(self.net.state["P"])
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
