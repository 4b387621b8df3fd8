"""Lowering: the only translation from a checked spec to the IR.

Each spec object becomes one or more ops with its source location. Files
named by the spec (arrays, transforms) are read here, so nothing below this
layer knows about files or pydantic. Ensemble output probes become a decoded
connection into a probe sink plus a probe of that sink.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import math

import numpy as np

from . import expr, files, ir
from .diagnostics import Collector, Diagnostic, NSpecError
from .schema import LoadedSpec
from .schema import models as m
from .ir import layers as ir_layers
from .kinds.synapses import SYNAPSES
from .passes.seed import derive
from .schema.check import index_length, sample_steps
from .schema.errors import dotted
from .schema.layers import from_file, has_bias, layer_neuron
from .kinds.layers import LAYERS
from .kinds.layers.flatten import file_order


class Lowering:
    def __init__(self, ls: LoadedSpec):
        self.ls = ls
        self.spec = ls.spec
        self.facts = ls.facts
        self.base: Path = ls.base_dir
        self.ops: list[ir.Op] = []
        self.signals: dict[str, ir.Signal] = {}
        self.out = Collector()

    # -- helpers -------------------------------------------------------------
    def where(self, path: tuple) -> dict[str, Any]:
        return {"loc": self.ls.loc(path, key=len(path) == 2), "path": dotted(path)}

    def signal(self, name: str, size: int, shape: tuple[int, ...] = ()) -> None:
        self.signals[name] = ir.Signal(name=name, size=size, shape=shape)

    def array(self, fa: m.FileArray) -> np.ndarray:
        return read_file(lambda f: files.read_array(f, fa.key), fa.file, self.base, self.ls.root, "NS210")

    def dist(self, d: Any) -> ir.Dist | None:
        if d is None:
            return None
        if isinstance(d, m.Uniform):
            return ir.Dist("uniform", tuple(d.uniform))
        if isinstance(d, m.Triangular):
            return ir.Dist("triangular", tuple(d.triangular))
        if isinstance(d, m.Choice):
            return ir.Dist("choice", array=ir.frozen_array(d.choice))
        if isinstance(d, m.Sphere):
            return ir.Dist("sphere", (d.sphere,))
        if isinstance(d, m.Ball):
            return ir.Dist("ball", (d.ball,))
        if isinstance(d, m.FileArray):
            return ir.Dist("array", array=ir.frozen_array(self.array(d)))
        if isinstance(d, list):
            return ir.Dist("array", array=ir.frozen_array(d))
        return ir.Dist("constant", (float(d),))

    def index(self, ref: str, size: int) -> tuple[int, ...] | None:
        _, idx = m.parse_ref(ref)
        if idx is None:
            return None
        return tuple(index_length(idx, size))

    # -- objects --------------------------------------------------------------
    def sources(self) -> None:
        for name, inp in self.spec.inputs.items():
            size = self.facts.sizes[name]
            kw = self.where(("inputs", name))
            if isinstance(inp, m.ConstantInput):
                value = ir.frozen_array(np.atleast_1d(inp.value))
                self.ops.append(ir.Source(name=name, size=size, source="constant", value=value, **kw))
            elif isinstance(inp, m.FunctionInput):
                self.ops.append(ir.Source(name=name, size=size, source="function", function=inp.function, **kw))
            elif isinstance(inp, (m.WhiteNoiseInput, m.BandLimitedInput)):
                kind = "white_noise" if isinstance(inp, m.WhiteNoiseInput) else "band_limited"
                p = getattr(inp, kind)
                params = tuple((k, float(v)) for k, v in p.model_dump().items() if k not in ("dimensions", "seed"))
                self.ops.append(ir.Source(name=name, size=size, source=kind, noise=params, seed=p.seed, **kw))
            else:
                shape = self.facts.shapes.get(name, ())
                self.ops.append(ir.Source(name=name, size=size, source="host", shape=shape, **kw))
            self.signal(name, size, self.facts.shapes.get(name, ()))
        robot = self.spec.robot
        for name, sensor in (robot.sensors.items() if robot else ()):
            size = self.facts.sizes[name]
            binding = tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                                   for k, v in sensor.model_dump().items()))
            shape = self.facts.shapes.get(name, ())
            self.ops.append(ir.Source(name=name, size=size, source="sensor", shape=shape, binding=binding,
                                      **self.where(("robot", "sensors", name))))
            self.signal(name, size, shape)
        for name, act in (robot.actuators.items() if robot else ()):
            size = self.facts.in_sizes[name]
            binding = (("actuator", tuple(act.actuator) if isinstance(act.actuator, list) else act.actuator),)
            self.ops.append(ir.Sink(name=name, size=size, sink="actuator", binding=binding,
                                    **self.where(("robot", "actuators", name))))
            self.signal(f"{name}.in", size)
        for name, out in self.spec.outputs.items():
            self.ops.append(ir.Sink(name=name, size=out.dimensions, sink="output", **self.where(("outputs", name))))
            self.signal(f"{name}.in", out.dimensions)

    def ensembles(self) -> None:
        for name, e in self.spec.ensembles.items():
            proj = None
            if e.input_projection is not None:
                p = e.input_projection
                proj = ir.Projection(ir.frozen_array(np.broadcast_to(p.means, e.dimensions)),
                                     ir.frozen_array(np.broadcast_to(p.scales, e.dimensions)))
            self.ops.append(ir.Ensemble(
                name=name, n_neurons=e.n_neurons, dimensions=e.dimensions, radius=e.radius,
                neuron=ir_neuron(e.neuron), max_rates=self.dist(e.max_rates),
                intercepts=self.dist(e.intercepts), encoders_dist=self.dist(e.encoders),
                eval_points_dist=self.dist(e.eval_points), n_eval_points=e.n_eval_points,
                projection=proj, seed=e.seed, **self.where(("ensembles", name)),
            ))
            self.signal(f"{name}.in", e.dimensions)
            self.signal(f"{name}.J", e.n_neurons)
            self.signal(f"{name}.act", e.n_neurons)
            self.signal(f"{name}.state", e.n_neurons)

    def nodes(self) -> None:
        for name, n in self.spec.nodes.items():
            kind = "function" if n.function is not None else n.type
            size_out = self.facts.sizes[name]
            self.ops.append(ir.Node(name=name, size_in=n.dimensions, size_out=size_out, node=kind,
                                    function=n.function, **self.where(("nodes", name))))
            self.signal(f"{name}.in", n.dimensions)
            self.signal(name, size_out)

    def transform(self, tr: Any, mid: int, out: int) -> np.ndarray | None:
        if tr is None:
            return None
        if isinstance(tr, m.FileArray):
            tr = self.array(tr)
        arr = np.asarray(tr, dtype=float)
        if arr.ndim == 0:
            arr = arr * np.eye(out, mid)
        elif arr.ndim == 1:
            arr = np.diag(arr)
        return ir.frozen_array(arr)

    def connections(self) -> None:
        for i, c in enumerate(self.spec.connections):
            path = ("connections", i)
            pre, _ = m.parse_ref(c.from_)
            post, _ = m.parse_ref(c.to)
            pre_neurons, post_neurons = m.is_neurons(c.from_), m.is_neurons(c.to)
            pre_kind = self.facts.kinds[pre]
            pre_size = self.spec.ensembles[pre].n_neurons if pre_neurons else self.facts.sizes[pre]
            post_size = self.spec.ensembles[post].n_neurons if post_neurons else self.facts.in_sizes[post]
            pre_index = self.index(c.from_, pre_size)
            post_index = self.index(c.to, post_size)
            mid = len(pre_index) if pre_index is not None else pre_size
            if c.function is not None:
                mid = expr.parse(c.function, {"x"} | set(self.spec.params)).output_size(
                    {"x": mid, **{p: 1 for p in self.spec.params}})
            out = len(post_index) if post_index is not None else post_size
            name = c.name or f"c{i}_{pre}_{post}"
            solver = ir.Solver(reg=c.solver.reg, weights=c.solver.weights, method=c.solver.method)
            conn = ir.Connection(
                name=name, pre=pre, pre_size=pre_size, post=post, post_size=post_size, mid_size=mid,
                from_ensemble=pre_kind == "ensembles", pre_index=pre_index, post_index=post_index,
                function=c.function, transform=self.transform(c.transform, mid, out),
                synapse=self.synapse(c.synapse), solver=solver, learned=c.learning is not None,
                post_neurons=post_neurons, **self.where(path),
            )
            if c.decoders is not None:  # the solve replaced: (out, n_pre), the transform folded in
                conn = replace(conn, decoders=ir.frozen_array(np.asarray(self.array(c.decoders), dtype=float)),
                               function=None, transform=None, mid_size=out)
            self.ops.append(from_neurons(conn) if pre_neurons else conn)
            if c.learning is not None:
                self.pes(name, pre, c.learning, path + ("learning",))

    def pes(self, conn: str, pre: str, rule: m.PES, path: tuple) -> None:
        """A PES op; an error held by an ensemble is decoded into a sink first (lowpass 5 ms)."""
        err, _ = m.parse_ref(rule.error)
        err_size = self.facts.sizes[err]
        index = self.index(rule.error, err_size)
        kw = self.where(path)
        if self.facts.kinds[err] == "ensembles":
            size = len(index) if index is not None else err_size
            sink = f"{conn}:error"
            self.ops.append(ir.Sink(name=sink, size=size, sink="error", **kw))
            self.signal(f"{sink}.in", size)
            self.ops.append(ir.Connection(name=f"{conn}:error:decode", pre=err, pre_size=err_size, post=sink,
                                          post_size=size, mid_size=size, from_ensemble=True, pre_index=index,
                                          synapse=0.005, **kw))
            err, index = f"{sink}.in", None
        self.ops.append(ir.PES(
            name=f"{conn}:pes", connection=conn, pre=pre, n_pre=self.spec.ensembles[pre].n_neurons,
            error=err, error_index=index, learning_rate=rule.learning_rate,
            pre_synapse=self.tau(rule.pre_synapse), range=rule.range, **kw))

    @staticmethod
    def tau(s: Any) -> float | None:
        """A lowpass's tau (probes and PES pre-synapses are lowpass only, see check.py)."""
        if s is None:
            return None
        return float(s.lowpass) if isinstance(s, m.Lowpass) else float(s)

    @staticmethod
    def synapse(s: Any) -> float | ir.Synapse | None:
        """A connection's synapse: a lowpass stays its tau (a float), any other kind is (kind, params)."""
        kind = m.synapse_kind(s)
        if kind is None or kind[0] == "lowpass":
            return Lowering.tau(s)
        name, params = kind
        tau = SYNAPSES[name].as_lowpass(params)
        if tau is not None:
            return float(tau)
        return ir.Synapse(kind=name, params=tuple(
            (p, tuple(map(float, v)) if isinstance(v, list) else float(v)) for p, v in params.items()))

    def probes(self) -> None:
        for name, p in self.spec.probes.items():
            target, _ = m.parse_ref(p.of)
            kind = self.facts.kinds[target]
            kw = self.where(("probes", name))
            tau = self.tau(p.synapse)
            every = sample_steps(p.sample_every, self.spec.dt)
            if m.layer_of(p.of) is not None:
                self.ops.append(self.layer_probe(name, p, tau, every, kw))
                continue
            if m.is_neurons(p.of):  # Nengo's Probe(ens.neurons[...]): activities (output, spikes) or voltages
                signal = f"{target}.state" if p.kind == "voltage" else f"{target}.act"
                size = self.signals[signal].size
                self.ops.append(ir.Probe(name=f"probe:{name}", target=signal, size=size, index=self.index(p.of, size),
                                         synapse=tau, what="voltage" if p.kind == "voltage" else "spikes",
                                         sample_every=every, **kw))
                continue
            if kind == "ensembles" and p.kind == "output":
                d = self.spec.ensembles[target].dimensions
                idx = self.index(p.of, d)
                size = len(idx) if idx is not None else d
                sink = f"probe:{name}:sink"
                self.ops.append(ir.Sink(name=sink, size=size, sink="probe", **kw))
                self.signal(f"{sink}.in", size)
                self.ops.append(ir.Connection(name=f"probe:{name}:decode", pre=target, pre_size=d, post=sink,
                                              post_size=size, mid_size=size, from_ensemble=True, pre_index=idx, synapse=None,
                                              **kw))
                self.ops.append(ir.Probe(name=f"probe:{name}", target=f"{sink}.in", size=size, synapse=tau,
                                         sample_every=every, **kw))
                continue
            if kind == "ensembles":
                signal = {"spikes": f"{target}.act", "voltage": f"{target}.state", "input": f"{target}.in"}[p.kind]
            elif kind in ("outputs", "actuators") or (p.kind == "input" and f"{target}.in" in self.signals):
                signal = f"{target}.in"
            else:
                signal = target
            size = self.signals[signal].size
            idx = self.index(p.of, size) if kind != "ensembles" or p.kind == "input" else None
            self.ops.append(ir.Probe(name=f"probe:{name}", target=signal, size=size, index=idx, synapse=tau, what=p.kind,
                                     sample_every=every, **kw))

    def layer_probe(self, name: str, p: m.Probe, tau: float | None, every: int | None, kw: dict) -> ir.Probe:
        """A probe of layer i of a stack: its output (as the next layer reads it), its input (the weighted sum
        before its neuron) or its spikes (Hz, the output times the layer's scale)."""
        target, _ = m.parse_ref(p.of)
        i, stack = m.layer_of(p.of), self.spec.layers[target]
        out = target if i == len(stack.stack) - 1 else f"{target}.layer{i}"
        neuron = next((o for o in self.ops if isinstance(o, ir_layers.LayerNeuron) and o.output == out), None)
        signal = neuron.input if p.kind == "input" and neuron is not None else out
        size = self.signals[signal].size
        return ir.Probe(name=f"probe:{name}", target=signal, size=size, index=self.index(p.of, size), synapse=tau,
                        what=p.kind, sample_every=every, gain=neuron.scale if p.kind == "spikes" else None, **kw)

    # -- layer stacks ------------------------------------------------------------
    def layers(self) -> None:
        """One op per layer (see nspec/ir/layers.py); weights in the internal layout (see load_stack_weights)."""
        for name in self._stack_order():
            stack = self.spec.layers[name]
            path = ("layers", name)
            shapes = self.facts.layer_shapes[name]
            kernels = load_stack_weights(self.base, stack, shapes, self.spec.seed, name, self.ls.root)
            src, _ = m.parse_ref(stack.input)
            src_size = self.facts.sizes[src]
            index = self.index(stack.input, src_size)
            signal = src
            if self.facts.kinds[src] == "ensembles":  # decoded into a sink first, in the same step
                d = self.spec.ensembles[src].dimensions
                size = len(index) if index is not None else d
                sink = f"{name}:input"
                kw = self.where(path + ("input",))
                self.ops.append(ir.Sink(name=sink, size=size, sink="layer_input", **kw))
                self.signal(f"{sink}.in", size)
                self.ops.append(ir.Connection(name=f"{sink}:decode", pre=src, pre_size=d, post=sink,
                                              post_size=size, mid_size=size, from_ensemble=True,
                                              pre_index=index, synapse=None, **kw))
                signal, index, src_size = f"{sink}.in", None, size
            if index is not None:  # storage is flat row-major: only a selection needs an op
                out = f"{name}.input"
                self.ops.append(ir_layers.Reshape(name=f"{name}:input", input=signal, output=out, in_size=src_size,
                                                  out_shape=tuple(shapes[0]), index=index, stack=name, layer=-1,
                                                  **self.where(path + ("input",))))
                self.signal(out, int(np.prod(shapes[0])), tuple(shapes[0]))
                signal = out
            last, start = len(stack.stack) - 1, len(self.ops)
            for i, layer in enumerate(stack.stack):
                signal = self.layer(name, stack, i, layer, signal, shapes, kernels, i == last)
            self.ops[start:] = self.scaled(name, stack, self.ops[start:])

    def scaled(self, name: str, stack: m.LayerStack, ops: list) -> list:
        """The stack's ops with each neuron layer's scale: the stack's one number, its list (one per neuron
        layer, in order) or the scales calibrated from its data (nspec/calibration.py)."""
        from .calibration import DEFAULT_RATE_DT, calibrated_scales, stack_ops

        sfr = stack.scale_firing_rates
        neurons = [o.name for o in ops if isinstance(o, ir_layers.LayerNeuron)]
        if isinstance(sfr, (int, float)):
            scales = dict.fromkeys(neurons, float(sfr))
        elif isinstance(sfr, list):
            scales = dict(zip(neurons, map(float, sfr)))
        else:
            c = sfr.calibrate
            samples = stack_samples(c, self.base, self.ls.root, self.facts.layer_shapes[name][0])
            try:
                rate = c.rate if c.rate is not None else DEFAULT_RATE_DT / self.spec.dt
                scales = calibrated_scales(stack_ops(ops, name), samples, c.percentile, rate)
            except ValueError as e:
                raise NSpecError([Diagnostic("NS304", f"layers.{name}: cannot calibrate from '{c.file}': {e}",
                                             self.ls.loc(("layers", name, "scale_firing_rates"), key=True))]) from None
        return [replace(o, scale=scales[o.name]) if o.name in scales else o for o in ops]

    def _stack_order(self) -> list[str]:
        """Stacks after the stacks they read (the checks ruled out same-step loops)."""
        order: list[str] = []
        for n in self.spec.layers:  # each stack has one input: walk up its chain, no recursion
            chain: list[str] = []
            while n in self.spec.layers and n not in order and n not in chain:
                chain.append(n)
                n, _ = m.parse_ref(self.spec.layers[n].input)
            order.extend(reversed(chain))
        return order

    def layer(self, name: str, stack: m.LayerStack, i: int, layer: Any, x: str, shapes: list, kernels: dict,
              last: bool) -> str:
        kw = {**self.where(("layers", name, "stack", i)), "stack": name, "layer": i}
        out = name if last else f"{name}.layer{i}"
        in_shape, out_shape = tuple(shapes[i]), tuple(shapes[i + 1])
        neuron = layer_neuron(stack, layer)
        pre = f"{name}.layer{i}.pre" if neuron is not None else out
        op_name = f"{name}:layer{i}"
        bias = kernels.get(f"layer{i}.bias")
        bias = ir.frozen_array(bias) if bias is not None else None
        self.ops.append(LAYERS[layer.type].lower(layer, in_shape, out_shape, kernels.get(f"layer{i}.kernel"), bias,
                                                 name=op_name, input=x, output=pre, **kw))
        size = int(np.prod(out_shape))
        self.signal(pre, size, out_shape if len(out_shape) > 1 else ())
        if neuron is not None:
            self.ops.append(ir_layers.LayerNeuron(
                name=f"{op_name}:neuron", input=pre, output=out, size=size, neuron=ir_neuron(neuron),
                scale=1.0, seed=derive(self.spec.seed, f"{op_name}:neuron"), **kw))
            self.signal(out, size, out_shape if len(out_shape) > 1 else ())
        return out

    def run(self) -> ir.Graph:
        self.sources()
        self.ensembles()
        self.nodes()
        self.layers()
        self.connections()
        self.probes()
        meta = (("spec", self.ls.source.file), ("spec_sha256", self.ls.sha256))
        return ir.Graph(name=self.spec.name, dt=self.spec.dt, seed=self.spec.seed, ops=tuple(self.ops),
                        signals=tuple(self.signals.values()), params=tuple(self.spec.params.items()), meta=meta)


def ir_neuron(neuron) -> ir.Neuron:
    """The IR form of a spec neuron model: its kind and every parameter's value (None: a floor left out, null)."""
    return ir.Neuron(neuron.type, tuple((k, None if v is None else float(v))
                                        for k, v in neuron.model_dump(exclude={"type"}).items()))


def from_neurons(c: ir.Connection) -> ir.Connection:
    """A connection from neurons, u = T . a[pre_index], with its map given instead of solved.

    M = T . S (S selecting pre_index among the n_pre activities) becomes the connection's
    decoders, (out, n_pre). Into neurons as well, the full weights W = P . M (n_post, n_pre),
    P placing the rows at post_index, sit beside the transform they come from. Either way no
    solve is left for the NEF build."""
    out = len(c.post_index) if c.post_index is not None else c.post_size
    T = np.asarray(c.transform) if c.transform is not None else np.eye(out, c.mid_size)
    cols = list(c.pre_index) if c.pre_index is not None else list(range(c.pre_size))
    M = np.zeros((c.pre_size, out))
    np.add.at(M, cols, T.T)  # a repeated index adds, as a selection followed by the transform does
    if not c.post_neurons:
        return replace(c, pre_neurons=True, decoders=ir.frozen_array(M.T), pre_index=None, transform=None,
                       mid_size=out)
    rows = list(c.post_index) if c.post_index is not None else list(range(c.post_size))
    W = np.zeros((c.post_size, c.pre_size))
    np.add.at(W, rows, M.T)
    return replace(c, pre_neurons=True, transform=ir.frozen_array(T), weights=ir.frozen_array(W))


def lower(ls: LoadedSpec) -> ir.Graph:
    return Lowering(ls).run()


# --------------------------------------------------------------------------- layer weights
#
# Each layer kind declares its kernel's internal shape and how a channels_first file
# holds it (nspec/kinds/layers/); every signal is channels-last whatever the stack's
# ``layout``. The layout names the weights file's convention: channels_first files hold
# OIHW / (out, in) kernels as PyTorch does, and a layer right after a flatten reads the
# input flattened channel-major (C, H, W), as PyTorch's flatten gives; its rows are
# permuted into the (H, W, C) order of the internal flatten. Without a weights file
# every kernel is Glorot-uniform, U(-l, l) with l = sqrt(6 / (fan_in + fan_out)) (conv:
# fan = kh kw in, kh kw out), drawn from a seed derived from the spec seed and
# "<stack>/layer<i>" (so each layer's draw is independent of the others); biases are 0.


def _flatten_perm(stack: m.LayerStack, shapes: list, i: int) -> np.ndarray | None:
    """For layer i of a stack, right after a flatten: internal row -> weights-file row (see flatten.file_order)."""
    if i == 0 or stack.stack[i - 1].type != "flatten":
        return None
    return file_order(shapes[i - 1], stack.layout)


def _weighted(stack: m.LayerStack, shapes: list):
    """(i, layer, its kind, its internal kernel shape) for every layer of the stack that has weights."""
    for i, layer in enumerate(stack.stack):
        kind = LAYERS[layer.type]
        shape = kind.kernel_shape(layer, shapes[i])
        if shape is not None:
            yield i, layer, kind, shape


def glorot_kernels(stack: m.LayerStack, shapes: list, seed: int, name: str) -> dict[str, np.ndarray]:
    """Seeded Glorot-uniform kernels (internal layout) and zero biases for every layer that has weights.

    A kernel (*window, in, out) has fan_in = prod(window) in and fan_out = prod(window) out."""
    out: dict[str, np.ndarray] = {}
    for i, layer, _, shape in _weighted(stack, shapes):
        window = math.prod(shape[:-2])
        fan_in, fan_out = window * shape[-2], window * shape[-1]
        rng = np.random.default_rng(derive(seed, f"{name}/layer{i}"))
        limit = np.sqrt(6.0 / (fan_in + fan_out))
        out[f"layer{i}.kernel"] = rng.uniform(-limit, limit, size=shape)
        if has_bias(stack, layer):
            out[f"layer{i}.bias"] = np.zeros(shape[-1])
    return out


def kernels_from_file(stack: m.LayerStack, shapes: list, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Weights-file arrays (in the stack's layout) -> internal layout."""
    out: dict[str, np.ndarray] = {}
    for i, layer, kind, _ in _weighted(stack, shapes):
        k = kind.to_internal(np.asarray(arrays[f"layer{i}.kernel"], dtype=float), stack.layout)
        perm = _flatten_perm(stack, shapes, i)
        out[f"layer{i}.kernel"] = k[perm] if perm is not None else k
        if has_bias(stack, layer):
            out[f"layer{i}.bias"] = np.asarray(arrays[f"layer{i}.bias"], dtype=float)
    return out


def kernels_to_file(stack: m.LayerStack, shapes: list, kernels: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Internal layout -> the arrays of the stack's weights file (inverse of kernels_from_file)."""
    out: dict[str, np.ndarray] = {}
    for i, _, kind, _ in _weighted(stack, shapes):
        k = np.asarray(kernels[f"layer{i}.kernel"], dtype=float)
        perm = _flatten_perm(stack, shapes, i)
        if perm is not None:
            k = k[np.argsort(perm)]
        out[f"layer{i}.kernel"] = kind.to_file(k, stack.layout)
        if f"layer{i}.bias" in kernels:
            out[f"layer{i}.bias"] = np.asarray(kernels[f"layer{i}.bias"], dtype=float)
    return out


def read_file(what, name: str, base: Path, root: Path | None, code: str):
    """``what(path)`` for file ``name`` (relative to ``base``, inside ``root``); NSpecError naming it on a problem.

    The checks read the same files first and report at the spec line; this meets only a file that
    changed since."""
    try:
        return what(files.resolve(name, base, root if root is not None else files.project_root(base)))
    except files.FileProblem as e:
        raise NSpecError([Diagnostic(e.code or code, e.message, notes=e.notes)]) from None


def load_stack_weights(base: Path, stack: m.LayerStack, shapes: list, seed: int, name: str,
                       root: Path | None = None) -> dict[str, np.ndarray]:
    """A stack's kernels in the internal layout: from its weights file (relative to the spec) or seeded Glorot."""
    if stack.weights is None:
        return glorot_kernels(stack, shapes, seed, name)
    arrays = read_file(files.read_npz, stack.weights, base, root, "NS304")
    return kernels_from_file(stack, shapes, from_file(stack, arrays))


def stack_samples(data: m.SampleData, base: Path, root: Path | None, shape: tuple) -> np.ndarray:
    """A stack's input samples from ``data`` (file relative to the spec), flat: (n, prod(shape))."""
    a = read_file(lambda f: files.read_array(f, data.key), data.file, base, root, "NS304")
    size = int(np.prod(shape))
    if a.ndim < 2 or a[0].size != size or (a.ndim > 2 and tuple(a.shape[1:]) != tuple(shape)):
        raise NSpecError([Diagnostic("NS304", f"'{data.key}' in '{data.file}' has shape {list(a.shape)}; "
                                     f"samples of the stack's input are (n, {', '.join(map(str, shape))}) "
                                     f"or (n, {size})")])
    return np.asarray(a, float).reshape(len(a), size)
