"""NIR export: the built IR of a spec (the cpu pipeline's, NEF build included) as a NIR graph.

NIR is continuous-time: spikes are Dirac deltas of weight 1, which nspec renders
as activities of height 1/dt for one step, so a weight applied to spikes means the
same in both. Tensors are channels-first, without a batch axis: an nspec
(H, W, C) image is a NIR (C, H, W) tensor. docs/nir.md states every choice; in short:

======================  ============================================================
nspec                   NIR
======================  ============================================================
dense                   Linear (no bias) / Affine, weight (out, in)
conv2d, conv1d          Conv2d / Conv1d, weight (out, in, kh, kw); padding valid, or
                        same when it is symmetric (else NS465, cut there)
avg_pool2d, flatten     AvgPool2d, Flatten (start_dim 0: the whole tensor)
layer neuron, scale s   spiking_relu, loihi_spiking_relu: IF (r = s, threshold 1,
                        reset 0); lif, loihi_lif: LIF (tau = tau_rc, r = s, v_leak 0,
                        threshold 1, reset 0); then Scale(1 / s) unless s = 1 (nspec's
                        layer output is spikes / s); rate kinds as their spiking kind (NS466)
ensemble                Affine (gain e / radius, bias) -> LIF / IF (r = 1)
connection              Linear (T D, rows placed by post_index) [-> LI (tau, r = 1)]
probe                   Output [after an LI for its lowpass]
======================  ============================================================

Every node carries ``metadata`` (``nspec_neuron``, ``nspec_tau_ref``, ``nspec_stack``,
``nspec_layer``) so that nspec's own import restores what NIR cannot say (the neuron
kind, refractoriness); the graph's metadata holds ``nspec_dt``. What NIR cannot express
(PES learning, host nodes and functions, robot sensors and actuators, noise and
function inputs, adaptive neurons, input projections, voltage probes) is a warning
(NS465) and a boundary: the signals it makes are Input nodes, the ones it takes are
Output nodes, so the rest still travels. A passthrough node is the sum of what enters it
(NIR sums the edges into a node). ``nspec export --for snntorch|norse`` then rewrites the
graph into what that reader reads (nir_readers).
"""

from __future__ import annotations

import math

import io
import re
from pathlib import Path

import numpy as np

from .. import ir, outputs
from ..diagnostics import Diagnostic, Severity
from ..ir import layers as irl
from ..kinds.layers.avg_pool2d import AvgPool2D
from ..kinds.layers.conv1d import Conv1D
from ..kinds.layers.conv2d import Conv2D
from ..kinds.layers.dense import Dense
from ..kinds.layers.flatten import file_order
from . import need

SPIKING = {"relu": "spiking_relu", "lif_rate": "lif"}  # rate kinds NIR has no node for -> the spiking kind
IF_KINDS, LIF_KINDS = {"spiking_relu", "loihi_spiking_relu"}, {"lif", "loihi_lif"}
WRITER = "nspec export"  # the graph's nspec_writer metadata: how `export -o` knows a file it may replace


def NIR_MARK(path: Path) -> bool:
    """Whether ``path`` is a NIR file nspec wrote (its graph's ``nspec_writer`` says so); any other HDF5 is not."""
    h5py = need("h5py")
    try:
        with h5py.File(path, "r") as f:
            mark = f.get("node/metadata/nspec_writer")
            value = mark[()] if isinstance(mark, h5py.Dataset) and mark.size == 1 and mark.ndim == 0 else b""
    except Exception:  # noqa: BLE001 - h5py's errors for a file that is not HDF5: not ours
        return False
    return (value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)) == WRITER


NIR_MARK.by_path = True


def node_name(text: str) -> str:
    """An op or signal name as a NIR node name (letters, digits, _: safe as a torch module name too)."""
    return re.sub(r"\W", "_", text)


def _chw(shape: tuple) -> tuple:
    return (shape[-1], *shape[:-1]) if len(shape) > 1 else tuple(shape)


class Exporter:
    """Walks the built IR: each exported op becomes NIR nodes that take and give IR signals; the signals are
    joined into edges at the end (several writers of one signal sum, as NIR sums edges into a node), and a
    signal no exported op writes, or one only an unexported op reads, is an Input or Output of the graph."""

    def __init__(self, graph: ir.Graph):
        self.nir = need("nir")
        self.g = graph
        self.nodes: dict[str, object] = {}
        self.edges: list[tuple[str, str]] = []
        self.writers: dict[str, list[str]] = {}  # signal -> the NIR nodes whose outputs sum to it
        self.readers: list[tuple[str, str]] = []  # (signal, NIR node taking it)
        self.leaving: list[tuple[str, str]] = []  # (signal, Output name): read by what is not exported
        self.perm: dict[str, np.ndarray] = {}  # flattened signal -> its (C, H, W) order
        self.warnings: list[Diagnostic] = []
        self.shapes = {s.name: tuple(s.shape) or (s.size,) for s in graph.signals}
        self.sizes = graph.signal_sizes()

    def warn(self, code: str, o, message: str, *notes: str) -> None:
        self.warnings.append(Diagnostic(code, message, loc=getattr(o, "loc", None), notes=notes,
                                        severity=Severity.WARNING))

    def add(self, name: str, node, meta: dict | None = None, reads: str | None = None,
            writes: str | None = None) -> str:
        name = base = node_name(name)
        k = 1
        while name in self.nodes:  # a probe named as its target, say
            k += 1
            name = f"{base}_{k}"
        if meta:
            node.metadata = {**(node.metadata or {}), **meta}
        self.nodes[name] = node
        if reads is not None:
            self.readers.append((reads, name))
        if writes is not None:
            self.writers.setdefault(writes, []).append(name)
        return name

    def shape(self, signal: str) -> np.ndarray:
        return np.array(_chw(self.shapes.get(signal, (self.sizes.get(signal, 1),))))

    def build(self):
        for o in self.g.ops:
            if isinstance(o, ir.Ensemble):  # first: the connections into them need their nodes' names
                self.ensemble(o)
        for o in self.g.ops:
            if not isinstance(o, ir.Ensemble):
                self.op(o)
        inputs: dict[str, str] = {}
        for signal, node in self.readers:
            if signal in self.writers:
                self.edges.extend((w, node) for w in self.writers[signal])
            else:  # made by what is not exported (a host input, a sensor, a cut op): an Input
                if signal not in inputs:
                    inputs[signal] = self.add(signal, self.nir.Input(input_type={"input": self.shape(signal)}))
                self.edges.append((inputs[signal], node))
        for signal, name in self.leaving:
            if signal in self.writers:
                out = self.add(name, self.nir.Output(output_type={"output": self.shape(signal)}))
                self.edges.extend((w, out) for w in self.writers[signal])
        return self.nir.NIRGraph(nodes=self.nodes, edges=self.edges, type_check=False,  # checked without aliases
                                 metadata={"nspec_dt": float(self.g.dt), "nspec_name": self.g.name,
                                           "nspec_writer": WRITER})

    # -- ops -------------------------------------------------------------------------------------
    def op(self, o) -> None:
        nir = self.nir
        meta = {"nspec_stack": o.stack, "nspec_layer": int(o.layer)} if isinstance(o, irl.LayerOp) else {}
        if isinstance(o, irl.Reshape) and o.layer == -1:  # a stack's input: its Input takes the stack's shape
            if o.index is not None:
                return self.cut(o, "it selects part of the stack's input")
            self.shapes[o.input] = tuple(o.out_shape)
            self.alias(o.input, o.output)
        elif isinstance(o, Dense):
            w = np.asarray(o.kernel, float)
            if o.input in self.perm:  # right after a flatten: rows in NIR's (C, H, W) order
                w = w[np.argsort(self.perm[o.input])]
            w = w.T
            node = nir.Linear(weight=w) if o.bias is None else nir.Affine(weight=w, bias=np.asarray(o.bias, float))
            self.add(o.name, node, meta, o.input, o.output)
        elif isinstance(o, (Conv2D, Conv1D)):
            before, after = o.pads[0::2], o.pads[1::2]
            if tuple(before) != tuple(after):
                return self.cut(o, "its padding is asymmetric (same padding with an even kernel or a stride), "
                                   "which NIR's Conv padding cannot say")
            w = np.asarray(o.kernel, float)
            w = w.transpose(3, 2, 0, 1) if w.ndim == 4 else w.transpose(2, 1, 0)
            bias = np.zeros(w.shape[0]) if o.bias is None else np.asarray(o.bias, float)
            meta["nspec_bias"] = int(o.bias is not None)
            if w.ndim == 4:
                node = nir.Conv2d(input_shape=tuple(o.in_shape[:2]), weight=w, stride=tuple(o.strides),
                                  padding=tuple(before), dilation=1, groups=1, bias=bias)
            else:
                node = nir.Conv1d(input_shape=o.in_shape[0], weight=w, stride=o.stride, padding=before[0],
                                  dilation=1, groups=1, bias=bias)
            self.add(o.name, node, meta, o.input, o.output)
        elif isinstance(o, AvgPool2D):
            node = nir.AvgPool2d(kernel_size=np.array(o.pool), stride=np.array(o.strides), padding=np.array([0, 0]))
            self.add(o.name, node, meta, o.input, o.output)
        elif isinstance(o, irl.Reshape):  # flatten
            if o.index is not None:
                return self.cut(o, "it selects part of its input")
            shape = self.shapes.get(o.input, (o.in_size,))
            node = nir.Flatten(input_type={"input": np.array(_chw(shape))}, start_dim=0, end_dim=-1)
            self.add(o.name, node, meta, o.input, o.output)
            if len(shape) > 1:
                self.perm[o.output] = file_order(tuple(shape), "channels_first")
        elif isinstance(o, irl.LayerNeuron):
            node = self.neuron(o, o.neuron, np.full(tuple(self.shape(o.input)), float(o.scale)))
            if node is None:
                return
            meta = {**meta, **self.neuron_meta(o.neuron)}
            self.alias_shape(o.input, o.output)
            if o.scale == 1:
                self.add(o.name, node, meta, o.input, o.output)
                return
            self.add(o.name, node, meta, o.input, f"{o.output}:spikes")  # y = spikes / s
            self.add(f"{o.name}_scale", nir.Scale(scale=np.full(tuple(self.shape(o.input)), 1.0 / o.scale)), meta,
                     f"{o.output}:spikes", o.output)
        elif isinstance(o, ir.Connection):
            self.connection(o)
        elif isinstance(o, ir.Probe):
            self.probe(o)
        elif isinstance(o, ir.Source):
            what = {"host": "a host input", "sensor": "a robot sensor"}.get(o.source, f"a {o.source} input")
            self.warn("NS465", o, f"'{o.name}' is {what}, which NIR cannot compute: it becomes the graph's Input "
                                  f"'{node_name(o.name)}'")
        elif isinstance(o, ir.Sink):
            if o.sink in ("probe", "layer_input"):  # a decoded probe's or a stack's input: exported ops read it
                return
            what = {"actuator": "a robot actuator", "output": "an output to the host",
                    "error": "the error of a learning rule"}.get(o.sink, "a sink")
            self.warn("NS465", o, f"'{o.name}' is {what}: what drives it becomes the graph's Output "
                                  f"'{node_name(o.name)}'")
            self.leaving.append((o.reads[0], o.name))
        elif isinstance(o, ir.Node) and o.node == "passthrough" and o.function is None:
            self.alias(f"{o.name}.in", o.name)  # NIR sums the edges into a node: the node is its input
        elif isinstance(o, ir.PES):
            self.warn("NS465", o, f"NIR has no learning rules: '{o.name}' is left out, and the connection it "
                                  "trains is exported with the decoders the NEF build gave it")
        else:
            what = "a host node" if isinstance(o, ir.Node) else f"a {type(o).__name__}"
            self.cut(o, f"it is {what}, which NIR cannot express")

    def alias(self, signal: str, other: str) -> None:
        """``other`` is ``signal`` (a reshape that NIR's tensors make unnecessary)."""
        self.readers.append((signal, f"@{other}"))
        self.writers.setdefault(other, []).append(f"@{other}")
        self.alias_shape(signal, other)

    def alias_shape(self, signal: str, other: str) -> None:
        self.shapes[other] = self.shapes.get(signal, self.shapes.get(other))
        if signal in self.perm:
            self.perm[other] = self.perm[signal]

    def cut(self, o, why: str) -> None:
        """``o`` is not exported: what it reads leaves the graph (Outputs), what it writes enters (Inputs)."""
        self.warn("NS465", o, f"'{o.name}' is not exported: {why}; its inputs become Outputs and its outputs "
                              "Inputs of the graph")
        for r in o.reads:
            self.leaving.append((r, f"{r}_out"))

    @staticmethod
    def neuron_meta(neuron: ir.Neuron) -> dict:
        # a floor of None (none) is stored as -inf, which the import reads back as null
        return {"nspec_neuron": neuron.kind, **{f"nspec_{k}": -math.inf if v is None else float(v)
                                                for k, v in neuron.values}}

    def neuron(self, o, neuron: ir.Neuron, r: np.ndarray):
        nir, kind, n = self.nir, neuron.kind, r.shape
        if kind in SPIKING:
            self.warn("NS466", o, f"'{o.name}' has {kind} (rate) neurons; NIR has none, so they are exported as "
                                  f"their spiking kind {SPIKING[kind]}", "nspec's own import restores the rate kind")
            kind = SPIKING[kind]
        if kind in IF_KINDS:
            return nir.IF(r=r, v_threshold=np.ones(n), v_reset=np.zeros(n))
        if kind in LIF_KINDS:
            p = neuron.params()
            if p.get("tau_ref", 0) > 0:
                self.warn("NS466", o, f"'{o.name}': NIR's LIF has no refractory period; tau_ref "
                                      f"{p['tau_ref']:g} s is kept only in the node's metadata (nspec_tau_ref)")
            if p.get("min_voltage", -math.inf) != -math.inf:
                self.warn("NS466", o, f"'{o.name}': NIR's LIF has no voltage floor; min_voltage "
                                      f"{p['min_voltage']:g} is kept only in the node's metadata (nspec_min_voltage)")
            return nir.LIF(tau=np.full(n, p["tau_rc"]), r=r, v_leak=np.zeros(n), v_threshold=np.ones(n),
                           v_reset=np.zeros(n))
        self.cut(o, f"NIR has no {kind} neuron")
        return None

    def ensemble(self, o: ir.Ensemble) -> None:
        if o.projection is not None:
            return self.cut(o, "its input projection onto the hypersphere is not a NIR node")
        lif = self.neuron(o, o.neuron, np.ones(o.n_neurons))
        if lif is None:
            return
        enc = self.nir.Affine(weight=np.asarray(o.gain, float)[:, None] * np.asarray(o.encoders, float) / o.radius,
                              bias=np.asarray(o.bias, float))
        e = self.add(f"{o.name}_encoders", enc, {"nspec_ensemble": o.name}, reads=f"{o.name}.in")
        self.add(o.name, lif, {"nspec_ensemble": o.name, **self.neuron_meta(o.neuron)}, reads=f"{o.name}.J",
                 writes=f"{o.name}.act")
        self.writers.setdefault(f"{o.name}.J", []).append(e)

    def connection(self, c: ir.Connection) -> None:
        nir = self.nir
        if c.function is not None and not c.from_ensemble:
            return self.cut(c, "it computes a function of a value on the host")
        if c.weights is not None:
            m = np.asarray(c.weights, float)
        else:
            if c.from_ensemble:
                mid = np.asarray(c.decoders, float)
            else:
                mid = np.eye(c.pre_size)[list(c.pre_index) if c.pre_index is not None else slice(None)]
            t = np.eye(mid.shape[0]) if c.transform is None else np.asarray(c.transform, float)
            m = (t * np.eye(mid.shape[0]) if t.ndim == 0 else np.atleast_2d(t)) @ mid
            if c.post_index is not None:
                placed = np.zeros((c.post_size, m.shape[0]))
                placed[list(c.post_index)] = np.eye(len(c.post_index))
                m = placed @ m
        if c.synapse is not None and not isinstance(c.synapse, float):
            return self.cut(c, f"its {c.synapse.kind} synapse is not a NIR node (a lowpass is: LI)")
        meta = {"nspec_connection": c.name}
        if c.synapse is None:
            self.add(c.name, nir.Linear(weight=m), meta, c.reads[0], c.writes[0])
            self.sizes.setdefault(c.writes[0], m.shape[0])
            return
        k = m.shape[0]
        self.add(c.name, nir.Linear(weight=m), meta, c.reads[0], f"{c.name}:u")
        self.add(f"{c.name}_synapse", nir.LI(tau=np.full(k, c.synapse), r=np.ones(k), v_leak=np.zeros(k)), meta,
                 f"{c.name}:u", c.writes[0])
        self.sizes.setdefault(c.writes[0], k)  # the size of an Output it may feed

    def probe(self, p: ir.Probe) -> None:
        name = p.name.split(":", 1)[-1]
        if p.what not in ("output", "spikes") or p.index is not None:
            return self.warn("NS465", p, f"probe '{name}' records {p.what if p.index is None else 'part of a value'}"
                                         "; a NIR graph's outputs are whole values, so it is left out")
        signal = p.target
        if p.synapse is not None:
            k = self.sizes.get(signal, p.size)
            self.add(f"{name}_filter", self.nir.LI(tau=np.full(k, float(p.synapse)), r=np.ones(k),
                                                   v_leak=np.zeros(k)), reads=signal, writes=f"{p.name}:filtered")
            self.shapes[f"{p.name}:filtered"] = self.shapes.get(signal, (k,))
            signal = f"{p.name}:filtered"
        self.leaving.append((signal, name))


def build_graph(ls, reader: str = "nir"):
    """(NIR graph, warnings) for a loaded spec, from the cpu pipeline's built IR, as ``reader`` reads NIR."""
    from ..artifact import compile_spec
    from .nir_readers import for_reader

    ex = Exporter(compile_spec(ls, "cpu").graph)
    graph = _drop_aliases(ex.nir, ex.build())
    return for_reader(ex.nir, graph, reader, ex.warnings), ex.warnings


def _drop_aliases(nir, graph):
    """Join the edges through alias placeholders (``@signal``) and drop them."""
    edges = graph.edges
    while any(a.startswith("@") or b.startswith("@") for a, b in edges):
        alias = next(x for e in edges for x in e if x.startswith("@"))
        ins = [a for a, b in edges if b == alias]
        outs = [b for a, b in edges if a == alias]
        edges = [e for e in edges if alias not in e] + [(a, b) for a in ins for b in outs]
    return nir.NIRGraph(nodes=graph.nodes, edges=edges, metadata=graph.metadata)


def export_nir(spec: str, output: str, root=None, reader: str = "nir") -> tuple[Path, list[Diagnostic]]:
    """Write ``spec``'s network to ``output`` as NIR (HDF5, the nir package's writer) for ``reader``
    (nir_readers); (path, warnings)."""
    from ..schema import load

    nir = need("nir")
    ls = load(spec, root=root)
    graph, warnings = build_graph(ls, reader)
    outputs.refuse_inputs(output, [spec])
    buf = io.BytesIO()
    nir.write(buf, graph)
    return outputs.write_file(output, buf.getvalue(), replaces=NIR_MARK), warnings
