"""The ``ref`` engine: one plain numpy step per op class, the statement of what a step does.

Every signal is a float64 vector in ``sim.sig`` (by name, flat, row-major). A
step of length dt (the first step has t = dt) runs the ops in this order:

1. sources write their values (host values persist until set again);
2. accumulators (every ``.in``, and the ``.J`` of ensembles with full-weight inputs)
   are zeroed, and every synapse delivers last step's state into its post: the
   one-step delay of a synapse;
3. the same-step ops in a topological order of the same-step graph
   (nspec.ir.verify.same_step_edges): input projection, encoding and neuron step
   of ensembles, layer ops, host nodes, ``synapse: null`` connections (their post
   gets u in this step);
4. synaptic connections take this step's u through their synapse kind's discrete
   form (nspec.kinds.synapses): y = Cs x + Ds u, x <- A x + B u (a lowpass:
   y <- c y + (1 - c) u, c = exp(-dt/tau)); y is delivered next step;
5. PES moves learned decoders (after this step read them);
6. probes filter and record.

:data:`STEPS` holds the function each op class runs in its place of that order;
an op class without an entry is refused (NS401) by the capability pass.
Neurons step through their kind's reference step (nspec.kinds.neurons), with
the initial voltages the cpu engine draws, so seeded runs of the two agree;
layer ops through their layer kind's reference forward (nspec.kinds.layers).
"""

from __future__ import annotations

from graphlib import TopologicalSorter

import numpy as np

from ... import expr, seeds
from ...ir import PES, Connection, Ensemble, Graph, Node, Probe, Sink, Source
from ...ir import layers as L
from ...ir.verify import same_step_edges
from ...kinds import Table
from ...kinds.layers import forward, op_kinds
from ...kinds.neurons import NEURONS
from ...kinds.synapses import SYNAPSES, discretise, kind_of, lowpass_decay, step_form
from ...nef.projection import to_sphere
from ...noise import KINDS as NOISE_KINDS, Noise
from .. import check_finite_run
from ..simulator import SimulatorBase, initial_voltages

NEURON_STEPS: Table = Table("neuron kind", "ref")  # every kind, by its own reference step
for _kind in NEURONS.values():
    NEURON_STEPS.register(_kind.name, _kind.step)
SYNAPSE_STEPS: Table = Table("synapse", "ref")  # every kind, by its discrete state-space form (synapse_step)
for _name in SYNAPSES:
    SYNAPSE_STEPS.register(_name, "state_space")


def lowpass(y: np.ndarray, u: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """One step of the lowpass filter of probes and PES traces: y <- c y + (1 - c) u, c = exp(-dt/tau)."""
    c = lowpass_decay(tau, dt)
    return c * y + (1.0 - c) * u


def synapse_step(x: np.ndarray, u: np.ndarray, form) -> tuple[np.ndarray, np.ndarray]:
    """(y, new x) of one step of a synapse in step form (A, B, Cs, Ds): y = Cs x + Ds u, x <- A x + B u."""
    A, B, Cs, Ds = form
    return np.tensordot(Cs, x, 1) + Ds * u, np.tensordot(A, x, 1) + np.multiply.outer(B, u)


# -- the step of each op class: f(sim, op) ----------------------------------------------------
def source(s: "Simulator", o: Source) -> None:
    """Constant (set at reset) and host (set by the host): nothing to do; f(t) and noise: this step's value."""
    if o.source == "function":
        s.sig[o.name] = np.broadcast_to(s.fn[o.name]({"t": s.t, **s.params})[0], (o.size,)).copy()
    elif o.source in NOISE_KINDS:
        s.sig[o.name] = s.fn[o.name](np.array([s.n_steps + 1]))[0]


def ensemble(s: "Simulator", e: Ensemble) -> None:
    """J = gain (E . p(x)) / radius + bias + J_direct; a = the kind's step of J."""
    x = s.sig[f"{e.name}.in"]
    if e.projection is not None:
        x = to_sphere(x, e.projection.means, e.projection.scales)
    J = np.asarray(e.gain) * (np.asarray(e.encoders) @ x) / e.radius + np.asarray(e.bias) + s.sig.get(f"{e.name}.J", 0)
    state = s.state[e.name]
    s.sig[f"{e.name}.act"] = NEURON_STEPS[e.neuron.kind](J, state, e.neuron.params(), s.dt)
    if "voltage" in state:
        s.sig[f"{e.name}.state"] = state["voltage"].copy()


def node(s: "Simulator", n: Node) -> None:
    """passthrough: out = in; sum: out = sum(in); function: out = f(in, t)."""
    x = s.sig[f"{n.name}.in"]
    if n.function is not None:
        s.sig[n.name] = np.broadcast_to(s.fn[n.name]({"x": x, "t": s.t, **s.params})[0], (n.size_out,)).copy()
    elif n.node == "sum":
        s.sig[n.name] = np.array([x.sum()])
    else:
        s.sig[n.name] = x.copy()


def drive(s: "Simulator", c: Connection) -> np.ndarray:
    """u of a connection this step: M . x, M its matrix now (sim.weights), x = a, f(x[pre_index]) or x[pre_index]."""
    if c.from_ensemble or c.weights is not None:
        x = s.sig[f"{c.pre}.act"]
    else:
        x = s.sig[c.pre] if c.pre_index is None else s.sig[c.pre][list(c.pre_index)]
        if c.function is not None:
            x = np.broadcast_to(s.fn[c.name]({"x": x, **s.params})[0], (c.mid_size,))
    return s.M[c.name] @ x


def deliver(s: "Simulator", c: Connection, u: np.ndarray) -> None:
    """post[post_index] += u (full weights: into the post's neuron currents)."""
    if c.weights is not None:
        s.sig[f"{c.post}.J"] += u
    elif c.post_index is None:
        s.sig[f"{c.post}.in"] += u
    else:
        np.add.at(s.sig[f"{c.post}.in"], list(c.post_index), u)


def connection(s: "Simulator", c: Connection) -> None:
    """synapse null: the post gets u now; else the synapse state takes u (delivered next step)."""
    if c.synapse is None:
        deliver(s, c, drive(s, c))
    else:
        s.y[c.name], s.x[c.name] = synapse_step(s.x[c.name], drive(s, c), s.forms[c.name])


def sink(s: "Simulator", o: Sink) -> None:
    """Nothing: a sink's value is its summed input ``name.in``."""


def pes(s: "Simulator", r: PES) -> None:
    """a_f <- c a_f + (1 - c) a;  D <- D - (kappa dt / n_pre) outer(error, a_f)."""
    a = s.sig[f"{r.pre}.act"]
    s.trace[r.name] = lowpass(s.trace[r.name], a, r.pre_synapse, s.dt) if r.pre_synapse else a.copy()
    err = s.sig[r.error] if r.error_index is None else s.sig[r.error][list(r.error_index)]
    s.M[r.connection] -= (r.learning_rate * s.dt / r.n_pre) * np.outer(err, s.trace[r.name])


def probe(s: "Simulator", p: Probe) -> None:
    """y <- c y + (1 - c) g x[index], or y = g x[index] with no synapse."""
    x = s.sig[p.target] if p.index is None else s.sig[p.target][list(p.index)]
    x = x * p.gain if p.gain is not None else x
    s.probed[p.name] = lowpass(s.probed[p.name], x, p.synapse, s.dt) if p.synapse else x.copy()


# -- layers: x is the flat input, the result the flat output ------------------------------------
def layer(s: "Simulator", o: L.LayerOp) -> None:
    """y = the layer kind's reference forward of x (nspec.kinds.layers: conv, dense, pool, flatten...)."""
    s.sig[o.output] = forward(o, s.sig[o.input])


def layer_neuron(s: "Simulator", o: L.LayerNeuron) -> None:
    """y = G(s u) / s, G one step of the layer's neuron kind."""
    r = NEURON_STEPS[o.neuron.kind](o.scale * s.sig[o.input], s.state[o.name], o.neuron.params(), s.dt)
    s.rate_sum[o.name] += float(r.sum())
    s.sig[o.output] = r / o.scale


STEPS: Table = Table("op", "ref")
for _cls, _fn in ((Source, source), (Sink, sink), (Node, node), (Ensemble, ensemble), (Connection, connection),
                  (Probe, probe), (PES, pes), (L.LayerNeuron, layer_neuron)):
    STEPS.register(_cls.__name__, _fn)
for _name in sorted(op_kinds()):  # every layer kind's op (Reshape: flatten's)
    STEPS.register(_name, layer)


def order(g: Graph) -> list:
    """The ops of a step in the order of the module docstring (sinks do nothing and are left out)."""
    preds: dict[str, set[str]] = {o.name: set() for o in g.ops}
    for a, bs in same_step_edges(g).items():
        for b in bs:
            preds[b].add(a)
    ops = [g.by_name()[n] for n in TopologicalSorter(preds).static_order()]
    synaptic = [c for c in g.of_type(Connection) if c.synapse is not None]
    same_step = [o for o in ops if not isinstance(o, (Source, Sink, Probe, PES)) and o not in synaptic]
    return [*g.of_type(Source), *same_step, *synaptic, *g.of_type(PES), *g.of_type(Probe)]


class Simulator(SimulatorBase):
    """Runs a built graph in float64 numpy, one op at a time: ``step(inputs)`` and ``run(duration)``.

    The shared API (``data``, ``trange``, ``reset``, ``close``, ``weights``, host input
    checks) is :class:`nspec.targets.simulator.SimulatorBase`'s.
    """

    def __init__(self, graph: Graph):
        self._graph = graph
        self.dt, self.params = graph.dt, dict(graph.params)
        self.program = [(STEPS[type(o).__name__], o) for o in order(graph)]
        self.synaptic = [c for c in graph.of_type(Connection) if c.synapse is not None]
        self.forms = {c.name: step_form(discretise(*kind_of(c.synapse), graph.dt)) for c in self.synaptic}
        self.host_sources = [o for o in graph.of_type(Source) if o.source in ("host", "sensor")]
        self.outputs = [o.name for o in graph.of_type(Sink) if o.sink in ("output", "actuator")]
        self.probe_ops = graph.of_type(Probe)
        direct = {c.post for c in graph.of_type(Connection) if c.weights is not None}
        self.accumulators = [s.name for s in graph.signals if s.name.endswith(".in")] + \
                            [f"{e.name}.J" for e in graph.of_type(Ensemble) if e.name in direct]
        self.fn = self._functions(graph)
        self.probe_names = [p.name.removeprefix("probe:") for p in self.probe_ops]
        self.input_names = [o.name for o in self.host_sources]
        self.output_names = self.outputs
        self._init_api(graph.dt, {p.name.removeprefix("probe:"): (0, _size(p)) for p in self.probe_ops},
                       self.host_sources, probe_ops=self.probe_ops)
        self._reset(None)

    def _functions(self, g: Graph) -> dict:
        """Each source's, node's and connection's function, parsed once."""
        names = set(self.params)
        fn = {o.name: expr.parse(o.function, {"t"} | names) for o in g.of_type(Source) if o.source == "function"}
        fn |= {o.name: Noise(o, g.dt) for o in g.of_type(Source) if o.source in NOISE_KINDS}
        fn |= {n.name: expr.parse(n.function, {"x", "t"} | names) for n in g.of_type(Node) if n.function}
        fn |= {c.name: expr.parse(c.function, {"x"} | names) for c in g.of_type(Connection)
               if c.function is not None and not c.from_ensemble}
        return fn

    # -- state ------------------------------------------------------------------------
    def _reset(self, seed: int | None) -> None:
        """Every state as built: signals 0 (constants set), neuron states initial, synapses and filters 0."""
        g = self._graph
        self.n_steps, self.t = 0, 0.0
        self.sig = {s.name: np.zeros(s.size) for s in g.signals}
        for o in g.of_type(Source):
            if o.source == "constant":
                self.sig[o.name] = np.broadcast_to(np.asarray(o.value, float), (o.size,)).copy()
        self.state = self._neuron_states(seed)
        self.rate_sum = {o.name: 0.0 for o in g.of_type(L.LayerNeuron)}
        self.M = {c.name: np.array(c.decoders, float) if c.learned else self._built_weights(c)
                  for c in g.of_type(Connection)}
        self.y = {c.name: np.zeros(_out_size(c)) for c in self.synaptic}
        self.x = {c.name: np.zeros((len(self.forms[c.name][1]), _out_size(c))) for c in self.synaptic}
        self.trace = {r.name: np.zeros(r.n_pre) for r in g.of_type(PES)}
        self.probed = {p.name: np.zeros(_size(p)) for p in self.probe_ops}

    def _neuron_states(self, seed: int | None) -> dict[str, dict]:
        """Each ensemble's and neuron layer's state (its kind's initial_state): voltages U(0, 1) drawn as the
        cpu engine draws them, from the op's seed; after reset(seed), from that seed (initial_voltages)."""
        ens, layers = self._graph.of_type(Ensemble), self._graph.of_type(L.LayerNeuron)
        built = {e.name: seeds.rng(e.seed, seeds.INITIAL_VOLTAGES) for e in ens} | \
            {o.name: np.random.default_rng(o.seed) for o in layers}
        redraw = {e.name: (0, k) for k, e in enumerate(e for e in ens if e.neuron.spiking)}
        redraw |= {o.name: (1, k) for k, o in enumerate(layers)}
        states = {}
        for o in (*ens, *layers):
            n = o.n_neurons if isinstance(o, Ensemble) else o.size
            state = states[o.name] = NEURONS[o.neuron.kind].initial_state(n, built[o.name])
            if seed is not None and o.neuron.spiking and "voltage" in state:
                state["voltage"] = initial_voltages(n, seed, *redraw[o.name])
        return states

    def _set_inputs(self, inputs: dict) -> None:
        for name, value in inputs.items():
            self.sig[name] = np.array(value, float)

    def _weights(self, c: Connection) -> np.ndarray:
        return self.M[c.name].copy()

    def layer_rates(self) -> dict[str, float]:
        """Mean firing rate (Hz, over neurons and steps so far) of every neuron layer, by op name."""
        sizes = {o.name: o.size for o in self._graph.of_type(L.LayerNeuron)}
        return {k: v / (max(self.n_steps, 1) * sizes[k]) for k, v in self.rate_sum.items()}

    # -- the step -------------------------------------------------------------------------
    def advance(self) -> None:
        """One step: the module docstring's order."""
        self.t = (self.n_steps + 1) * self.dt
        for name in self.accumulators:
            self.sig[name] = np.zeros_like(self.sig[name])
        for c in self.synaptic:
            deliver(self, c, self.y[c.name])
        for fn, o in self.program:
            fn(self, o)
        self.n_steps += 1

    def probes(self) -> dict[str, np.ndarray]:
        """Every probe's value after the last step (zeros before the first)."""
        self._check_open()
        return {p.name.removeprefix("probe:"): self.probed[p.name].copy() for p in self.probe_ops}

    def _step(self) -> dict[str, np.ndarray]:
        self.advance()
        self._record_step(self.probes())
        return {name: self.sig[f"{name}.in"].copy() for name in self.outputs}

    def _run_steps(self, steps: int, progress: bool) -> dict[str, np.ndarray]:
        first = self.n_steps
        out = {p.name.removeprefix("probe:"): np.zeros((steps, _size(p))) for p in self.probe_ops}
        for i in range(steps):
            self.advance()
            for p in self.probe_ops:
                out[p.name.removeprefix("probe:")][i] = self.probed[p.name]
        check_finite_run(self._graph, out, first)
        out["t"] = np.arange(first + 1, first + steps + 1) * self.dt
        return out


def _size(p: Probe) -> int:
    return len(p.index) if p.index is not None else p.size


def _out_size(c: Connection) -> int:
    if c.weights is not None:
        return c.weights.shape[0]
    return len(c.post_index) if c.post_index is not None else c.post_size
