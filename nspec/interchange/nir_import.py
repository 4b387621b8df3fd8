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
                tau_ref 0 and min_voltage null (NIR has neither) unless nspec wrote the file
==============  ===================================================================

A node nspec wrote carries ``nspec_neuron`` (and its parameters) in its metadata, which
is taken over. The file's writer (its dialect: nir_dialects) gives dt and the factor of
the weights after spiking nodes, said in one note (NS467). A graph that is not one chain
of these nodes (branches, sums, recurrence, LI and CubaLIF synapses) is a whole spec
(nir_graph); a node nspec cannot run is an error naming it and why (NS461).

The file is HDF5, read from bytes under a size cap; before the nir package parses it,
every object is walked (:mod:`.reading`): external links, external or virtual storage,
non-numeric data and arrays over the size limit are refused (NS460), and every dataset's
declared (uncompressed) size is added up against the memory budget (NS405).
"""

from __future__ import annotations

import io
import math

import numpy as np

from . import need, problem
from .nir_dialects import detect, note
from .nir_nodes import CONVERTERS, Walk, settle
from .reading import Holding, declare_all, model_bytes, walk_hdf5
from .stack import ImportedStack


def read_graph(path: str, max_memory: int | str | None = None):
    """The nir package's graph of ``path``: its HDF5 walked first (:mod:`.reading`), every dataset declared
    (the package reads them all) against the memory budget before it reads any."""
    nir = need("nir")
    data = model_bytes(path)
    holding = Holding(path, max_memory, len(data))
    declare_all(holding, walk_hdf5(data, path))
    try:
        return nir.read(io.BytesIO(data))
    except Exception as e:  # noqa: BLE001 - the nir package's errors for a malformed graph
        first = e
    try:  # types that do not line up (Norse writes its Input with the batch axis): nspec checks shapes itself
        return nir.read(io.BytesIO(data), type_check=False)
    except Exception:  # noqa: BLE001
        raise problem("NS460", f"'{path}' is not a NIR graph nspec can read ({type(first).__name__}: "
                      f"{' '.join(str(first).split())[:120]})") from None


def _meta(node) -> dict:
    out = {}
    for k, v in (getattr(node, "metadata", None) or {}).items():
        v = v.decode("utf-8", "replace") if isinstance(v, bytes) else v
        out[k] = v.item() if isinstance(v, np.generic) or (isinstance(v, np.ndarray) and v.ndim == 0) else v
    return out


def chain(graph, path: str) -> list[tuple[str, object]] | None:
    """The nodes from the Input to the Output, in order; None unless the graph is one such chain."""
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
        return None
    order, at = [], inputs[0]
    while not isinstance(nodes[at], nir.Output):
        order.append((at, nodes[at]))
        nxt = outs.get(at, [])
        if len(nxt) != 1 or len(ins.get(nxt[0], [])) != 1 or len(order) > len(nodes):
            return None
        at = nxt[0]
    order.append((at, nodes[at]))
    return order if len(order) == len(nodes) else None


def import_nir(path: str, max_memory: int | str | None = None, dialect: str | None = None,
               run_dt: float | None = None):
    """A NIR file as a layer stack (a chain of layers: :class:`ImportedStack`) or as a whole spec (any other
    graph: nir_graph's ``ImportedGraph``); ``dialect`` forces the file's conventions (nir_dialects),
    ``run_dt`` is the spec's dt when the command gives one (else the file's); the file's arrays are
    held within ``max_memory`` (nspec.budget)."""
    graph = read_graph(path, max_memory)
    d, dt, why = detect(graph, _meta(graph), dialect)
    order = chain(graph, path)
    w = Walk(imp=None, path=str(path), dialect=d, dt=dt, shape=())
    if order is None or any(type(n).__name__ not in CONVERTERS for _, n in order[1:-1]):
        from .nir_graph import ImportedGraph, lower_graph

        low = lower_graph(graph, str(path), w, run_dt or dt)
        return ImportedGraph(str(path), run_dt or dt, low,
                             [note(path, d, dt, why, run_dt, w.spike_weights > 0), *w.warnings])
    shape = d.input_shape(order[0][1].input_type["input"])
    if not 1 <= len(shape) <= 3 or min(shape) < 1:
        raise problem("NS463", f"the Input of '{path}' has shape {list(shape)}; nspec needs (C, H, W), (C, L) or (N,)")
    w.imp = ImportedStack(source=str(path), input_shape=(*shape[1:], shape[0]) if len(shape) > 1 else shape,
                          layout="channels_first", dt=run_dt or dt)
    w.shape = shape
    for name, node in order[1:-1]:
        CONVERTERS[type(node).__name__](w, name, node)
    if w.factor != 1.0 or w.spikes:
        raise problem("NS462", f"'{path}' ends in a spiking layer or a scale; an nspec stack ends with a "
                      "layer's output", "end the graph with an Affine or Linear readout")
    settle(w)
    w.imp.warnings = [note(path, d, dt, why, run_dt, w.spike_weights > 0), *w.warnings]
    return w.imp
