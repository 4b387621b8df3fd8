"""The ``torch`` engine: a built graph as a torch module running B independent copies at once.

Every signal is a (B, size) tensor; the copies share the network (weights,
gains, initial voltages) and differ in their host inputs and, with PES, in
their learned decoders, which are (B, out, n) per copy. A step follows the
cpu engine's semantics (nspec/targets/cpu/engine.py) op by op:

1. sources write their values (host values persist until set again);
2. accumulators (``.in``, direct ``.J``) are zeroed and every synapse delivers
   last step's state into its post: the one-step delay of a synapse;
3. the same-step ops run in a topological order of the same-step graph
   (nspec.ir.verify.same_step_edges): input projections, encoding and neuron
   steps, layer ops, host nodes and functions, ``synapse: null`` connections;
4. synapse states take this step's inputs: y <- c y + (1 - c) u for a lowpass,
   y = Cs x + Ds u, x <- A x + B u for any other kind (nspec.kinds.synapses);
5. PES moves learned decoders (after this step read them);
6. probes filter and record.

Host functions (nodes, connection functions, functions of t) are evaluated by
the expression language on numpy, batched over the copies, and copied to the
device. Options: ``device`` (cpu, cuda, cuda:1, ...), ``dtype`` (float32 by
default, float64), ``batch`` B, and ``layer_mode``: ``spiking`` (each layer
neuron steps its own model) or ``rate`` (each layer neuron is its exact rate
curve, as in training).
"""

from __future__ import annotations

import math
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


class Network(torch.nn.Module):
    """The graph as a module; ``forward()`` advances every copy by one step."""

    def __init__(self, graph: Graph, batch: int = 1, device="cpu", dtype=torch.float32, layer_mode: str = "spiking"):
        super().__init__()
        if layer_mode not in ("spiking", "rate"):
            raise ValueError(f"layer_mode is 'spiking' or 'rate', not {layer_mode!r}")
        self.graph, self.B, self.device, self.dtype = graph, int(batch), torch.device(device), dtype
        self.dt = graph.dt
        self.layer_mode = layer_mode
        self.params = dict(graph.params)
        self.sizes = graph.signal_sizes()
        self.n_steps = 0
        self._plan()
        self.reset()

    # -- planning ------------------------------------------------------------------
    def T(self, a) -> torch.Tensor:
        return torch.as_tensor(np.array(a, dtype=float), dtype=self.dtype, device=self.device)

    def _idx(self, index) -> torch.Tensor | None:
        return None if index is None else torch.as_tensor(list(index), dtype=torch.long, device=self.device)

    def _plan(self) -> None:
        g = self.graph
        self.direct = {c.post for c in g.of_type(Connection) if c.weights is not None or c.post_neurons}
        self.acc = [s.name for s in g.signals if s.name.endswith(".in")] + \
                   [f"{e.name}.J" for e in g.of_type(Ensemble) if e.name in self.direct]
        self.host = [o.name for o in g.of_type(Source) if o.source in ("host", "sensor")]
        self.constants = [(o.name, self.T(np.broadcast_to(o.value, (o.size,)))) for o in g.of_type(Source)
                          if o.source == "constant"]
        self.timed = [(o.name, expr.parse(o.function, {"t"} | set(self.params)) if o.source == "function"
                       else Noise(o, self.dt), o.size)
                      for o in g.of_type(Source) if o.source == "function" or o.source in NOISE_KINDS]
        self.ens = {e.name: self._plan_ensemble(e) for e in g.of_type(Ensemble)}
        self.conns = {c.name: self._plan_connection(c) for c in g.of_type(Connection)}
        self.node_fns = {n.name: expr.parse(n.function, {"x", "t"} | set(self.params)) if n.function else None
                         for n in g.of_type(Node)}
        layer_ops = [o for o in g.ops if isinstance(o, L.LayerOp)]
        self.layer_fn = {o.name: TL.LAYER_KERNELS[type(o).__name__] for o in layer_ops}  # KeyError: unknown op
        self.layer_w = {o.name: (self.T(o.kernel), None if o.bias is None else self.T(o.bias))
                        if isinstance(o, L.WeightedLayerOp) else (None, None) for o in layer_ops}
        self.pes = g.of_type(PES)
        self.probes = g.of_type(Probe)
        self.probe_idx = {p.name: self._idx(p.index) for p in self.probes}
        self.outputs = [o.name for o in g.of_type(Sink) if o.sink in ("output", "actuator")]
        # same-step order; synaptic connections, sources, sinks, probes and PES have no same-step work
        edges = same_step_edges(g)
        preds: dict[str, set[str]] = {o.name: set() for o in g.ops}
        for a, bs in edges.items():
            for b in bs:
                preds[b].add(a)
        ops = g.by_name()
        self.order = [ops[n] for n in TopologicalSorter(preds).static_order()
                      if not isinstance(ops[n], (Source, Sink, Probe, PES))
                      and not (isinstance(ops[n], Connection) and ops[n].synapse is not None)]
        self.synaptic = [c for c in g.of_type(Connection) if c.synapse is not None]
        unknown = [o.name for o in self.order if not isinstance(o, (Ensemble, Connection, Node, L.LayerOp))]
        if unknown:
            raise TypeError(f"the torch engine has no same-step rule for {', '.join(unknown)}")

    def _plan_ensemble(self, e: Ensemble) -> dict:
        enc = np.asarray(e.encoders) * (np.asarray(e.gain) / e.radius)[:, None]
        plan = {"enc": self.T(enc.T.copy()), "bias": self.T(e.bias),
                "p": N.params(e.neuron.kind, e.neuron.params(), self.dt), "v0": np.zeros(e.n_neurons)}
        if e.projection is not None:
            plan["proj"] = (self.T(e.projection.means), self.T(e.projection.scales))
        if e.neuron.spiking:  # the cpu engine's initial voltages (nspec.seeds)
            rng = seeds.rng(e.seed, seeds.INITIAL_VOLTAGES)
            plan["v0"] = rng.uniform(0.0, 1.0, size=e.n_neurons)
        return plan

    def _plan_connection(self, c: Connection) -> dict:
        out = len(c.post_index) if c.post_index is not None else c.post_size
        plan = {"target": f"{c.post}.J" if c.weights is not None or c.post_neurons else f"{c.post}.in",
                "tidx": None if c.weights is not None else self._idx(c.post_index), "pidx": None, "fx": None}
        if c.weights is not None:
            plan.update(provider=f"{c.pre}.act", M=self.T(np.asarray(c.weights).T.copy()))
        elif c.learned:
            plan.update(provider=f"{c.pre}.act", D0=np.asarray(c.decoders))
        else:
            T = np.asarray(c.transform) if c.transform is not None else np.eye(out, c.mid_size)
            if c.from_ensemble:
                plan.update(provider=f"{c.pre}.act", M=self.T((T @ np.asarray(c.decoders)).T.copy()))
            else:
                plan.update(provider=c.pre, M=self.T(T.T.copy()), pidx=self._idx(c.pre_index))
                if c.function is not None:
                    plan["fx"] = expr.parse(c.function, {"x"} | set(self.params))
        if isinstance(c.synapse, Synapse):
            plan["ss"] = tuple(self.T(np.asarray(a, float)) for a in step_form(discretise(*kind_of(c.synapse), self.dt)))
        elif c.synapse is not None:
            plan["decay"] = math.exp(-self.dt / c.synapse)
        return plan

    # -- state ------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0: signals, neuron and synapse states, learned decoders, probe filters.

        With ``seed``, initial voltages are drawn from it (as the cpu engine's reset(seed))."""
        B = self.B
        z = lambda n: torch.zeros((B, n), dtype=self.dtype, device=self.device)  # noqa: E731
        self.sig = {name: z(size) for name, size in self.sizes.items()}
        for name, value in self.constants:
            self.sig[name][:] = value
        self.v, self.ref, self.aux = {}, {}, {}  # voltages and the kinds' extra states
        spiking = [e.name for e in self.graph.of_type(Ensemble) if e.neuron.spiking]
        for name, p in self.ens.items():
            v0 = p["v0"] if seed is None or name not in spiking else \
                initial_voltages(len(p["v0"]), seed, seeds.RESET_ENSEMBLES, spiking.index(name))
            self.v[name] = self.T(v0).expand(B, -1).clone()
            self.ref[name], self.aux[name] = torch.zeros_like(self.v[name]), torch.zeros_like(self.v[name])
        self.layer_rate_sum: dict[str, float] = {}
        for k, o in enumerate(o for o in self.graph.ops if isinstance(o, L.LayerNeuron)):
            v0 = L.initial_voltage(o) if seed is None or not o.neuron.spiking else initial_voltages(o.size, seed, seeds.RESET_LAYERS, k)
            self.v[o.name] = self.T(v0).expand(B, -1).clone()
            self.ref[o.name], self.aux[o.name] = torch.zeros_like(self.v[o.name]), torch.zeros_like(self.v[o.name])
            self.layer_rate_sum[o.name] = 0.0
        self.y = {c.name: z(self._out_size(c)) for c in self.synaptic}
        self.x = {c.name: torch.zeros((B, len(self.conns[c.name]["ss"][1]), self._out_size(c)), dtype=self.dtype,
                                      device=self.device) for c in self.synaptic if "ss" in self.conns[c.name]}
        self.D = {name: self.T(p["D0"]).expand(B, -1, -1).clone() for name, p in self.conns.items() if "D0" in p}
        self.trace = {r.name: z(r.n_pre) for r in self.pes}
        self.probe_state = {p.name: z(self._probe_size(p)) for p in self.probes}
        self.n_steps = 0
        self._table, self._table_start = [], 0

    def _out_size(self, c: Connection) -> int:
        if c.weights is not None:
            return c.weights.shape[0]
        return len(c.post_index) if c.post_index is not None else c.post_size

    def _probe_size(self, p: Probe) -> int:
        return len(p.index) if p.index is not None else p.size

    # -- host values ------------------------------------------------------------------
    def set_inputs(self, inputs: dict | None) -> None:
        """Host values checked and flattened by nspec.targets.simulator.HostInputs: (size,) or (B, size)."""
        for name, value in (inputs or {}).items():
            self.sig[name][:] = torch.as_tensor(value, dtype=self.dtype, device=self.device)

    def _numpy(self, t: torch.Tensor) -> np.ndarray:
        return t.detach().to("cpu", torch.float64, copy=True).numpy()

    def _host(self, fn, env: dict, size: int) -> torch.Tensor:
        out = np.broadcast_to(fn({**env, **self.params}), (self.B, size))
        return self.T(out)

    def _timed(self) -> None:
        if not self.timed:
            return
        k = self.n_steps + 1 - self._table_start
        if not self._table or k >= self._table[0].shape[0] or k < 0:
            self._table_start, k = self.n_steps + 1, 0
            steps = np.arange(self._table_start, self._table_start + TABLE_STEPS)
            t = (steps * self.dt)[:, None]
            self._table = [self.T(np.broadcast_to(fn(steps) if type(fn) is Noise else fn({"t": t, **self.params}),
                                                  (TABLE_STEPS, size)))
                           for _, fn, size in self.timed]
        for (name, _, _), col in zip(self.timed, self._table):
            self.sig[name][:] = col[k]

    # -- one step -------------------------------------------------------------------------
    def _provide(self, c: Connection, p: dict) -> torch.Tensor:
        x = self.sig[p["provider"]]
        if p["pidx"] is not None:
            x = x[:, p["pidx"]]
        if p["fx"] is not None:
            x = self._host(p["fx"], {"x": self._numpy(x)}, c.mid_size)
        if "D0" in p:
            return (self.D[c.name] * x.unsqueeze(1)).sum(dim=2)  # (torch's float64 bmm is slow on CPU)
        return x @ p["M"]

    def _deliver(self, p: dict, u: torch.Tensor) -> None:
        target = self.sig[p["target"]]
        if p["tidx"] is None:
            target += u
        else:
            target.index_add_(1, p["tidx"], u)

    def _ensemble(self, e: Ensemble) -> None:
        p = self.ens[e.name]
        x = self.sig[f"{e.name}.in"]
        if "proj" in p:
            x = project(x, *p["proj"], xp=torch)
        J = x @ p["enc"] + p["bias"]
        if e.name in self.direct:
            J = J + self.sig[f"{e.name}.J"]
        n = e.name
        out, self.v[n], self.ref[n], self.aux[n] = N.step(e.neuron.kind, J, self.v[n], self.ref[n], self.aux[n],
                                                          p["p"], self.dt)
        self.sig[f"{e.name}.act"] = out
        if f"{e.name}.state" in self.sig:
            self.sig[f"{e.name}.state"] = self.v[e.name]

    def _node(self, n: Node) -> None:
        x = self.sig[f"{n.name}.in"]
        fn = self.node_fns[n.name]
        if fn is not None:
            t = (self.n_steps + 1) * self.dt
            self.sig[n.name] = self._host(fn, {"x": self._numpy(x), "t": t}, n.size_out)
        elif n.node == "sum":
            self.sig[n.name] = x.sum(dim=1, keepdim=True)
        else:
            self.sig[n.name] = x.clone()

    def _layer(self, o) -> None:
        x = self.sig[o.input]
        if not isinstance(o, L.LayerNeuron):
            y = self.layer_fn[o.name](x, o, *self.layer_w[o.name])
            y = y.clone() if y is x else y
        elif self.layer_mode == "rate":
            y, r = self.layer_fn[o.name](x, o, self.dt)
            self.layer_rate_sum[o.name] += float(r.sum())
        else:
            kind = o.neuron.kind
            p, n = N.params(kind, o.neuron.params(), self.dt), o.name
            r, self.v[n], self.ref[n], self.aux[n] = N.step(kind, o.scale * x, self.v[n], self.ref[n], self.aux[n],
                                                            p, self.dt)
            self.layer_rate_sum[o.name] += float(r.sum())
            y = r / o.scale
        self.sig[o.output] = y

    def _state_space(self, name: str, ss: tuple, u: torch.Tensor) -> None:
        """y = Cs x + Ds u, then x <- A x + B u; x (batch, n_states, components)."""
        A, B, Cs, Ds = ss
        x = self.x[name]
        self.y[name].copy_(torch.einsum("i,bik->bk", Cs, x) + Ds * u)
        x.copy_(torch.einsum("ij,bjk->bik", A, x) + B[None, :, None] * u[:, None, :])

    @torch.no_grad()
    def forward(self) -> None:
        self._timed()
        for name in self.acc:
            self.sig[name].zero_()
        for c in self.synaptic:
            self._deliver(self.conns[c.name], self.y[c.name])
        for o in self.order:
            if isinstance(o, Ensemble):
                self._ensemble(o)
            elif isinstance(o, Connection):
                self._deliver(self.conns[o.name], self._provide(o, self.conns[o.name]))
            elif isinstance(o, Node):
                self._node(o)
            elif isinstance(o, L.LayerOp):
                self._layer(o)
        for c in self.synaptic:
            p = self.conns[c.name]
            y = self.y[c.name]
            if "ss" in p:
                self._state_space(c.name, p["ss"], self._provide(c, p))
            else:
                y.mul_(p["decay"]).add_(self._provide(c, p), alpha=1.0 - p["decay"])
        for r in self.pes:
            decay = math.exp(-self.dt / r.pre_synapse) if r.pre_synapse else 0.0
            tr = self.trace[r.name]
            tr.mul_(decay).add_(self.sig[f"{r.pre}.act"], alpha=1.0 - decay)
            err = self.sig[r.error]
            if r.error_index is not None:
                err = err[:, list(r.error_index)]
            scale = r.learning_rate * self.dt / r.n_pre
            self.D[r.connection].sub_(scale * err.unsqueeze(2) * tr.unsqueeze(1))
        for p in self.probes:
            x = self.sig[p.target]
            if self.probe_idx[p.name] is not None:
                x = x[:, self.probe_idx[p.name]]
            s = self.probe_state[p.name]
            if p.synapse:
                c = math.exp(-self.dt / p.synapse)
                s.mul_(c).add_(x, alpha=1.0 - c)
            else:
                s.copy_(x)
        self.n_steps += 1


class Simulator(SimulatorBase):
    """``step(inputs) -> outputs`` and ``run(duration) -> probes`` for B copies; arrays lead with the batch.

    The shared API (``data`` as (B, steps, size) arrays, ``trange``, ``reset``,
    ``close``, host input checks) is :class:`nspec.targets.simulator.SimulatorBase`'s.
    """

    def __init__(self, graph: Graph, batch: int = 1, device="cpu", dtype="float32", layer_mode: str = "spiking"):
        dt = {"float32": torch.float32, "float64": torch.float64}[str(dtype)]
        self.net = Network(graph, batch, device, dt, layer_mode)
        self._graph = graph
        self.batch = self.net.B
        self.probe_names = [p.name.removeprefix("probe:") for p in self.net.probes]
        self.input_names = list(self.net.host)
        self.output_names = list(self.net.outputs)
        self._init_api(graph.dt, {p.name.removeprefix("probe:"): (self.batch, 0, self.net._probe_size(p))
                                  for p in self.net.probes},
                       [o for o in graph.of_type(Source) if o.name in self.net.host], batch=self.batch,
                       probe_ops=self.net.probes)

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

    def _stack(self, rows: list) -> np.ndarray:
        return self.net._numpy(torch.stack(rows, dim=1))

    def layer_rates(self) -> dict[str, float]:
        """Mean firing rate (Hz, over neurons, copies and steps so far) of every neuron layer, by op name."""
        self._check_open()
        n = {o.name: o.size for o in self.net.graph.ops if isinstance(o, L.LayerNeuron)}
        steps = max(self.net.n_steps, 1)
        return {k: v / (steps * self.batch * n[k]) for k, v in self.net.layer_rate_sum.items()}

    def _step(self) -> dict[str, np.ndarray]:
        """Advance one dt; inputs are (B, size) or (size,) for all copies; returns (B, size) outputs."""
        net = self.net
        net()
        self._record_step({p.name.removeprefix("probe:"): net.probe_state[p.name].clone() for p in net.probes})
        return {name: net._numpy(net.sig[f"{name}.in"]) for name in net.outputs}

    def _weights(self, c: Connection) -> np.ndarray:
        """(B, ...): each copy's learned decoders as PES left them, else the built matrix for every copy."""
        if c.name in self.net.D:
            return self.net._numpy(self.net.D[c.name])
        return np.repeat(self._built_weights(c)[None], self.batch, axis=0)

    def probes(self) -> dict[str, np.ndarray]:
        """Every probe's value after the last step(), (B, size) each."""
        self._check_open()
        return {name.removeprefix("probe:"): self.net._numpy(s) for name, s in self.net.probe_state.items()}

    def _run_steps(self, steps: int, progress: bool) -> dict[str, np.ndarray]:
        """Probe data (B, steps, size) and 't' (steps,)."""
        net = self.net
        record = {p.name: torch.zeros((steps, net.B, net._probe_size(p)), dtype=net.dtype, device=net.device)
                  for p in net.probes}
        first = net.n_steps
        bar = None
        if progress and steps >= 2000:
            from tqdm import tqdm

            bar = tqdm(total=steps, unit="step", unit_scale=True, leave=False)
        for i in range(steps):
            net()
            for p in net.probes:
                record[p.name][i] = net.probe_state[p.name]
            if bar is not None and i % 500 == 499:
                bar.update(500)
        if bar is not None:
            bar.close()
        out = {name.removeprefix("probe:"): net._numpy(r.transpose(0, 1)) for name, r in record.items()}
        check_finite_run(net.graph, out, first, step_axis=1)
        out["t"] = np.arange(first + 1, first + steps + 1) * self.dt
        return out
