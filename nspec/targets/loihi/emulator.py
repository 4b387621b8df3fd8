"""The Loihi emulator: the chip part in integers, the host part on the ``cpu`` engine, one step loop.

A step (t = n dt, the first step has t = dt):

1. the host graph (sources, nodes, sinks, host connections, probes) runs one
   ``cpu`` step, reading the readout values the chip produced last step
   (``<conn>:fromchip`` sources) and producing the values it sends to the chip
   (``<conn>:tochip`` outputs) and the PES errors;
2. host values become on/off spikes, the spikes of host layer neurons (the
   host part of a chip layer stack) are read from the host's buffer, and every
   spike of the chip's last step and the host's spikes of this step are
   delivered through the synapse tables into the input accumulators (a
   convolution's from one copy of its kernel); learned tables deliver from
   their current weights;
3. all compartments step with the chip's integer arithmetic (see
   :mod:`.kernels` for the equations);
4. readout compartments give y = u / S (the block scale) to the host for the
   next step; PES updates traces and weights on its epochs;
5. the step's chip events are counted for the cost model (:mod:`.events`,
   :mod:`.energy`; ``cost()``).

Integer state and a splitmix64 stream seeded from the graph seed (or
``seed``) make runs bit-identical across processes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse as sp

from ... import seeds
from ...ir import Connection, Graph, Probe, Sink, Source, frozen_array
from ...ir.layers import LayerNeuron, Reshape
from ...kinds.layers.dense import Dense
from ...ir.verify import verify
from ...nef.projection import project
from .. import check_finite_run
from ..cpu.engine import Simulator as CpuSimulator
from ..simulator import SimulatorBase
from . import chip as chips
from . import energy
from . import kernels as K
from .layers import conv_coo, coo
from .verify import verify_chip

INT = np.int64
RUN_GAP = 4  # rows of zero weights a run of a column's synapses may span


def host_graph(graph: Graph, chip: chips.Chip) -> tuple[Graph, dict]:
    """The host part as a cpu graph, plus how its I/O meets the chip."""
    ops = graph.by_name()
    sizes = graph.signal_sizes()
    new = [ops[n] for n in chip.partition.host]
    signals = {}
    io = {"tochip": [], "fromchip": [], "errors": {}, "spikes": []}
    projected = set(chip.partition.projected)
    for name in chip.partition.host_to_chip:
        c: Connection = ops[name]
        if c.post in projected:  # filtered and summed on the host into the ensemble's input, then projected
            sink = f"{c.post}:tochip"
            size = ops[c.post].dimensions
            if f"{sink}.in" not in signals:
                new.append(Sink(name=sink, size=size, sink="output", loc=ops[c.post].loc, path=ops[c.post].path))
                signals[f"{sink}.in"] = size
                io["tochip"].append((sink, size))
            new.append(dataclasses.replace(c, post=sink, post_size=size))
            continue
        out = len(c.post_index) if c.post_index is not None else c.post_size
        sink = f"{name}:tochip"
        new.append(Sink(name=sink, size=out, sink="output", loc=c.loc, path=c.path))
        new.append(dataclasses.replace(c, post=sink, post_size=out, post_index=None, synapse=None))
        signals[f"{sink}.in"] = out
        io["tochip"].append((sink, out))
    sent = set(chip.partition.host_to_chip) | projected  # the inputs of host -> chip connections
    for i in chip.inputs:
        if i.spikes:  # a host layer's neurons: read from the host's buffer, nonzero where they spiked
            io["spikes"].append((i.conn, i.offset, i.n))
        elif i.conn not in sent:  # a chip stack's input values (signal i.conn), sent as on/off spikes
            sink = f"{i.conn}:tochip"
            new.append(Sink(name=sink, size=i.dims, sink="output"))
            new.append(Connection(name=f"{sink}:send", pre=i.conn, pre_size=i.dims, post=sink, post_size=i.dims,
                                  mid_size=i.dims, synapse=None))
            signals[f"{sink}.in"] = i.dims
            io["tochip"].append((sink, i.dims))
    for r in chip.readouts:
        if r.conn not in ops or not isinstance(ops[r.conn], Connection):  # a chip stack's output, as the host reads it
            last = next(o for o in graph.ops if getattr(o, "output", None) == r.conn)
            new.append(Source(name=r.source, size=r.size, source="host", loc=last.loc, path=last.path))
            if r.offset is None:
                new.append(Reshape(name=f"{r.source}:copy", input=r.source, output=r.conn, in_size=r.size,
                                   out_shape=(r.size,), loc=last.loc, path=last.path))
            else:
                new.append(Dense(name=f"{r.source}:copy", input=r.source, output=r.conn, loc=last.loc, path=last.path,
                                 kernel=frozen_array(np.eye(r.size)), bias=frozen_array(np.asarray(r.offset, float))))
            signals[r.source] = r.size
            io["fromchip"].append((r.source, r.size))
            continue
        c: Connection = ops[r.conn]
        d = r.size
        new.append(Source(name=r.source, size=d, source="host", loc=c.loc, path=c.path))
        new.append(Connection(name=c.name, pre=r.source, pre_size=d, post=c.post, post_size=c.post_size,
                              post_index=c.post_index, mid_size=d, synapse=None, loc=c.loc, path=c.path))
        signals[r.source] = d
        io["fromchip"].append((r.source, d))
    for rule in chip.learning:
        err = rule.error
        owner = ops.get(err.removesuffix(".in"))
        if err.endswith(".in") and isinstance(owner, Sink):
            if owner.sink not in ("output", "actuator"):
                new = [dataclasses.replace(o, sink="output") if o.name == owner.name else o for o in new]
            io["errors"][rule.pes] = (owner.name, rule.error_index)
        else:
            size = sizes[err]
            idx = rule.error_index
            n = len(idx) if idx else size
            sink = f"{rule.pes}:error"
            new.append(Sink(name=sink, size=n, sink="output"))
            new.append(Connection(name=f"{sink}:from", pre=err, pre_size=size, post=sink, post_size=n, mid_size=n,
                                  pre_index=tuple(idx) if idx else None, synapse=None))
            signals[f"{sink}.in"] = n
            io["errors"][rule.pes] = (sink, None)
    used = {s for o in new for s in o.reads + o.writes + o.updates}
    sigs = [s for s in graph.signals if s.name in used and s.name not in signals]
    sigs += [dataclasses.replace(graph.signals[0], name=k, size=v, shape=()) if graph.signals else None
             for k, v in signals.items()]
    hg = Graph(name=f"{graph.name}:host", dt=graph.dt, seed=graph.seed, ops=tuple(new), signals=tuple(sigs),
               params=graph.params)
    verify(hg)
    return hg, io


class Emulator(SimulatorBase):
    """``step(inputs) -> outputs`` and ``run(duration) -> probes``, as every target's simulator.

    The shared API (``data``, ``trange``, ``reset``, ``close``, host input checks) is
    :class:`nspec.targets.simulator.SimulatorBase`'s.
    """

    def __init__(self, graph: Graph, seed: int | None = None):
        self.graph = self._graph = graph  # weights(): NS427, the chip's are fixed point (SimulatorBase._weights)
        self.dt = graph.dt
        verify_chip(graph)  # a read-back artifact's chip is untrusted
        self.chip = chip = chips.get(graph)
        self.prof = chips.profile_of(chip)
        self.n_steps = 0
        hg, self.io = host_graph(graph, chip)
        self.host = CpuSimulator(hg)
        self.host.keep_data = False  # the emulator's own data holds the host probes too
        self.user_outputs = [o.name for o in graph.of_type(Sink) if o.sink in ("output", "actuator")]
        self.input_names = [n for n in self.host.input_names if not n.endswith(":fromchip")]
        self.output_names = list(self.user_outputs)
        self._plan_compartments()
        self._plan_synapses()
        self._plan_inputs()
        self._feed = None  # run()'s checked host values
        self._seed = graph.seed if seed is None else seed
        self._plan_learning(self._seed)
        self._plan_probes(chip.partition)
        self.counter = energy.Counter(chip, self.prof)  # events for the cost model (cost())
        hp = self.host.plan
        shapes = {name: (0, s.stop - s.start) for name, s in hp.probe_slices.items()}
        shapes.update({p[0]: (0, p[2].size) for p in self.chip_probes})
        self._init_api(graph.dt, shapes, [o for o in graph.of_type(Source) if o.name in self.input_names],
                       probe_ops=graph.of_type(Probe))

    # -- planning ----------------------------------------------------------------
    def _plan_compartments(self) -> None:
        c, fmt = self.chip, self.prof["formats"]
        N = c.n_compartments
        self.N = N
        self.ukeep, self.vkeep = np.zeros(N, INT), np.full(N, 4096, INT)
        self.bias, self.vth = np.zeros(N, INT), np.full(N, 2 ** 62, INT)
        self.ref, self.vmin = np.ones(N, INT), np.zeros(N, INT)
        self.spiking = np.zeros(N, np.uint8)
        self.vth_of = np.ones(N)  # float threshold, for voltage probes
        groups = {g.name: g for g in c.groups}
        self.groups = groups
        for g in c.groups:
            s = slice(g.offset, g.offset + g.n)
            self.ukeep[s] = 4095 - g.du
            self.vkeep[s] = 4096 - g.dv
            self.ref[s] = g.ref
            self.vmin[s] = g.vmin
            self.spiking[s] = g.spiking
        for b in c.blocks:
            off = groups[b.group].offset
            s = slice(off + b.lo, off + b.hi)
            if b.vth is not None:
                self.vth[s] = b.vth
                self.vth_of[s] = b.vth
                self.bias[s] = np.asarray(b.bias_mant, INT) << b.bias_exp
        self.u, self.v, self.cnt = np.zeros(N, INT), np.zeros(N, INT), np.zeros(N, INT)
        self.acc = np.zeros(N, INT)
        self.sv = np.zeros(c.n_sources, INT)
        self.acc_bits, self.state_bits = int(fmt["accumulator_bits"]), int(fmt["state_bits"])

    def _pre_offset(self, t: chips.SynapseTable) -> int:
        if t.pre_kind == "group":
            return self.groups[t.pre].offset
        return next(i.offset for i in self.chip.inputs if i.name == t.pre)

    def _plan_synapses(self) -> None:
        """Static synapses as runs (kernels.inputs_and_deliver): per source, slices of weights added to slices of
        accumulators; learned tables apart (deliver_dense)."""
        rows, cols, vals = [], [], []
        runs_src, runs_row, runs_w, runs_len, wacc = [], [], [], [], []
        n_w = 0
        self.learned_tables: dict[str, dict] = {}
        for t in self.chip.synapses:
            post = self.groups[t.post].offset + t.lo
            pre = self._pre_offset(t)
            if t.learned:
                w = np.asarray(t.w, INT)
                self.learned_tables[t.name] = dict(
                    w=w.copy(), w0=w.copy(), pre_off=pre, rows=np.arange(post, post + w.shape[0], dtype=INT),
                    shift=np.full(w.shape[0], 7 + int(t.exp), INT))
                continue
            if isinstance(t, chips.ConvSynapseTable):  # runs into one copy of its kernel
                r, col, k = conv_coo(t.in_shape, t.out_shape, t.kernel.shape[:2], t.strides, t.pads, t.lo, t.hi)
                order = np.lexsort((r, col))
                r, col, k = r[order], col[order], k[order]
                start = np.flatnonzero(np.r_[True, (np.diff(col) != 0) | (np.diff(r) != 1) | (np.diff(k) != 1)])
                runs_src.append(pre + col[start])
                runs_row.append(post + r[start])
                runs_w.append(n_w + k[start])
                runs_len.append(np.diff(np.r_[start, r.size]))
                kern = np.asarray(t.kernel, INT).reshape(-1) << (7 + int(t.exp))
                wacc.append(kern)
                n_w += kern.size
                continue
            r, k, m, e = coo(t)  # every stored synapse
            rows.append(post + r)
            cols.append(pre + k)
            vals.append(m << (7 + e))
        S = self.chip.n_sources
        if rows:
            m = sp.csc_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(self.N, S), dtype=np.float64)
            m.sum_duplicates()
            ptr, idx, val = m.indptr, m.indices, np.rint(m.data)
            # each column's rows as runs of consecutive rows; gaps of fewer than RUN_GAP rows are filled with
            # zero weights (a dense table's small weights round to 0)
            for j in np.flatnonzero(np.diff(ptr)):
                r, w = idx[ptr[j]:ptr[j + 1]], val[ptr[j]:ptr[j + 1]]
                cut = np.flatnonzero(np.diff(r) > RUN_GAP) + 1
                for a, b in zip(np.r_[0, cut], np.r_[cut, r.size]):
                    full = np.zeros(r[b - 1] - r[a] + 1)
                    full[r[a:b] - r[a]] = w[a:b]
                    runs_src.append([j])
                    runs_row.append([r[a]])
                    runs_w.append([n_w])
                    runs_len.append([full.size])
                    wacc.append(full)
                    n_w += full.size
        cat = lambda x: np.concatenate([np.asarray(v, INT) for v in x] + [np.zeros(0, INT)])  # noqa: E731
        src, order = cat(runs_src), None
        order = np.argsort(src, kind="stable")
        self.run_row, self.run_w, self.run_len = cat(runs_row)[order], cat(runs_w)[order], cat(runs_len)[order]
        self.colptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=S))]).astype(INT)
        w = cat(wacc)
        small = not w.size or int(np.abs(w).max()) < 2 ** 31
        self.wacc = w.astype(np.int32) if small else w  # int32: half the memory a step reads
        self.spike_list = np.zeros(S, INT)

    def _plan_inputs(self) -> None:
        dim, sign, inv_r, inc = [], [], [], []
        by_conn = {i.conn: i for i in self.chip.inputs if not i.spikes}
        hl = self.host.plan.layout
        self.spike_inputs = [(hl.slice(signal), slice(off, off + n)) for signal, off, n in self.io["spikes"]]
        self.y = np.zeros(sum(by_conn[sink.removesuffix(":tochip")].dims for sink, _ in self.io["tochip"]))
        self.y_slices = []
        lo = 0
        for sink, _ in self.io["tochip"]:
            inp = by_conn[sink.removesuffix(":tochip")]
            d = inp.dims  # a projected input sends dimensions + 1 values
            proj = None if inp.means is None else (np.asarray(inp.means, float), np.asarray(inp.scales, float))
            self.y_slices.append((sink, slice(lo, lo + d), proj))
            for k in range(d):
                dim += [lo + k, lo + k]
                sign += [1.0, -1.0]
                inv_r += [inp.inv_radius] * 2
                inc += [inp.rate * self.dt] * 2
            lo += d
        self.gen_dim, self.gen_sign = np.asarray(dim, INT), np.asarray(sign, float)
        self.gen_inv_r, self.gen_inc = np.asarray(inv_r, float), np.asarray(inc, float)
        self.gen_v = np.zeros(len(dim))
        self.gen_offset = self.N
        self.readouts = []
        for r in self.chip.readouts:  # y = u / S, S the scale of the block holding each compartment
            g = self.groups[r.group]
            scale = np.ones(g.n)
            for b in self.chip.blocks:
                if b.group == r.group:
                    scale[b.lo:b.hi] = b.scale
            self.readouts.append((r.source, slice(g.offset, g.offset + g.n), scale))
        self.fromchip = {name: np.zeros(d) for name, d in self.io["fromchip"]}

    def _plan_learning(self, seed: int) -> None:
        lf = self.prof["learning"]
        self.lf = lf
        self.learners = []
        for i, rule in enumerate(self.chip.learning):
            t = self.learned_tables[rule.table]
            n_pre = t["w"].shape[1]
            sink, idx = self.io["errors"][rule.pes]
            rng = seeds.rounding_state(seed, i)
            self.learners.append(dict(
                t=t, sink=sink, idx=np.asarray(idx, INT) if idx else None, err=np.zeros(0),
                err_row=np.asarray(rule.err_row, INT), F=np.asarray(rule.F, float),
                error_scale=float(rule.error_scale),
                trace=np.zeros(n_pre), count=np.zeros(n_pre), a2=float(rule.a2), imp=float(rule.imp), rng=rng))

    def _plan_probes(self, split: chips.Partition) -> None:
        ops = self.graph.by_name()
        layers = {ops[n].output: ops[n] for n in split.layers if isinstance(ops[n], LayerNeuron)}
        self.chip_probes = []
        for name in split.chip_probes:
            p: Probe = ops[name]
            if p.target in layers:  # a chip layer's spikes: Hz times the probe's gain, over the layer's scale
                g, what = self.groups[layers[p.target].name], "spikes"
                gain = (1.0 if p.gain is None else p.gain) / layers[p.target].scale
            else:
                g, what, gain = self.groups[p.target.split(".")[0]], p.what, 1.0
            idx = np.arange(g.offset, g.offset + g.n, dtype=INT)
            if p.index is not None:
                idx = idx[list(p.index)]
            decay = math.exp(-self.dt / p.synapse) if p.synapse else 0.0
            self.chip_probes.append((name.removeprefix("probe:"), what, idx, decay, np.zeros(idx.size), gain))
        self.probe_names = list(self.host.probe_names) + [p[0] for p in self.chip_probes]

    @property
    def time(self) -> float:
        return self.n_steps * self.dt

    def _reset(self, seed: int | None) -> None:
        """Chip state to zeros, learned tables to their built weights, the learning streams re-seeded."""
        for a in (self.u, self.v, self.cnt, self.acc, self.sv, self.y, self.gen_v):
            a[:] = 0
        for t in self.learned_tables.values():
            t["w"][:] = t["w0"]
        self._plan_learning(self._seed if seed is None else seed)
        for *_, state, _ in self.chip_probes:
            state[:] = 0.0
        self.fromchip = {name: np.zeros(d) for name, d in self.io["fromchip"]}
        self.host.reset(seed)
        self.counter.reset()
        self.n_steps = 0

    def _free(self) -> None:
        self._flush_steps()
        self.host.close()

    def _set_inputs(self, inputs: dict) -> None:
        self._feed = inputs

    # -- the step ------------------------------------------------------------------------
    def _advance(self, inputs: dict | None) -> dict:
        feed = dict(inputs) if inputs else {}
        feed.update(self.fromchip)
        outs = self.host.step(feed)
        for sink, s, proj in self.y_slices:
            self.y[s] = outs[sink] if proj is None else project(outs[sink], *proj)
        buf = self.host.plan.buf
        for src, s in self.spike_inputs:
            np.not_equal(buf[src], 0.0, out=self.sv[s])
        K.inputs_and_deliver(self.sv, self.y, self.gen_dim, self.gen_sign, self.gen_inv_r, self.gen_inc, self.gen_v,
                             self.gen_offset, self.colptr, self.run_row, self.run_w, self.run_len, self.wacc,
                             self.spike_list, self.acc)
        for t in self.learned_tables.values():
            K.deliver_dense(self.sv, t["pre_off"], t["w"], t["shift"], t["rows"], self.acc)
        K.compartments(self.sv, self.acc, self.u, self.v, self.cnt, self.ukeep, self.vkeep, self.bias, self.vth,
                       self.ref, self.vmin, self.spiking, self.acc_bits, self.state_bits)
        self.n_steps += 1
        self.counter.step(self.sv, self.acc, self.u, self.v, self.n_steps)
        lf = self.lf
        for L in self.learners:
            err = outs[L["sink"]]
            if L["idx"] is not None:
                err = err[L["idx"]]
            t = L["t"]
            K.learn(self.sv, t["pre_off"], self.n_steps, t["w"], np.ascontiguousarray(err, dtype=float),
                    L["err_row"], L["F"], L["trace"], L["count"], L["a2"], L["imp"], float(lf["trace_max"]),
                    int(lf["trace_every"]), int(lf["weight_every"]), L["error_scale"],
                    float(lf["error_clip"]), int(self.prof["formats"]["weight_mantissa"]), L["rng"])
        for name, s, scale in self.readouts:
            self.fromchip[name] = self.u[s] / scale
        return outs

    def cost(self) -> dict:
        """The cost model's estimate (energy, power, time per step) from the events counted since the
        last reset (:mod:`.energy`; what ``nspec run`` writes to cost.json)."""
        return energy.estimate(self.chip, self.prof, self.counter.counts())

    def step(self, inputs: dict | None = None) -> dict[str, np.ndarray]:
        """Advance one dt with the given host values; returns every output and actuator by name."""
        self._check_open()
        outs = self._advance(self._inputs.check(inputs) if inputs else None)
        rows = self._chip_probe_row()
        self._record_step({**self.host.probes(), **{p[0]: r.copy() for p, r in zip(self.chip_probes, rows)}})
        return {n: outs[n] for n in self.user_outputs}

    def probes(self) -> dict[str, np.ndarray]:
        """Every probe's value after the last step(), host and chip ones alike."""
        self._check_open()
        chip = {name: state.copy() for name, _, _, _, state, _ in self.chip_probes}
        return {**self.host.probes(), **chip}

    def _chip_probe_row(self) -> list[np.ndarray]:
        rows = []
        for _, what, idx, decay, state, gain in self.chip_probes:
            x = self.sv[idx] * (gain / self.dt) if what == "spikes" else self.v[idx] / self.vth_of[idx]
            state *= decay
            state += (1 - decay) * x
            rows.append(state)
        return rows

    def _run_steps(self, steps: int, progress: bool) -> dict[str, np.ndarray]:
        inputs, self._feed = self._feed, None
        hp = self.host.plan
        record = {name: np.zeros((steps, s.stop - s.start)) for name, s in hp.probe_slices.items()}
        chip_rec = {p[0]: np.zeros((steps, p[2].size)) for p in self.chip_probes}
        first = self.n_steps
        for i in range(steps):
            self._advance(inputs)
            for name, value in self.host.probes().items():
                record[name][i] = value
            for (name, *_), state in zip(self.chip_probes, self._chip_probe_row()):
                chip_rec[name][i] = state
        out = {**record, **chip_rec}
        check_finite_run(self.graph, out, first)
        out["t"] = np.arange(first + 1, first + steps + 1) * self.dt
        return out
