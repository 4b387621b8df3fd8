"""ONNX import: a feed-forward chain of Conv, Gemm / MatMul (+ Add), Relu, AveragePool, Flatten / Reshape.

ONNX tensors are channels-first (N, C, H, W), as PyTorch's; the stack is written
with ``layout: channels_first``, so the weights file holds the kernels as ONNX
and PyTorch do (Conv: (out, in, kh, kw); a dense layer: (out, in)), and the
dense layer after a Flatten reads its rows in the (C, H, W) order of ONNX's
flatten (nspec permutes them, see nspec/kinds/layers/flatten.py). The stack's
input is the model's input without the batch axis, channels-last: an
(N, C, H, W) model takes an (H, W, C) image, x_nspec = x_onnx[0].transpose(1, 2, 0).

Mapping, node by node (anything else is NS461 naming the node):

==============  =====================================================================
Conv            conv2d (4-D weight) or conv1d (3-D); group 1, dilation 1; pads all 0
                (``valid``) or TensorFlow's ``same`` rule (``auto_pad: SAME_UPPER``)
Gemm            dense: weight alpha B (transB: 1) or alpha B^T, bias beta C; transA 0
MatMul          dense without bias, the weight B^T (B an initializer, (in, out))
Add             the bias of the Conv / Gemm / MatMul right before it (an initializer)
Relu            the neuron of the weighted layer right before it; a weighted layer
                without one is linear (``neuron: null``)
AveragePool     avg_pool2d: no padding, ceil_mode 0
Flatten         flatten (axis 1); Reshape to (N, -1) likewise
Identity        nothing (Dropout too, as at inference)
==============  =====================================================================

The file is parsed as protobuf from bytes read under a size cap; tensors stored
outside it (external data, as ``torch.onnx.export`` writes for its weights) are
read only from a plain file name in the model's own folder, within that file's
bounds, and each initializer's declared size is checked against the bytes it
holds before it is converted.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import files
from ..ir.layers import conv_pads
from . import MAX_MODEL_BYTES, MAX_TENSOR_VALUES, need, problem
from . import fields as F
from .reading import Holding, model_bytes
from .stack import ImportedStack

_FLOAT_TYPES = {1: np.float32, 11: np.float64, 10: np.float16}  # TensorProto FLOAT, DOUBLE, FLOAT16


def read_model(path: str, holding: Holding | None = None):
    """The parsed ModelProto of an .onnx file (NS460 for a file that is not one); its bytes held in ``holding``."""
    onnx = need("onnx")
    data = model_bytes(path)
    if holding is not None:
        holding.hold(2 * len(data), f"the model file '{path}' as read and parsed")
    model = onnx.ModelProto()
    try:
        model.ParseFromString(data)
    except Exception:  # noqa: BLE001 - protobuf's DecodeError and friends: the file is not ONNX
        raise problem("NS460", f"'{path}' is not an ONNX model (it does not parse as one)") from None
    if not model.graph.node:
        raise problem("NS460", f"'{path}' holds no ONNX graph nodes")
    return model


class ExternalData:
    """The bytes of tensors an ONNX model keeps in files beside it (``torch.onnx.export`` does for large
    models): a location must be a plain file name in the model's folder, read under the size cap."""

    def __init__(self, path: str, holding: Holding | None = None):
        self.path, self.folder, self.files, self.holding = path, Path(path).resolve().parent, {}, holding

    def read(self, t) -> bytes:
        info = {e.key: e.value for e in t.external_data}
        where = info.get("location", "")
        if not where or Path(where).is_absolute() or ".." in Path(where).parts or "\\" in where:
            raise problem("NS460", f"tensor '{t.name}' in '{self.path}' is stored in '{where}'; nspec reads "
                          "external data only from a file beside the model")
        if where not in self.files:
            try:
                at = files.resolve(where, self.folder, self.folder)
                if self.holding is not None:  # the outside file as read, once; each tensor in it is declared
                    self.holding.hold(min(at.stat().st_size, MAX_MODEL_BYTES) if at.is_file() else 0,
                                      f"external data '{where}'")
                self.files[where] = files.read_bytes(at, MAX_MODEL_BYTES)
            except files.FileProblem as e:
                raise problem(e.code or "NS460", f"tensor '{t.name}' of '{self.path}': {e.message}", *e.notes) \
                    from None
        data = self.files[where]
        try:
            offset = int(info.get("offset", 0))
            length = int(info["length"]) if "length" in info else len(data) - offset
        except ValueError:
            raise problem("NS460", f"tensor '{t.name}' in '{self.path}' has a malformed external data entry") \
                from None
        if offset < 0 or length < 0 or offset + length > len(data):
            raise problem("NS460", f"tensor '{t.name}' in '{self.path}' lies past the end of '{where}'")
        return data[offset:offset + length]


def tensor(t, path: str, external: ExternalData | None = None) -> np.ndarray:
    """An initializer (TensorProto) as float64, its declared size checked against what it holds."""
    name = t.name or "?"
    if t.data_type not in _FLOAT_TYPES:
        raise problem("NS460", f"tensor '{name}' in '{path}' has ONNX data type {t.data_type}; weights must be "
                      "float16, float32 or float64")
    dims = tuple(int(d) for d in t.dims)
    if any(d < 0 for d in dims) or math.prod(dims) > MAX_TENSOR_VALUES:
        raise problem("NS460", f"tensor '{name}' in '{path}' declares shape {list(dims)}, over the limit of "
                      f"{MAX_TENSOR_VALUES} values or negative")
    dtype = np.dtype(_FLOAT_TYPES[t.data_type])
    n = math.prod(dims)
    raw = t.raw_data
    if t.data_location == 1:  # EXTERNAL
        if external is None:
            raise problem("NS460", f"tensor '{name}' in '{path}' is stored in another file")
        raw = external.read(t)
    if raw:
        if len(raw) != n * dtype.itemsize:
            raise problem("NS460", f"tensor '{name}' in '{path}' holds {len(raw)} bytes for shape {list(dims)}")
        a = np.frombuffer(raw, dtype=dtype.newbyteorder("<"))
    else:
        values = t.double_data if t.data_type == 11 else t.float_data if t.data_type == 1 else t.int32_data
        if len(values) != n:
            raise problem("NS460", f"tensor '{name}' in '{path}' holds {len(values)} values for shape {list(dims)}")
        a = np.asarray(values, dtype=np.float64 if t.data_type != 10 else np.uint16)
        if t.data_type == 10:
            a = a.astype(np.uint16).view(np.float16)
    a = a.astype(np.float64).reshape(dims)
    if not np.all(np.isfinite(a)):
        raise problem("NS460", f"tensor '{name}' in '{path}' holds NaN or inf")
    return a


def _attrs(node) -> dict:
    onnx = need("onnx")
    try:
        return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
    except Exception:  # noqa: BLE001 - onnx's errors for an attribute of no known type
        raise problem("NS460", f"node '{node.name}' ({node.op_type}) has an attribute of no ONNX type") from None


def _label(node, i: int) -> str:
    return f"'{node.name}' ({node.op_type})" if node.name else f"node {i} ({node.op_type})"


def _pair(v) -> int | list[int]:
    v = [int(x) for x in v]
    return v[0] if len(set(v)) == 1 else v


def declare(holding: Holding, g, inits: dict) -> None:
    """Every tensor the nodes take (initializers, once a reference, and Constant values), by declared size,
    before any is read: an initializer no node takes is neither counted nor read."""
    for node in g.node:
        taken = [inits[name] for name in node.input if name in inits]
        if node.op_type == "Constant":
            taken += [a.t for a in node.attribute if a.name == "value" and a.HasField("t")]
        for t in taken:
            dims = [int(d) for d in t.dims]
            n = math.prod(dims) if all(d >= 0 for d in dims) else -1
            itemsize = np.dtype(_FLOAT_TYPES.get(t.data_type, np.float64)).itemsize
            holding.declare(n, itemsize, f"tensor '{t.name or '?'}'" + (" (stored outside the model)"
                                                                          if t.data_location == 1 else ""))


def import_onnx(path: str, max_memory: int | str | None = None) -> ImportedStack:
    """The layer stack of an ONNX model (see the module docstring)."""
    holding = Holding(path, max_memory)
    model = read_model(path, holding)
    g = model.graph
    inits = {t.name: t for t in g.initializer}
    declare(holding, g, inits)
    consts: dict[str, np.ndarray] = {}
    graph_inputs = [i for i in g.input if i.name not in inits]
    if len(graph_inputs) != 1 or len(g.output) != 1:
        raise problem("NS463", f"'{path}' has {len(graph_inputs)} inputs and {len(g.output)} outputs; "
                      "a layer stack has one of each")
    dims = [d.dim_value if d.HasField("dim_value") else None
            for d in graph_inputs[0].type.tensor_type.shape.dim]
    shape = tuple(dims[1:])  # without the batch axis: (C, H, W), (C, L) or (F,)
    if not 1 <= len(shape) <= 3 or any(d is None or not 1 <= d <= F.MAX_SIZE for d in shape) \
            or math.prod(shape) > MAX_TENSOR_VALUES:
        raise problem("NS463", f"input '{graph_inputs[0].name}' of '{path}' has shape {dims}; nspec needs "
                      "(N, C, H, W), (N, C, L) or (N, F) with fixed sizes after the batch axis",
                      "export with a fixed example input (torch.onnx.export(model, (x,), ...))")
    imp = ImportedStack(source=str(path), input_shape=(*shape[1:], shape[0]) if len(shape) > 1 else shape,
                        layout="channels_first")
    current = graph_inputs[0].name
    last_weighted: int | None = None  # the stack index of the weighted layer whose output is `current`

    external = ExternalData(path, holding)

    def const(name: str, node, i):
        if name in inits:
            t = inits[name]
            return tensor(t, path, external) if t.data_type in _FLOAT_TYPES else _int_tensor(t, path)
        if name in consts:
            return consts[name]
        raise problem("NS463", f"{_label(node, i)} in '{path}' takes '{name}', which is neither the previous "
                      "layer's output nor a constant", "nspec imports a single chain of layers")

    for i, node in enumerate(g.node):
        op, a = node.op_type, _attrs(node)
        if op == "Constant":
            if not isinstance(a.get("value"), need("onnx").TensorProto) or len(node.output) < 1:
                raise problem("NS461", f"{_label(node, i)} in '{path}': only tensor constants are supported")
            consts[node.output[0]] = tensor(a["value"], path) if a["value"].data_type in _FLOAT_TYPES \
                else _int_tensor(a["value"], path)
            continue
        if not node.input or node.input[0] != current or len(node.output) < 1:
            raise problem("NS463", f"{_label(node, i)} in '{path}' does not take the previous layer's output "
                          f"'{current}' as its first input", "nspec imports a single chain of layers")
        weighted_here = None
        if op == "Conv":
            _inputs(node, i, path, 2)
            weighted_here = _conv(imp, node, i, a, const(node.input[1], node, i),
                                  const(node.input[2], node, i) if len(node.input) > 2 and node.input[2] else None,
                                  shape, path)
            shape = _conv_out(imp, weighted_here, shape)
        elif op == "Gemm":
            at = f"{_label(node, i)} in '{path}'"
            if F.flag(a.get("transA", 0), at, "transA"):
                raise problem("NS462", f"{_label(node, i)} in '{path}' has transA 1; nspec's dense layer takes x W")
            _inputs(node, i, path, 2)
            b = const(node.input[1], node, i) * F.real(a.get("alpha", 1.0), at, "alpha")
            w = b if F.flag(a.get("transB", 0), at, "transB") else b.T
            c = (const(node.input[2], node, i) * F.real(a.get("beta", 1.0), at, "beta")) \
                if len(node.input) > 2 and node.input[2] else None
            weighted_here = _dense(imp, node, i, w, c, shape, path)
            shape = (w.shape[0],)
        elif op == "MatMul":
            _inputs(node, i, path, 2)
            weighted_here = _dense(imp, node, i, const(node.input[1], node, i).T, None, shape, path)
            shape = (imp.layers[weighted_here]["units"],)
        elif op == "Add":
            _inputs(node, i, path, 2)
            b = const(node.input[1], node, i)
            if last_weighted is None or f"layer{last_weighted}.bias" in imp.weights:
                raise problem("NS461", f"{_label(node, i)} in '{path}' adds to something other than a layer "
                              "without bias; nspec takes an Add only as the bias of the layer before it")
            units = imp.weights[f"layer{last_weighted}.kernel"].shape[0]
            if b.size != units:
                raise problem("NS462", f"{_label(node, i)} in '{path}' adds {b.size} values to {units} outputs; "
                              "a bias has one value per output")
            imp.weights[f"layer{last_weighted}.bias"] = b.reshape(-1)
            weighted_here = last_weighted
        elif op == "Relu":
            if last_weighted is None or "neuron" not in imp.layers[last_weighted]:
                raise problem("NS461", f"{_label(node, i)} in '{path}' follows no Conv, Gemm or MatMul; nspec "
                              "puts a neuron only after a layer with weights")
            del imp.layers[last_weighted]["neuron"]  # the stack's neuron
        elif op == "AveragePool":
            k, s = _pool(node, i, a, shape, path)
            imp.add({"type": "avg_pool2d", "pool": _pair(k), "strides": _pair(s)})
            shape = (shape[0], (shape[1] - k[0]) // s[0] + 1, (shape[2] - k[1]) // s[1] + 1)
        elif op in ("Flatten", "Reshape"):
            if op == "Flatten" and F.whole(a.get("axis", 1), f"{_label(node, i)} in '{path}'", "axis", -8, 8) != 1:
                raise problem("NS462", f"{_label(node, i)} in '{path}' flattens from axis {a['axis']}; "
                              "nspec flattens everything after the batch axis (axis 1)")
            if op == "Reshape":
                _inputs(node, i, path, 2)
                target = [int(v) for v in const(node.input[1], node, i).reshape(-1)]
                if len(target) != 2 or target[1] not in (-1, math.prod(shape)):
                    raise problem("NS462", f"{_label(node, i)} in '{path}' reshapes to {target}; nspec takes a "
                                  "Reshape only as a flatten, to (N, -1)")
            imp.add({"type": "flatten"})
            shape = (math.prod(shape),)
        elif op in ("Identity", "Dropout"):
            pass
        else:
            raise problem("NS461", f"{_label(node, i)} in '{path}' is an operation nspec does not import",
                          "supported: Conv, Gemm, MatMul, Add (a bias), Relu, AveragePool, Flatten, Reshape, "
                          "Identity, Dropout")
        if op not in ("Identity", "Dropout"):
            last_weighted = weighted_here  # None after a Relu, a pool or a flatten: an Add there is no bias
        current = node.output[0]
    if current != g.output[0].name:
        raise problem("NS463", f"the output '{g.output[0].name}' of '{path}' is not the end of its chain of layers")
    if not imp.layers:
        raise problem("NS463", f"'{path}' has no layers nspec imports")
    return imp


_INT_TYPES = {6: np.int32, 7: np.int64}  # TensorProto INT32, INT64


def _int_tensor(t, path: str) -> np.ndarray:
    """An integer constant (a Reshape's shape); any other type is NS460."""
    onnx = need("onnx")
    dims = [int(d) for d in t.dims]
    if t.data_type not in _INT_TYPES:
        raise problem("NS460", f"tensor '{t.name}' in '{path}' has ONNX data type {t.data_type}; weights must be "
                      "float16, float32 or float64, shapes int32 or int64")
    if any(d < 0 for d in dims) or math.prod(dims) > 16:
        raise problem("NS460", f"constant '{t.name}' in '{path}' declares shape {dims}: not a shape")
    try:
        return onnx.numpy_helper.to_array(t).astype(np.int64)
    except (ValueError, TypeError):  # its values do not fill its shape
        raise problem("NS460", f"constant '{t.name}' in '{path}' does not hold {math.prod(dims)} integers") from None


def _inputs(node, i: int, path: str, n: int) -> None:
    if len(node.input) < n or not node.input[1]:
        raise problem("NS462", f"{_label(node, i)} in '{path}' has {len(node.input)} inputs; it takes its weight "
                      "as input 2")


def _pool(node, i: int, a: dict, shape: tuple, path: str) -> tuple[list[int], list[int]]:
    """(kernel, strides) of an AveragePool, every attribute checked (NS462)."""
    at = f"{_label(node, i)} in '{path}'"
    if len(shape) != 3:
        raise problem("NS462", f"{at}: nspec pools 2-D images only")
    pads = F.wholes(a.get("pads", [0] * 4), at, "pads", 4, 0)
    auto = a.get("auto_pad", b"NOTSET")
    if any(pads) or F.flag(a.get("ceil_mode", 0), at, "ceil_mode") or auto not in (b"NOTSET", b"VALID"):
        raise problem("NS462", f"{at} pads its input or rounds up; nspec's avg_pool2d is valid (no padding, "
                      "ceil_mode 0)")
    if "kernel_shape" not in a:
        raise F.bad(at, "kernel_shape", None, "2 integers (the pool's height and width)")
    k = F.wholes(a["kernel_shape"], at, "kernel_shape", 2)
    s = F.wholes(a.get("strides", k), at, "strides", 2)
    if k[0] > shape[1] or k[1] > shape[2]:
        raise problem("NS462", f"{at} pools {k} windows of a {list(shape[1:])} image")
    return k, s


def _conv(imp: ImportedStack, node, i: int, a: dict, w: np.ndarray, b, shape: tuple, path: str) -> int:
    label = _label(node, i)
    nd = w.ndim - 2
    if nd not in (1, 2) or len(shape) != nd + 1:
        raise problem("NS462", f"{label} in '{path}' is a {nd}-D convolution of a {len(shape) - 1}-D input; nspec "
                      "has conv1d and conv2d")
    if w.shape[1] != shape[0]:
        raise problem("NS462", f"{label} in '{path}' takes {w.shape[1]} channels, its input has {shape[0]}")
    at = f"{label} in '{path}'"
    if F.whole(a.get("group", 1), at, "group") != 1 or any(
            d != 1 for d in F.wholes(a.get("dilations", [1] * nd), at, "dilations", nd)):
        raise problem("NS462", f"{label} in '{path}' is grouped or dilated; nspec's convolutions are neither")
    k = list(w.shape[2:])
    if "kernel_shape" in a and F.wholes(a["kernel_shape"], at, "kernel_shape", nd) != k:
        raise problem("NS462", f"{at} has kernel_shape {a['kernel_shape']} and a weight of kernel {k}")
    if any(kk > n for kk, n in zip(k, shape[1:])) or min(k, default=1) < 1:
        raise problem("NS462", f"{at} has a {k} kernel for an input of {list(shape[1:])}")
    strides = F.wholes(a.get("strides", [1] * nd), at, "strides", nd)
    pads = F.wholes(a.get("pads", [0] * 2 * nd), at, "pads", 2 * nd, 0)
    auto = a.get("auto_pad", b"NOTSET")
    auto = auto.decode() if isinstance(auto, bytes) else auto
    same = [conv_pads(shape[1 + d], k[d], strides[d], "same") for d in range(nd)]
    same_pads = [s[1] for s in same] + [s[2] for s in same]  # ONNX: all begins, then all ends
    if auto == "SAME_UPPER" or (auto == "NOTSET" and pads == same_pads and any(pads)):
        padding = "same"
    elif auto in ("VALID", "NOTSET") and not any(pads):
        padding = "valid"
    else:
        raise problem("NS462", f"{label} in '{path}' pads {pads} ({auto}); nspec pads none (valid) or as "
                      f"TensorFlow's same rule ({same_pads} here)")
    entry = {"type": "conv2d" if nd == 2 else "conv1d", "filters": int(w.shape[0]),
             "kernel": _pair(k) if nd == 2 else k[0]}
    if any(s != 1 for s in strides):
        entry["strides"] = _pair(strides) if nd == 2 else strides[0]
    if padding == "same":
        entry["padding"] = "same"
    entry["neuron"] = None  # linear until a Relu follows
    return imp.add(entry, w, b)


def _conv_out(imp: ImportedStack, idx: int, shape: tuple) -> tuple:
    from ..kinds.layers.base import pair

    e = imp.layers[idx]
    if e["type"] == "conv1d":
        out = conv_pads(shape[1], e["kernel"], e.get("strides", 1), e.get("padding", "valid"))[0]
        return (e["filters"], out)
    (kh, kw), (sh, sw) = pair(e["kernel"]), pair(e.get("strides", 1))
    pad = e.get("padding", "valid")
    return (e["filters"], conv_pads(shape[1], kh, sh, pad)[0], conv_pads(shape[2], kw, sw, pad)[0])


def _dense(imp: ImportedStack, node, i: int, w: np.ndarray, b, shape: tuple, path: str) -> int:
    """A dense layer with weight ``w`` (out, in); a flatten goes before it when its input is not flat."""
    if w.ndim != 2:
        raise problem("NS462", f"{_label(node, i)} in '{path}' multiplies by a {w.ndim}-D tensor; a dense layer's "
                      "weight is 2-D")
    if len(shape) != 1:
        raise problem("NS462", f"{_label(node, i)} in '{path}' multiplies an unflattened input of shape "
                      f"{list(shape)}", "flatten before it")
    if w.shape[1] != shape[0]:
        raise problem("NS462", f"{_label(node, i)} in '{path}' takes {w.shape[1]} inputs, the layer before "
                      f"gives {shape[0]}")
    return imp.add({"type": "dense", "units": int(w.shape[0]), "neuron": None}, w, b)

