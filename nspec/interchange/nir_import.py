"""NIR import: a chain Input -> layers and neurons -> Output as a layer stack (``layout: channels_first``).

Mapping (docs/nir.md has the reasons):

==============  ===================================================================
Affine, Linear  dense (weight (out, in)); the weight times the scale s of the spiking
                layer before it (nspec's layer output is spikes / (dt s))
Conv2d, Conv1d  conv2d, conv1d; padding 0 (valid) or the symmetric pads of
                TensorFlow's same rule; dilation and groups 1
AvgPool2d       avg_pool2d (no padding); SumPool2d: avg_pool2d, the next layer's
                weight times the window's size
Flatten         flatten (the whole tensor)
Scale           a uniform factor folded into the next layer's weight
IF              the neuron of the layer before it: s = r / v_threshold, reset 0;
                loihi_spiking_relu (reset to 0, as IF) unless nspec wrote the file
LIF             lif with tau_rc = tau, s = r / v_threshold, v_leak 0, reset 0,
                tau_ref 0 (NIR has none) unless nspec wrote the file
==============  ===================================================================

A node nspec wrote carries ``nspec_neuron`` (and its parameters) in its metadata, which
is taken over; the graph's ``nspec_dt`` sets the spec's dt (else 1 ms). Any other node
type, or a graph that is not one chain, is an error naming the node (NS461, NS463).

The file is HDF5, read from bytes under a size cap; before the nir package parses it,
every object is walked: external links, external or virtual storage, non-numeric data
and arrays over the size limit are refused (NS460).
"""

from __future__ import annotations

import io
import math
from collections import Counter

import numpy as np

from .. import files
from . import MAX_MODEL_BYTES, MAX_TENSOR_VALUES, need, problem
from .nir_dialects import detect, note
from .nir_nodes import CONVERTERS, NO_PLACE, Walk
from .stack import ImportedStack

MAX_OBJECTS = 100_000


def _check_hdf5(data: bytes, path: str) -> None:
    """Walk every object of the HDF5 file before anything reads its data."""
    h5py = need("h5py")
    try:
        f = h5py.File(io.BytesIO(data), "r")
    except Exception:  # noqa: BLE001 - h5py's errors for a file that is not HDF5
        raise problem("NS460", f"'{path}' is not a NIR file (not HDF5)") from None
    seen, total = 0, 0
    with f:
        stack = [f]
        while stack:
            g = stack.pop()
            for key in list(g.keys()):
                seen += 1
                if seen > MAX_OBJECTS:
                    raise problem("NS460", f"'{path}' holds over {MAX_OBJECTS} objects")
                link = g.get(key, getlink=True)
                if not isinstance(link, h5py.HardLink):
                    raise problem("NS460", f"'{path}' links to other files or objects ({g.name}/{key}); "
                                  "nspec reads only the file itself")
                obj = g[key]
                if isinstance(obj, h5py.Group):
                    stack.append(obj)
                    continue
                if obj.external or obj.is_virtual:
                    raise problem("NS460", f"dataset {obj.name} of '{path}' is stored outside the file")
                text = h5py.check_string_dtype(obj.dtype) is not None
                if not text and (obj.dtype.kind not in "biufS" or obj.dtype.hasobject):
                    raise problem("NS460", f"dataset {obj.name} of '{path}' holds {obj.dtype} data, not numbers")
                n = math.prod(obj.shape or ())
                total += n
                if n > MAX_TENSOR_VALUES or total > 4 * MAX_TENSOR_VALUES:
                    raise problem("NS460", f"dataset {obj.name} of '{path}' declares {n} values, over the limit")


def read_graph(path: str):
    nir = need("nir")
    try:
        data = files.read_bytes(path, MAX_MODEL_BYTES)
    except files.FileProblem as e:
        raise problem(e.code or "NS460", e.message, *e.notes) from None
    _check_hdf5(data, path)
    try:
        return nir.read(io.BytesIO(data))
    except Exception as e:  # noqa: BLE001 - the nir package's errors for a malformed graph
        raise problem("NS460", f"'{path}' is not a NIR graph nspec can read ({type(e).__name__}: "
                      f"{' '.join(str(e).split())[:120]})") from None


def _meta(node) -> dict:
    out = {}
    for k, v in (getattr(node, "metadata", None) or {}).items():
        v = v.decode() if isinstance(v, bytes) else v
        out[k] = v.item() if isinstance(v, np.generic) or (isinstance(v, np.ndarray) and v.ndim == 0) else v
    return out


def chain(graph, path: str) -> list[tuple[str, object]]:
    """The nodes from the Input to the Output, in order (NS463 unless the graph is one chain)."""
    nir = need("nir")
    nodes = graph.nodes
    outs, ins = {}, {}
    for a, b in graph.edges:
        for x in (a, b):
            if x not in nodes:
                raise problem("NS460", f"an edge of '{path}' names '{x}', which is not a node")
        outs.setdefault(a, []).append(b)
        ins.setdefault(b, []).append(a)
    inputs = [k for k, n in nodes.items() if isinstance(n, nir.Input)]
    if len(inputs) != 1 or sum(isinstance(n, nir.Output) for n in nodes.values()) != 1:
        raise problem("NS463", f"'{path}' has {len(inputs)} Input and "
                      f"{sum(isinstance(n, nir.Output) for n in nodes.values())} Output nodes; a layer stack "
                      "has one of each")
    order, at = [], inputs[0]
    while True:
        order.append((at, nodes[at]))
        if isinstance(nodes[at], nir.Output):
            break
        nxt = outs.get(at, [])
        if len(nxt) != 1 or len(ins.get(nxt[0], [])) != 1:
            raise problem("NS463", f"node '{at}' of '{path}' feeds {len(nxt)} nodes"
                          + (f" and '{nxt[0]}' takes {len(ins.get(nxt[0], []))}" if len(nxt) == 1 else "")
                          + "; nspec imports a single chain of layers as a layer stack")
        at = nxt[0]
        if len(order) > len(nodes):
            raise problem("NS463", f"'{path}' loops back to '{at}'; a layer stack has no recurrence")
    if len(order) != len(nodes):
        left = sorted(set(nodes) - {k for k, _ in order})
        raise problem("NS463", f"nodes {', '.join(left[:5])} of '{path}' are not on the chain from its Input "
                      "to its Output")
    return order


def import_nir(path: str, dialect: str | None = None, run_dt: float | None = None) -> ImportedStack:
    """The chain of a NIR file as a layer stack; ``dialect`` forces the file's conventions (nir_dialects),
    ``run_dt`` is the spec's dt when the command gives one (else the file's)."""
    graph = read_graph(path)
    order = chain(graph, path)
    d, dt, why = detect(graph, _meta(graph), dialect)
    shape = tuple(int(x) for x in np.asarray(order[0][1].input_type["input"]).reshape(-1))
    if not 1 <= len(shape) <= 3 or min(shape) < 1:
        raise problem("NS463", f"the Input of '{path}' has shape {list(shape)}; nspec needs (C, H, W), (C, L) or (N,)")
    imp = ImportedStack(source=str(path), input_shape=(*shape[1:], shape[0]) if len(shape) > 1 else shape,
                        layout="channels_first", dt=run_dt or dt)
    w = Walk(imp=imp, path=str(path), dialect=d, dt=dt, shape=shape)
    for name, node in order[1:-1]:
        kind = type(node).__name__
        if kind not in CONVERTERS:
            raise problem("NS461", f"node '{name}' of '{path}' is a {kind}, which nspec does not import into a "
                          f"layer stack: {NO_PLACE.get(kind, 'nspec has no such node')}",
                          "supported: " + ", ".join(CONVERTERS))
        CONVERTERS[kind](w, name, node)
    _finish(w)
    imp.warnings = [note(path, d, dt, why, run_dt, w.spike_weights > 0), *w.warnings]
    return imp


def _finish(w: Walk) -> None:
    """The stack's neuron (its layers' most common) and scale (its first spiking layer's)."""
    imp, path = w.imp, w.path
    if w.factor != 1.0 or w.spikes:
        raise problem("NS462", f"'{path}' ends in a spiking layer or a scale; an nspec stack ends with a "
                      "layer's output", "end the graph with an Affine or Linear readout")
    if not imp.layers:
        raise problem("NS463", f"'{path}' has no layers")
    if w.neurons:
        common = Counter(repr(n) for _, n in w.neurons).most_common(1)[0][0]
        imp.neuron = next(n for _, n in w.neurons if repr(n) == common)
        for i, n in w.neurons:
            if repr(n) == common:
                del imp.layers[i]["neuron"]
        imp.scale_firing_rates = w.scales[0]
