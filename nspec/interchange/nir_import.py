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
from ..diagnostics import Diagnostic, Severity
from ..ir.layers import conv_pads
from . import MAX_MODEL_BYTES, MAX_TENSOR_VALUES, need, problem
from .stack import ImportedStack

MAX_OBJECTS = 100_000
NEURON_NODES = ("IF", "LIF")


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


def _uniform(a, what: str, name: str, path: str) -> float:
    a = np.asarray(a, dtype=float).reshape(-1)
    if a.size == 0 or not np.allclose(a, a[0], rtol=1e-9, atol=0) or not np.all(np.isfinite(a)):
        raise problem("NS462", f"node '{name}' of '{path}' has {what} that differ between neurons; an nspec "
                      "layer's neurons share their parameters")
    return float(a[0])


def _pads(name, node, shape, k, s, path) -> str:
    p = node.padding
    if isinstance(p, (str, bytes)):
        p = p.decode() if isinstance(p, bytes) else p
        if p in ("valid", "same"):
            return p
    pads = [int(x) for x in np.atleast_1d(p)]
    if not any(pads):
        return "valid"
    same = [conv_pads(shape[1 + d], k[d], s[d], "same") for d in range(len(k))]
    if all(b == a == pads[d] for d, (_, b, a) in enumerate(same)):
        return "same"
    raise problem("NS462", f"node '{name}' of '{path}' pads by {pads}; nspec pads none (valid) or as "
                  f"TensorFlow's same rule ({[b for _, b, _ in same]} before, {[a for _, _, a in same]} after)")


def import_nir(path: str) -> ImportedStack:
    nir = need("nir")
    graph = read_graph(path)
    order = chain(graph, path)
    gm = _meta(graph)
    shape = tuple(int(x) for x in np.asarray(order[0][1].input_type["input"]).reshape(-1))
    if not 1 <= len(shape) <= 3 or min(shape) < 1:
        raise problem("NS463", f"the Input of '{path}' has shape {list(shape)}; nspec needs (C, H, W), (C, L) or (N,)")
    imp = ImportedStack(source=str(path), input_shape=(*shape[1:], shape[0]) if len(shape) > 1 else shape,
                        layout="channels_first", dt=float(gm["nspec_dt"]) if "nspec_dt" in gm else None)
    factor = 1.0  # folded into the next weighted layer: the scale of the spiking layer before it, Scale, SumPool
    last = None  # the weighted layer a neuron node may follow
    neurons, scales, warnings = [], [], []
    prev = None
    for name, node in order[1:-1]:
        kind = type(node).__name__
        if isinstance(node, (nir.Affine, nir.Linear)):
            w = np.asarray(node.weight, float) * factor
            if w.ndim != 2 or len(shape) != 1 or w.shape[1] != shape[0]:
                raise problem("NS462", f"node '{name}' of '{path}' ({kind}, weight {list(w.shape)}) does not take "
                              f"its input of shape {list(shape)}", "a dense layer takes a flat input: Flatten first")
            bias = np.asarray(node.bias, float) if isinstance(node, nir.Affine) else None
            last = imp.add({"type": "dense", "units": int(w.shape[0]), "neuron": None}, w, bias)
            shape, factor = (w.shape[0],), 1.0
        elif isinstance(node, (nir.Conv2d, nir.Conv1d)):
            w = np.asarray(node.weight, float) * factor
            nd = w.ndim - 2
            if len(shape) != nd + 1 or w.shape[1] != shape[0]:
                raise problem("NS462", f"node '{name}' of '{path}' ({kind}, weight {list(w.shape)}) does not take "
                              f"its input of shape {list(shape)}")
            if np.any(np.asarray(node.dilation) != 1) or int(node.groups) != 1:
                raise problem("NS462", f"node '{name}' of '{path}' is dilated or grouped; nspec's convolutions "
                              "are neither")
            k = list(w.shape[2:])
            s = [int(x) for x in np.broadcast_to(np.asarray(node.stride), (nd,))]
            padding = _pads(name, node, shape, k, s, path)
            entry = {"type": "conv2d" if nd == 2 else "conv1d", "filters": int(w.shape[0]),
                     "kernel": (k[0] if len(set(k)) == 1 else k) if nd == 2 else k[0]}
            if any(x != 1 for x in s):
                entry["strides"] = (s[0] if len(set(s)) == 1 else s) if nd == 2 else s[0]
            if padding == "same":
                entry["padding"] = "same"
            entry["neuron"] = None
            bias = np.asarray(node.bias, float).reshape(-1)
            if _meta(node).get("nspec_bias") == 0 and not np.any(bias):
                bias = None
            last = imp.add(entry, w, bias)
            out = [conv_pads(shape[1 + d], k[d], s[d], padding)[0] for d in range(nd)]
            shape, factor = (int(w.shape[0]), *out), 1.0
        elif isinstance(node, (nir.AvgPool2d, nir.SumPool2d)):
            k = [int(x) for x in np.broadcast_to(np.asarray(node.kernel_size), (2,))]
            s = [int(x) for x in np.broadcast_to(np.asarray(node.stride), (2,))]
            if np.any(np.asarray(node.padding) != 0) or len(shape) != 3:
                raise problem("NS462", f"node '{name}' of '{path}' pads, or pools what is not an image; "
                              "nspec's avg_pool2d pools (C, H, W) images without padding")
            imp.add({"type": "avg_pool2d", "pool": k[0] if k[0] == k[1] else k,
                     "strides": s[0] if s[0] == s[1] else s})
            if isinstance(node, nir.SumPool2d):
                factor *= k[0] * k[1]
            shape, last = (shape[0], (shape[1] - k[0]) // s[0] + 1, (shape[2] - k[1]) // s[1] + 1), None
        elif isinstance(node, nir.Flatten):
            imp.add({"type": "flatten"})
            shape, last = (math.prod(shape),), None
        elif isinstance(node, nir.Scale):
            k = _uniform(node.scale, "scale factors", name, path)
            after_neuron = prev is not None and type(prev).__name__ in NEURON_NODES
            # right after a neuron of scale s, Scale(1 / s) is nspec's own output convention: y = spikes / s
            factor = 1.0 if after_neuron and math.isclose(k * factor, 1.0, rel_tol=1e-12) else factor * k
        elif kind in NEURON_NODES:
            if last is None or imp.layers[last].get("neuron", 0) is not None:
                raise problem("NS462", f"node '{name}' of '{path}' ({kind}) does not follow a layer with weights; "
                              "nspec puts a layer's neurons right after its weights")
            neuron, s = _neuron(node, name, path, warnings)
            neurons.append((last, neuron))
            scales.append(s)
            imp.layers[last]["neuron"] = neuron
            factor, last = s, None
        else:
            raise problem("NS461", f"node '{name}' of '{path}' is a {kind}, which nspec does not import into a "
                          "layer stack", "supported: Affine, Linear, Conv1d, Conv2d, AvgPool2d, SumPool2d, Flatten, "
                          "Scale, IF, LIF (a layer stack has no synapses: LI, CubaLIF and Delay have no place in it)")
        prev = node
    if factor != 1.0:
        raise problem("NS462", f"'{path}' ends in a spiking layer or a scale; an nspec stack ends with a "
                      "layer's output", "end the graph with an Affine or Linear readout")
    if len(set(scales)) > 1:
        raise problem("NS462", f"the spiking layers of '{path}' have different scales r / v_threshold "
                      f"({', '.join(f'{x:g}' for x in sorted(set(scales)))}); an nspec stack has one "
                      "scale_firing_rates")
    if not imp.layers:
        raise problem("NS463", f"'{path}' has no layers")
    if neurons:
        common = Counter(repr(n) for _, n in neurons).most_common(1)[0][0]
        imp.neuron = next(n for _, n in neurons if repr(n) == common)
        for i, n in neurons:
            if repr(n) == common:
                del imp.layers[i]["neuron"]
        imp.scale_firing_rates = scales[0]
    imp.warnings = warnings
    return imp


def _neuron(node, name: str, path: str, warnings: list) -> tuple[dict, float]:
    """(the spec's neuron, its scale s) for an IF or LIF node."""
    kind = type(node).__name__
    meta = _meta(node)
    vth = _uniform(node.v_threshold, "thresholds", name, path)
    r = _uniform(node.r, "resistances r", name, path)
    if vth <= 0 or r <= 0 or np.any(np.asarray(node.v_reset) != 0):
        raise problem("NS462", f"node '{name}' of '{path}' ({kind}) has threshold {vth:g}, r {r:g} and a reset "
                      "other than 0; nspec's neurons need positive ones and reset to 0")
    if kind == "LIF" and np.any(np.asarray(node.v_leak) != 0):
        raise problem("NS462", f"node '{name}' of '{path}' leaks toward v_leak != 0; nspec's lif leaks toward 0",
                      "fold v_leak into the bias of the layer before it")
    s = r / vth
    if "nspec_neuron" in meta:
        neuron = {"type": str(meta["nspec_neuron"])}
        neuron.update({k[len("nspec_"):]: float(v) if math.isfinite(float(v)) else None for k, v in meta.items()
                       if k.startswith("nspec_") and k not in ("nspec_neuron", "nspec_stack", "nspec_layer",
                                                               "nspec_scale", "nspec_bias", "nspec_ensemble")})
        return neuron, float(meta.get("nspec_scale", s))
    if kind == "IF":
        warnings.append(Diagnostic("NS466", f"IF node '{name}' becomes loihi_spiking_relu neurons: reset to 0 as "
                                   "NIR's IF, but the voltage held at 0 or above", severity=Severity.WARNING))
        return {"type": "loihi_spiking_relu"}, s
    tau = _uniform(node.tau, "time constants", name, path)
    warnings.append(Diagnostic("NS466", f"LIF node '{name}' becomes lif neurons with tau_ref 0 (NIR has no "
                               "refractory period) and no voltage floor, integrated exactly over each step", severity=Severity.WARNING))
    return {"type": "lif", "tau_rc": tau, "tau_ref": 0.0, "min_voltage": None}, s  # NIR's LIF has no floor
