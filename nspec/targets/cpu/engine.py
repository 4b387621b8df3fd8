"""The ``cpu`` engine: the executable definition of nspec's semantics.

Planning (once, at build time) lays every signal out in one flat buffer and
writes a step as a program of compiled kernel instructions (``Plan._assemble``,
``kernels.run``), run by one call where no host Python (nodes, layer ops)
interrupts it:

1. host values (set by step() or run(), kept until set again) are checked finite,
   then sources write their values (a precomputed table for functions of t and noise);
2. every synapse delivers last step's state into its post accumulator
   (accumulators are zeroed first): the one-step delay of a synapse;
3. level by level through the same-step graph (``synapse: null`` links):
   input projections, encoding and neuron updates (one kernel per neuron
   kind; spiking neurons also list their spikes), layer ops (one call per layer, nspec/targets/cpu/layers.py), host
   nodes and functions, then the level's same-step connections
   as one column-compressed matrix over the buffer (spiking columns visited
   through the spike list);
4. synapse states take this step's inputs: y <- c y + (1 - c) u for every lowpass
   (one LOWPASS instruction), y = Cs x + Ds u, x <- A x + B u for each group of
   synapses of another kind and the same parameters (nspec.kinds.synapses; see
   synapses.SYNAPSE_KERNELS);
5. PES moves learned decoders (after this step read them);
6. probes filter and record.

The first step has t = dt. Initial voltages are U(0, 1) from each ensemble's
seed, so runs are bit-identical for a fixed seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ... import expr, seeds
from .. import check_finite_run
from ..simulator import F64, SimulatorBase, initial_voltages
from ...ir import PES, Connection, Ensemble, Graph, Node, Probe, Sink, Source, Synapse
from ...kinds.synapses import discretise, kind_of, step_form
from ...ir.layers import LAYER_OPS, LayerNeuron
from ...kinds.neurons import NEURONS
from ...noise import KINDS as NOISE_KINDS, Noise
from . import kernels as K
from . import layers as layer_kernels

INT = np.int64
TABLE_STEPS = 1024  # function-of-t sources are evaluated this many steps at a time
# step() records into blocks of this size: numpy gives arrays of 4 MiB and more transparent huge
# pages where the kernel allows, so keeping every step's probes faults once per 2 MiB, not per 4 KiB
STEP_BLOCK_BYTES = 1 << 23


class Layout:
    """Buffer positions of every signal; accumulators (.in, .J) are contiguous."""

    def __init__(self) -> None:
        self.offsets: dict[str, tuple[int, int]] = {}
        self.size = 1  # position 0 always holds 0.0 (the 'no direct current' slot)

    def add(self, name: str, size: int) -> int:
        lo = self.size
        self.offsets[name] = (lo, lo + size)
        self.size += size
        return lo

    def pos(self, name: str, index=None) -> np.ndarray:
        lo, hi = self.offsets[name]
        p = np.arange(lo, hi, dtype=INT)
        return p if index is None else p[list(index)]

    def slice(self, name: str) -> slice:
        lo, hi = self.offsets[name]
        return slice(lo, hi)


class Pools:
    """The int and float pools of the step program: arrays go in, offsets come out."""

    def __init__(self, dtype) -> None:
        self.dtype = dtype
        self._ints: list[np.ndarray] = []
        self._floats: list[np.ndarray] = []
        self.ni = self.nf = 0

    def i(self, a) -> int:
        a = np.asarray(a, INT).ravel()
        self._ints.append(a)
        self.ni += a.size
        return self.ni - a.size

    def f(self, a) -> int:
        a = np.asarray(a, self.dtype).ravel()
        self._floats.append(a)
        self.nf += a.size
        return self.nf - a.size

    def finish(self) -> tuple[np.ndarray, np.ndarray]:
        # one spare slot each: never empty
        return (np.concatenate(self._ints + [np.zeros(1, INT)]),
                np.concatenate(self._floats + [np.zeros(1, self.dtype)]))


def _row(op: int, *args: int) -> list[int]:
    return [op, *map(int, args)] + [0] * (K.WIDTH - 1 - len(args))


def _by_synapse_group(conns: list[Connection]) -> list[Connection]:
    """Connections in graph order, except that those of a synapse kind other than lowpass
    move to the end, gathered by (kind, params): each group's states are contiguous."""
    groups: dict[Synapse, list[Connection]] = {}
    for c in conns:
        if isinstance(c.synapse, Synapse):
            groups.setdefault(c.synapse, []).append(c)
    return [c for c in conns if not isinstance(c.synapse, Synapse)] + [c for cs in groups.values() for c in cs]


@dataclass
class StateSpaceGroup:
    """Synapses of one (kind, params) other than lowpass: y slots lo .. lo + m, state x (m, n) flat."""

    lo: int
    m: int
    x: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Cs: np.ndarray
    Ds: float


@dataclass
class Group:
    """Ensembles of one neuron kind at one level, stepped by one kernel call."""

    kind: int
    names: list[str]
    act_lo: int  # buffer position of the group's first activity
    n: int
    volt_lo: int  # buffer position of the group's first voltage
    seg_in: np.ndarray
    seg_dim: np.ndarray
    seg_row: np.ndarray
    seg_direct: np.ndarray  # buffer position of an ensemble's full-weight input (.J), or -1
    seg_p: np.ndarray  # (ensembles, N_CONST): the kind's constants
    enc: np.ndarray
    bias: np.ndarray
    state: np.ndarray  # the kind's extra state rows (refractory clocks, adaptation), n each
    rows: int
    J: np.ndarray


@dataclass
class Sparse:
    """Column-compressed contributions: target[rows] += data * buf[cols].

    Columns that are activities of spiking neurons (mostly zero) are kept apart and
    visited through the step's spike list: a spike at buffer position q in
    [ev_lo, ev_lo + ev_span) is column ev_col[q - ev_lo] (-1 where q is not a column
    here) of (ev_ptr, ev_rows, ev_data), or column q - ev_lo where ev_col is empty."""

    cols: np.ndarray
    colptr: np.ndarray
    rows: np.ndarray
    data: np.ndarray
    ev_lo: int
    ev_span: int
    ev_col: np.ndarray
    ev_ptr: np.ndarray
    ev_rows: np.ndarray
    ev_data: np.ndarray

    @staticmethod
    def build(entries: list[tuple[np.ndarray, np.ndarray, np.ndarray]], n_target: int, n_buf: int,
              dtype, spiking: np.ndarray) -> "Sparse | None":
        """``spiking``: a mask over buffer positions of the activities that go in the spike list."""
        entries = [e for e in entries if e[0].size]
        if not entries:
            return None
        rows = np.concatenate([e[0] for e in entries])
        cols = np.concatenate([e[1] for e in entries])
        vals = np.concatenate([e[2] for e in entries])
        m = sp.csc_array((vals, (rows, cols)), shape=(n_target, n_buf))
        m.sum_duplicates()
        m.eliminate_zeros()
        used = np.flatnonzero(np.diff(m.indptr))
        ev = used[spiking[used]]
        scan = used[~spiking[used]]

        def part(c):
            sub = m[:, c]
            return sub.indptr.astype(INT), sub.indices.astype(INT), sub.data.astype(dtype)

        ptr, r, d = part(scan)
        eptr, er, ed = part(ev)
        lo = int(ev.min()) if ev.size else 0
        span = int(ev.max()) - lo + 1 if ev.size else 0
        if span == ev.size:  # every position of the span is a column: no map
            ev_col = np.zeros(0, INT)
        else:
            ev_col = np.full(span, -1, INT)
            ev_col[ev - lo] = np.arange(ev.size)
        return Sparse(scan.astype(INT), ptr, r, d, lo, span, ev_col, eptr, er, ed)


@dataclass
class Level:
    projections: list[tuple[slice, slice, np.ndarray, np.ndarray]] = field(default_factory=list)
    groups: list[Group] = field(default_factory=list)
    nodes: list[tuple] = field(default_factory=list)  # (kind, in slice, out slice, expr or None)
    functions: list[tuple] = field(default_factory=list)  # (pre positions, out slice, expr)
    links: Sparse | None = None
    learned: list[tuple] = field(default_factory=list)  # (D, pre_lo, tpos, events)
    layers: list = field(default_factory=list)  # planned layer ops, each called with the buffer


@dataclass
class Learner:
    D: np.ndarray
    trace: np.ndarray
    pre_lo: int
    err: np.ndarray
    decay: float
    scale: float


class Plan:
    """Everything a step needs, computed once from a built graph."""

    def __init__(self, graph: Graph, dtype=np.float64):
        self.graph = graph
        self.dt = graph.dt
        self.dtype = np.dtype(dtype)
        self.params = dict(graph.params)
        self.layout = Layout()
        self.ops = graph.by_name()
        self._lay_out()
        self.levels = self._levels()
        self._plan_ensembles()  # finishes the layout and allocates the buffer
        self._plan_sources()
        self._plan_nodes_and_functions()
        self._plan_connections()
        self._plan_learning()
        self._plan_layers()
        self._plan_probes()
        self._assemble()

    # -- layout ----------------------------------------------------------------
    def _lay_out(self) -> None:
        L = self.layout
        g = self.graph
        for o in g.of_type(Source):
            L.add(o.name, o.size)
        for o in g.of_type(Node):
            L.add(o.name, o.size_out)
        self.fx_conns = [c for c in g.of_type(Connection) if c.function is not None and not c.from_ensemble]
        for c in self.fx_conns:
            L.add(f"{c.name}.fx", c.mid_size)
        for e in g.of_type(Ensemble):
            if e.projection is not None:
                L.add(f"{e.name}.proj", e.represented)
        self.layer_ops = [o for o in g.ops if isinstance(o, LAYER_OPS)]
        sizes = g.signal_sizes()
        for o in self.layer_ops:
            L.add(o.output, sizes[o.output])
        # activities and voltages (contiguous per group) and accumulators: laid out in _plan_ensembles

    def _levels(self) -> dict[str, int]:
        """Same-step depth of every computing object (sources, ensembles, nodes, .fx values)."""
        g = self.graph
        deps: dict[str, set[str]] = {o.name: set() for o in g.ops if isinstance(o, (Source, Ensemble, Node, Sink))}
        for c in self.fx_conns:
            deps[f"{c.name}.fx"] = {c.pre}
        for c in g.of_type(Connection):
            if c.synapse is None:
                deps[c.post].add(f"{c.name}.fx" if c in self.fx_conns else c.pre)
        for o in self.layer_ops:  # keyed by the signal each writes; a sink's input by the sink
            deps[o.output] = {o.input.removesuffix(".in")}
        level: dict[str, int] = {}
        for root in deps:  # post-order with an explicit stack: same-step chains may be thousands long
            stack, opened = [root], set()
            while stack:
                n = stack[-1]
                todo = [d for d in deps[n] if d not in level]
                if n in level or (todo and n in opened):  # done, or a cycle (verified absent): no recursion
                    level.setdefault(n, -1)
                    stack.pop()
                elif todo:
                    opened.add(n)
                    stack.extend(todo)
                else:
                    level[n] = 1 + max((level[d] for d in deps[n]), default=-1)
                    stack.pop()
        self.n_levels = 1 + max(level.values(), default=0)
        return level

    # -- sources ------------------------------------------------------------------
    def _plan_sources(self) -> None:
        self.host: dict[str, slice] = {}
        self.timed: list[tuple[slice, expr.Expr | Noise, int]] = []
        for o in self.graph.of_type(Source):
            s = self.layout.slice(o.name)
            if o.source == "constant":
                self.buf[s] = np.broadcast_to(np.asarray(o.value, dtype=self.dtype), (o.size,))
            elif o.source == "function":
                self.timed.append((s, expr.parse(o.function, {"t"} | set(self.params)), o.size))
            elif o.source in NOISE_KINDS:
                self.timed.append((s, Noise(o, self.dt), o.size))
            else:
                self.host[o.name] = s

    # -- ensembles ----------------------------------------------------------------
    def _plan_ensembles(self) -> None:
        L = self.layout
        ens = self.graph.of_type(Ensemble)
        by_group: dict[tuple[int, str], list[Ensemble]] = {}
        for e in ens:
            by_group.setdefault((self.levels[e.name], e.neuron.kind), []).append(e)
        planned = []
        for (lvl, kind), members in sorted(by_group.items()):
            n = sum(e.n_neurons for e in members)
            act_lo = L.size
            for e in members:
                L.add(f"{e.name}.act", e.n_neurons)
            volt_lo = L.size
            for e in members:
                L.add(f"{e.name}.state", e.n_neurons)
            planned.append((lvl, kind, members, slice(act_lo, act_lo + n), slice(volt_lo, volt_lo + n)))
        self.acc_lo = L.size
        for sig in self.graph.signals:  # every summed input, also of a pruned object that is probed
            if sig.name.endswith(".in"):
                L.add(sig.name, sig.size)
        self.direct = {c.post for c in self.graph.of_type(Connection) if c.weights is not None or c.post_neurons}
        for e in ens:
            if e.name in self.direct:
                L.add(f"{e.name}.J", e.n_neurons)
        self.acc_hi = L.size
        self.buf = np.zeros(L.size, dtype=self.dtype)
        self.spiking = np.zeros(L.size, bool)  # activities that go in the spike list
        for lvl, kind, members, act, volt in planned:
            if NEURONS[kind].spiking:
                self.spiking[act] = True
        self.level_plans = [Level() for _ in range(self.n_levels)]
        for lvl, kind, members, act, volt in planned:
            self.level_plans[lvl].groups.append(self._group(kind, members, act, volt))
            for e in members:
                if e.projection is not None:
                    self.level_plans[lvl].projections.append(
                        (L.slice(f"{e.name}.in"), L.slice(f"{e.name}.proj"),
                         np.asarray(e.projection.means, float), np.asarray(e.projection.scales, float)))

    def _group(self, kind: str, members: list[Ensemble], act: slice, volt: slice) -> Group:
        L, dt, dtype = self.layout, self.dt, self.dtype
        seg_in, seg_dim, seg_row, seg_direct, seg_p, enc, bias = [], [], [0], [], [], [], []
        for e in members:
            seg_in.append(L.offsets[f"{e.name}.proj" if e.projection is not None else f"{e.name}.in"][0])
            seg_dim.append(e.represented)
            seg_row.append(seg_row[-1] + e.n_neurons)
            seg_direct.append(L.offsets[f"{e.name}.J"][0] if e.name in self.direct else -1)
            enc.append((np.asarray(e.encoders) * (np.asarray(e.gain) / e.radius)[:, None]).T.ravel())
            bias.append(e.bias)
            seg_p.append(K.constants(kind, e.neuron.params(), dt))
            if e.neuron.spiking:
                rng = seeds.rng(e.seed, seeds.INITIAL_VOLTAGES)
                lo, hi = L.offsets[f"{e.name}.state"]
                self.buf[lo:hi] = rng.uniform(0.0, 1.0, size=e.n_neurons)
        total = act.stop - act.start
        ints = lambda parts: np.asarray(parts, INT)  # noqa: E731
        entry = K.NEURON_KERNELS[kind]
        rows = max(entry.state_rows, 1)
        return Group(entry.id, [e.name for e in members], act.start, total, volt.start,
                     ints(seg_in), ints(seg_dim), ints(seg_row), ints(seg_direct), np.asarray(seg_p, dtype),
                     np.concatenate(enc).astype(dtype), np.concatenate(bias).astype(dtype),
                     np.zeros(rows * total, dtype), rows, np.zeros(total, dtype))

    # -- nodes and host functions ----------------------------------------------------
    def _plan_nodes_and_functions(self) -> None:
        L = self.layout
        names = {"x", "t"} | set(self.params)
        for n in self.graph.of_type(Node):
            fn = expr.parse(n.function, names) if n.function else None
            self.level_plans[self.levels[n.name]].nodes.append(
                (n.node, L.slice(f"{n.name}.in"), L.slice(n.name), fn))
        for c in self.fx_conns:
            fn = expr.parse(c.function, {"x"} | set(self.params))
            pre = L.pos(c.pre, c.pre_index)
            self.level_plans[self.levels[f"{c.name}.fx"]].functions.append((pre, L.slice(f"{c.name}.fx"), fn))

    # -- connections ----------------------------------------------------------------------
    def _matrix(self, c: Connection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, provider positions, target positions): u = M . buf[provider] goes to target."""
        L = self.layout
        if c.weights is not None:
            return np.asarray(c.weights), L.pos(f"{c.pre}.act"), L.pos(f"{c.post}.J")
        out = len(c.post_index) if c.post_index is not None else c.post_size
        T = np.asarray(c.transform) if c.transform is not None else np.eye(out, c.mid_size)
        target = L.pos(f"{c.post}.J" if c.post_neurons else f"{c.post}.in", c.post_index)
        if c.from_ensemble:
            return T @ np.asarray(c.decoders), L.pos(f"{c.pre}.act"), target
        if c.function is not None:
            return T, L.pos(f"{c.name}.fx"), target
        return T, L.pos(c.pre, c.pre_index), target

    def _provider_level(self, c: Connection) -> int:
        return self.levels[f"{c.name}.fx"] if c in self.fx_conns else self.levels[c.pre]

    def _plan_connections(self) -> None:
        n_buf = self.layout.size
        links: list[list] = [[] for _ in range(self.n_levels)]
        syn_entries, y_pos, decay = [], [], []
        self.syn_learned: list[tuple] = []
        self.learned_D: dict[str, tuple[np.ndarray, int]] = {}
        groups: dict[Synapse, int] = {}  # synapse -> its number of filtered components
        for c in _by_synapse_group(self.graph.of_type(Connection)):
            if c.learned:  # the NEF build folded any transform into these decoders
                D = np.array(c.decoders, dtype=self.dtype)  # the one writable copy PES updates
                pre_lo = self.layout.offsets[f"{c.pre}.act"][0]
                target = self.layout.pos(f"{c.post}.in", c.post_index)
                self.learned_D[c.name] = (D, pre_lo)
            else:
                M, cols, target = self._matrix(c)
            if c.synapse is None:
                if c.learned:
                    self.level_plans[self._provider_level(c)].learned.append(
                        (D, pre_lo, target, bool(self.spiking[pre_lo])))
                else:
                    r, k = np.nonzero(M)
                    links[self._provider_level(c)].append((target[r], cols[k], M[r, k]))
                continue
            base = len(y_pos)
            y_pos.extend(target)
            if isinstance(c.synapse, Synapse):
                groups[c.synapse] = groups.get(c.synapse, 0) + len(target)
            else:  # a lowpass: the LOWPASS instruction's states, all before the other kinds'
                decay.extend([math.exp(-self.dt / c.synapse)] * len(target))
            if c.learned:
                self.syn_learned.append((D, pre_lo, np.arange(base, base + len(target), dtype=INT),
                                         bool(self.spiking[pre_lo])))
            else:
                r, k = np.nonzero(M)
                syn_entries.append((base + r, cols[k], M[r, k]))
        for lvl, entries in enumerate(links):
            self.level_plans[lvl].links = Sparse.build(entries, n_buf, n_buf, self.dtype, self.spiking)
        self.y = np.zeros(len(y_pos), self.dtype)
        self.u = np.zeros(len(y_pos), self.dtype)
        self.y_pos = np.asarray(y_pos, INT)
        self.y_decay = np.asarray(decay, self.dtype)
        self.syn = Sparse.build(syn_entries, len(y_pos), n_buf, self.dtype, self.spiking)
        self.state_space = self._plan_state_space(groups, len(decay))

    def _plan_state_space(self, groups: dict[Synapse, int], lo: int) -> list[StateSpaceGroup]:
        """Synapses of a kind other than lowpass: one group per (kind, params), y slots from ``lo`` on."""
        out = []
        for syn, m in groups.items():
            kind, params = kind_of(syn)
            A, B, Cs, Ds = step_form(discretise(kind, params, self.dt))
            out.append(StateSpaceGroup(lo, m, np.zeros(A.shape[0] * m, self.dtype), A, B, Cs, Ds))
            lo += m
        return out

    def _plan_learning(self) -> None:
        self.learners: list[Learner] = []
        for r in self.graph.of_type(PES):
            D, pre_lo = self.learned_D[r.connection]
            err = self.layout.pos(r.error, r.error_index)
            decay = math.exp(-self.dt / r.pre_synapse) if r.pre_synapse else 0.0
            self.learners.append(Learner(D, np.zeros(r.n_pre, self.dtype), pre_lo, err, decay,
                                         r.learning_rate * self.dt / r.n_pre))

    def _plan_layers(self) -> None:
        self.neuron_layers: list[layer_kernels.NeuronStep] = []
        for o in self.layer_ops:
            step = layer_kernels.plan(o, self.layout, self.dtype, self.dt)
            self.level_plans[self.levels[o.output]].layers.append(step)
            if isinstance(o, LayerNeuron):
                self.neuron_layers.append(step)

    def _plan_probes(self) -> None:
        pos, decay, gain = [], [], []
        self.probe_slices: dict[str, slice] = {}
        for p in self.graph.of_type(Probe):
            at = self.layout.pos(p.target, p.index)
            self.probe_slices[p.name.removeprefix("probe:")] = slice(len(pos), len(pos) + len(at))
            pos.extend(at)
            decay.extend([math.exp(-self.dt / p.synapse) if p.synapse else 0.0] * len(at))
            gain.extend([1.0 if p.gain is None else p.gain] * len(at))
        self.probe_pos = np.asarray(pos, INT)
        self.probe_decay = np.asarray(decay, self.dtype)
        self.probe_gain = np.asarray(gain, self.dtype)
        self.outputs = {o.name: self.layout.slice(f"{o.name}.in") for o in self.graph.of_type(Sink)
                        if o.sink in ("output", "actuator")}


    # -- the step program ------------------------------------------------------------------
    def _assemble(self) -> None:
        """Pack the planned arrays into the pools and write the step as instructions.

        ``schedule`` alternates (lo, hi) ranges of compiled instructions with the levels
        whose host Python (layers, nodes, functions) runs between a level's ensembles and
        its same-step links. State the Python side keeps using (learned decoders, traces,
        synapse states, refractory clocks) becomes views into the float pool.
        """
        P = Pools(self.dtype)
        code: list[list[int]] = []
        state: list[tuple[object, str, int]] = []  # (owner, attribute, offset): re-pointed at the pool

        def keep(owner, attr: str) -> int:
            off = P.f(getattr(owner, attr))
            state.append((owner, attr, off))
            return off

        D_off = {id(D): P.f(D) for D, _ in self.learned_D.values()}
        self.n_sp = int(self.spiking.sum()) + 1  # at most one spike a spiking neuron a step, and a spare slot
        self.sp = P.i(np.zeros(self.n_sp))  # the step's spike list (buffer positions)
        self.ns = P.i([0])
        y, u = keep(self, "y"), keep(self, "u")
        if self.host:  # host values persist until set again: checked each step, before anything reads them
            pos = np.concatenate([np.arange(s.start, s.stop) for s in self.host.values()])
            code.append(_row(K.CHECK, len(pos), P.i(pos)))
        if self.timed:
            pos = np.concatenate([np.arange(s.start, s.stop) for s, _, _ in self.timed])
            self.table = np.zeros((TABLE_STEPS, len(pos)), self.dtype)
            code.append(_row(K.SOURCES, keep(self, "table"), len(pos), P.i(pos)))
        code.append(_row(K.DELIVER, self.acc_lo, self.acc_hi, y, len(self.y), P.i(self.y_pos)))

        def accumulate(m: Sparse, into_f: bool, row_off: int = 0) -> list[int]:
            return _row(K.ACCUMULATE, into_f, P.i(m.cols), len(m.cols), P.i(m.colptr), P.i(m.rows + row_off),
                        P.f(m.data), len(m.data), m.ev_lo, P.i(m.ev_col), len(m.ev_col), P.i(m.ev_ptr),
                        P.i(m.ev_rows + row_off), P.f(m.ev_data), len(m.ev_data), m.ev_span)

        schedule: list = []
        lo = 0
        for level in self.level_plans:
            for src, dst, means, scales in level.projections:
                code.append(_row(K.PROJECT, src.start, dst.start, src.stop - src.start, P.f(means), P.f(scales)))
            for g in level.groups:
                segs = P.i(np.concatenate([g.seg_in, g.seg_dim, g.seg_row, g.seg_direct]))
                code.append(_row(K.ENSEMBLES, g.kind, len(g.seg_in), segs, P.f(g.seg_p), P.f(g.enc), len(g.enc),
                                 P.f(g.bias), g.n, P.f(g.J), g.act_lo, g.volt_lo, keep(g, "state"), g.rows))
            if level.layers or level.nodes or level.functions:
                schedule += [(lo, len(code)), level]
                lo = len(code)
            if level.links is not None:
                code.append(accumulate(level.links, False))
            for D, pre_lo, tpos, events in level.learned:
                code.append(_row(K.DENSE_OUT, 0, D_off[id(D)], *D.shape, pre_lo, P.i(tpos), events))
        if self.syn is not None:
            code.append(accumulate(self.syn, True, u))
        for D, pre_lo, upos, events in self.syn_learned:
            code.append(_row(K.DENSE_OUT, 1, D_off[id(D)], *D.shape, pre_lo, P.i(upos + u), events))
        if self.y_decay.size:
            code.append(_row(K.LOWPASS, y, u, P.f(self.y_decay), len(self.y_decay)))
        for grp in self.state_space:
            n = len(grp.B)
            code.append(_row(K.STATE_SPACE, y + grp.lo, u + grp.lo, keep(grp, "x"), grp.m, n, P.f(grp.A),
                             P.f(grp.B), P.f(grp.Cs), P.f([grp.Ds]), P.f(np.zeros(n))))
        for r in self.learners:
            code.append(_row(K.PES, D_off[id(r.D)], *r.D.shape, keep(r, "trace"), r.pre_lo, P.i(r.err),
                             P.f([r.decay, r.scale])))
        if self.probe_pos.size:
            n = len(self.probe_pos)
            self.probe_state = np.zeros(n, self.dtype)
            code.append(_row(K.PROBE, n, P.i(self.probe_pos), P.f(self.probe_decay), P.f(self.probe_gain),
                             keep(self, "probe_state")))
        schedule.append((lo, len(code)))
        self.schedule = [s for s in schedule if not (isinstance(s, tuple) and s[0] == s[1])]
        self.code = np.asarray(code, INT).reshape(-1, K.WIDTH)
        self.I, self.F = P.finish()
        for owner, attr, off in state:
            a = getattr(owner, attr)
            setattr(owner, attr, self.F[off:off + a.size].reshape(a.shape))
        views = {id(D): self.F[D_off[id(D)]:D_off[id(D)] + D.size].reshape(D.shape)
                 for D, _ in self.learned_D.values()}
        for r in self.learners:
            r.D = views[id(r.D)]
        self.learned_D = {name: (views[id(D)], pre_lo) for name, (D, pre_lo) in self.learned_D.items()}


class Simulator(SimulatorBase):
    """Runs a built graph on the cpu: ``step(inputs) -> outputs`` and ``run(duration) -> probes``.

    The shared API (``data``, ``trange``, ``reset``, ``close``, host input checks) is
    :class:`nspec.targets.simulator.SimulatorBase`'s. step() has the kernel write its
    probe row straight into a block (``STEP_BLOCK_BYTES``) that goes into the data
    when full, or as a copy when the data is read; reset() restores the pools
    (buffer, float and int state) copied after planning, in place.
    """

    def __init__(self, graph: Graph, dtype=np.float64):
        self.plan = Plan(graph, dtype)
        self._graph = graph
        p = self.plan
        self.n_steps = 0
        self._table_start = None  # step the timed-source table's first row is for
        self.probe_names = list(p.probe_slices)
        self.input_names = list(p.host)
        self.output_names = list(p.outputs)
        self._init_api(graph.dt, {name: (0, s.stop - s.start) for name, s in p.probe_slices.items()},
                       [o for o in graph.of_type(Source) if o.name in p.host], probe_ops=graph.of_type(Probe))
        self._fast_inputs = {name: (s, (s.stop - s.start,)) for name, s in p.host.items()}
        self._built = (p.buf.copy(), p.F.copy(), p.I.copy())  # the t = 0 state reset() restores
        self.keep_data = True  # False: step() records only what probes() reads (the loihi emulator's host part)
        self._new_block()
        self._last = (self._block, -1)  # where probes() reads outside the block: a record and its row

    @property
    def time(self) -> float:
        return self.n_steps * self.dt

    def layer_rates(self) -> dict[str, float]:
        """Mean firing rate (Hz, over neurons and steps so far) of every neuron layer, by op name."""
        steps = max(self.n_steps, 1)
        return {s.op.name: s.total / (steps * s.op.size) for s in self.plan.neuron_layers}

    # -- state ------------------------------------------------------------------------
    def _reset(self, seed: int | None) -> None:
        p = self.plan
        buf, F, I = self._built
        p.buf[:], p.F[:], p.I[:] = buf, F, I  # in place: the step program holds views of the pools
        spiking = [e for e in p.graph.of_type(Ensemble) if e.neuron.spiking]
        for k, s in enumerate(p.neuron_layers):
            s.v[:] = s.v0 if seed is None or not s.op.neuron.spiking else initial_voltages(s.v.size, seed, seeds.RESET_LAYERS, k)
            s.ref[:] = 0.0
            s.total = 0.0
        if seed is not None:
            for k, e in enumerate(spiking):
                p.buf[p.layout.slice(f"{e.name}.state")] = initial_voltages(e.n_neurons, seed, seeds.RESET_ENSEMBLES, k)
        self.n_steps = 0
        self._table_start = None
        self._block_i = 0  # the block is reused: the data that held its rows is cleared
        self._last = (self._block, -1)

    def _weights(self, c: Connection) -> np.ndarray:
        """A learned connection's decoders as PES left them (the pool the step program updates), else as built."""
        if c.name in self.plan.learned_D:
            return np.array(self.plan.learned_D[c.name][0], dtype=float)
        return self._built_weights(c)

    def _new_block(self) -> None:
        n = len(self.plan.probe_pos)
        rows = max(1, min(1 << 16, STEP_BLOCK_BYTES // (self.plan.dtype.itemsize * max(n, 1))))
        self._block = np.zeros((rows, n), self.plan.dtype)  # pages are committed as step() writes them
        self._block_n = rows
        self._block_i = 0  # rows of the block that step() filled
        self._block_first = self.n_steps

    def _flush_steps(self) -> None:
        """Move step()'s rows into the data: a full block as it is, a partial one as a copy (the block is reused)."""
        i = self._block_i
        if not i:
            return
        full = i == self._block_n
        rows = self._block if full else self._block[:i].copy()
        if self.keep_data:
            chunk = {name: rows[:, s] for name, s in self.plan.probe_slices.items()}
            chunk["t"] = np.arange(self._block_first + 1, self._block_first + i + 1) * self.dt
            self._data.append(chunk)
        self._last = (rows, i - 1)
        if full:
            self._new_block()
        else:
            self._block_i = 0

    def _free(self) -> None:
        self._flush_steps()

    # -- inputs ------------------------------------------------------------------------
    def _table_row(self) -> int:
        """Row of the timed-source table for the coming step, evaluating the next TABLE_STEPS when due."""
        p = self.plan
        if not p.timed:
            return 0
        step = self.n_steps + 1
        if self._table_start is None or not 0 <= step - self._table_start < TABLE_STEPS:
            steps = np.arange(step, step + TABLE_STEPS)
            env = {"t": (steps * self.dt)[:, None], **p.params}
            p.table[:] = np.concatenate([np.broadcast_to(fn(steps) if type(fn) is Noise else fn(env),
                                                         (TABLE_STEPS, size)) for _, fn, size in p.timed], axis=1)
            self._table_start = step
        return step - self._table_start

    def _set_inputs(self, inputs: dict) -> None:
        """Checked host values (flat) into the buffer."""
        buf, host = self.plan.buf, self.plan.host
        for name, value in inputs.items():
            buf[host[name]] = value

    # -- the step --------------------------------------------------------------------------
    def _advance(self, rec: np.ndarray, i: int) -> None:
        """One step; probes write rec[i]."""
        p = self.plan
        k = self._table_row()
        for item in p.schedule:
            if type(item) is tuple:
                if not K.run(p.code, p.I, p.F, p.buf, item[0], item[1], self.dt, p.sp, p.n_sp, p.ns, k, rec, i):
                    self._inputs.check_finite({name: p.buf[s] for name, s in p.host.items()})  # NS411 names it
            else:
                self._host(item)
        self.n_steps += 1

    def _host(self, level: Level) -> None:
        """A level's host Python: layer ops, nodes and functions, in that order."""
        p = self.plan
        buf = p.buf
        t = (self.n_steps + 1) * self.dt
        for run_layer in level.layers:
            run_layer(buf)
        for kind, src, dst, fn in level.nodes:
            if fn is not None:
                buf[dst] = fn({"x": buf[src], "t": t, **p.params})[0]
            elif kind == "sum":
                buf[dst] = buf[src].sum()
            else:
                buf[dst] = buf[src]
        for pre, dst, fn in level.functions:
            buf[dst] = fn({"x": buf[pre], **p.params})[0]

    def step(self, inputs: dict | None = None) -> dict[str, np.ndarray]:
        """Advance one dt with the given host values; returns every output and actuator by name.

        SimulatorBase.step written out: this is the hot path of a host loop."""
        if self._closed:
            self._check_open()
        if inputs:  # the common case (flat float64 arrays) inline, the rest through HostInputs
            buf, fast = self.plan.buf, self._fast_inputs
            for name, value in inputs.items():
                try:
                    at, flat = fast[name]
                    if value.shape == flat and value.dtype is F64:  # a flat float64 array
                        buf[at] = value
                        continue
                except (KeyError, AttributeError):  # checked (and named) by HostInputs
                    pass
                self._set_inputs(self._inputs.check({name: value}, finite=False))
        i = self._block_i
        if i == 0:
            self._block_first = self.n_steps
        self._advance(self._block, i)
        self._block_i = i + 1
        if i + 1 == self._block_n:
            self._flush_steps()
        buf = self.plan.buf
        return {name: buf[s].copy() for name, s in self.plan.outputs.items()}

    def probes(self) -> dict[str, np.ndarray]:
        """Every probe's value after the last step() (zeros before the first)."""
        self._check_open()
        rec, i = (self._block, self._block_i - 1) if self._block_i else self._last
        row = rec[i] if i >= 0 else np.zeros(rec.shape[1], rec.dtype)
        return {name: row[s].copy() for name, s in self.plan.probe_slices.items()}

    def _run_steps(self, steps: int, progress: bool) -> dict[str, np.ndarray]:
        p = self.plan
        record = np.zeros((steps, len(p.probe_pos)), p.dtype)
        first = self.n_steps
        bar = _progress(steps, progress)
        for i in range(steps):
            self._advance(record, i)
            if bar is not None and i % 500 == 499:
                bar.update(500)
        if bar is not None:
            bar.close()
        if steps:
            self._last = (record, steps - 1)
        out = {name: record[:, s] for name, s in p.probe_slices.items()}
        check_finite_run(p.graph, out, first)
        out["t"] = (np.arange(first + 1, first + steps + 1) * self.dt)
        return out


def _progress(steps: int, enabled: bool):
    if not enabled or steps < 2000:
        return None
    from tqdm import tqdm

    return tqdm(total=steps, unit="step", unit_scale=True, leave=False)
