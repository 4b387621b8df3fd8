"""Model-file generators for fuzzing ``nspec import``: ONNX, Keras ``.keras`` and NIR files, valid or broken at one field.

The same drivers as the spec fuzzer (tests/fuzzing.py: a ``Draw``, the ``Sandbox``, the
``Pool`` of capped workers). :func:`gen_model` builds a small valid feed-forward model of
one of the three formats (dense and convolutional chains, biases, pools, flatten,
ReLU / IF / LIF neurons) and with probability ``broken_share`` breaks it at one place:

- a field: an attribute or config value of the wrong type or range (0, -1, 2**62,
  NaN, inf, 1e300, strings, lists of the wrong length), or removed;
- an array: its declared shape, its type (strings, booleans), its bytes (cut), NaN
  values, storage outside the file (ONNX external data at hostile paths: ``../``,
  absolute, the sentinel's secret, a FIFO, a symlink; HDF5 external links);
- the graph: a broken chain, an unknown operation, a bad input shape;
- the size: the same outside bytes referenced by many ONNX tensors, compressed
  HDF5 datasets of hundreds of MiB in a file of kilobytes, huge datasets in a
  Keras layer the model never calls (what the memory budget must refuse before
  reading);
- the bytes: the file cut short or a run of bytes overwritten.

:func:`run_import` imports a case as ``nspec import FILE -o spec.yaml`` does, then
validates, compiles and runs the spec it wrote for 5 steps; it classifies as the spec
fuzzer does (ok, rejected, traceback, escape, disclosure, ...), with
``refused-valid`` for a valid file that did not import and ``unlocated`` for a
diagnostic that points at a file that does not exist.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import fuzzing
from fuzzing import SECRET, Draw, Outcome, _guard, _paths

KINDS = ("onnx", "keras", "nir")
HOSTILE = (0, -1, 2 ** 62, 10 ** 6, 1.5, float("nan"), float("inf"), 1e300, "abc", "", None, True, [], [0, 0],
           [1] * 9, [2 ** 40, 1], [-3, 2], {"a": 1})
PATHS = ("../secret.env", "@SENTINEL@/secret.env", "/etc/passwd", "@SENTINEL@/fifo", "link.npy", "missing.bin",
         "sub/../../x", "", "w.bin\x00x")
BOMB_VALUES = 48 * 2 ** 20  # one array's declared values in a size attack (under the 64 Mi per-array limit)


@dataclass
class ModelCase:
    kind: str
    files: dict[str, bytes]  # name (in the case folder) -> bytes; the first is the model
    what: str
    valid: bool = True
    meta: dict = field(default_factory=dict)

    @property
    def model(self) -> str:
        return next(iter(self.files))


def _weights(d: Draw, shape: tuple) -> np.ndarray:
    r = np.random.default_rng(d.integers(0, 2 ** 31))
    return (r.standard_normal(shape) * 0.3).astype(np.float32)


def _plan(d: Draw) -> tuple[list, tuple]:
    """A chain as (layer, params) and its input shape channels-first: dense layers, or convs, pools and a readout."""
    if d.coin(0.5):
        f = d.integers(1, 6)
        layers, width = [], f
        for _ in range(d.integers(1, 3)):
            units = d.integers(1, 5)
            layers.append(("dense", {"units": units, "in": width, "relu": d.coin(0.7), "bias": d.coin(0.7)}))
            width = units
        return layers, (f,)
    c, h = d.integers(1, 2), d.integers(4, 7)
    filters, k, s = d.integers(1, 3), d.integers(1, 3), d.integers(1, 2)
    out = (h - k) // s + 1
    layers = [("conv", {"filters": filters, "kernel": k, "stride": s, "in": c, "relu": True, "bias": d.coin(0.7)})]
    if out >= 2 and d.coin(0.5):
        layers.append(("pool", {"pool": 2}))
        out = (out - 2) // 2 + 1
    layers += [("flatten", {}), ("dense", {"units": d.integers(1, 3), "in": filters * out * out, "relu": False,
                                           "bias": True})]
    return layers, (c, h, h)


# --------------------------------------------------------------------------- ONNX


def onnx_model(d: Draw):
    from onnx import TensorProto, helper, numpy_helper

    layers, shape = _plan(d)
    nodes, inits, cur = [], [], "x"
    for i, (kind, p) in enumerate(layers):
        out = f"h{i}"
        if kind == "dense":
            w = _weights(d, (p["units"], p["in"]))
            inits.append(numpy_helper.from_array(w, f"w{i}"))
            ins = [cur, f"w{i}"] + ([f"b{i}"] if p["bias"] else [])
            if p["bias"]:
                inits.append(numpy_helper.from_array(_weights(d, (p["units"],)), f"b{i}"))
            nodes.append(helper.make_node("Gemm", ins, [out], name=f"fc{i}", transB=1))
        elif kind == "conv":
            w = _weights(d, (p["filters"], p["in"], p["kernel"], p["kernel"]))
            inits.append(numpy_helper.from_array(w, f"w{i}"))
            ins = [cur, f"w{i}"] + ([f"b{i}"] if p["bias"] else [])
            if p["bias"]:
                inits.append(numpy_helper.from_array(_weights(d, (p["filters"],)), f"b{i}"))
            nodes.append(helper.make_node("Conv", ins, [out], name=f"conv{i}", kernel_shape=[p["kernel"]] * 2,
                                          strides=[p["stride"]] * 2, pads=[0, 0, 0, 0]))
        elif kind == "pool":
            nodes.append(helper.make_node("AveragePool", [cur], [out], name=f"pool{i}", kernel_shape=[2, 2],
                                          strides=[2, 2]))
        else:
            nodes.append(helper.make_node("Flatten", [cur], [out], name=f"flat{i}", axis=1))
        cur = out
        if p.get("relu"):
            nodes.append(helper.make_node("Relu", [cur], [f"r{i}"], name=f"relu{i}"))
            cur = f"r{i}"
    graph = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, *shape])],
                              [helper.make_tensor_value_info(cur, TensorProto.FLOAT, None)], inits)
    return helper.make_model(graph)


def _set_attr(node, name: str, value) -> None:
    from onnx import helper

    keep = [a for a in node.attribute if a.name != name]
    del node.attribute[:]
    node.attribute.extend(keep)
    if value is not _MISSING:
        if isinstance(value, dict) or value is None or (isinstance(value, list) and any(
                isinstance(v, (str, bool)) for v in value)):
            value = str(value)
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 2 ** 63:
            value = float(value)
        node.attribute.append(helper.make_attribute(name, value) if value != [] else
                              helper.make_attribute(name, [], attr_type=7))


_MISSING = object()


def break_onnx(d: Draw, m, files: dict) -> str:
    g = m.graph
    how = d.choice(["attr", "attr", "attr", "init", "init", "external", "graph", "shared"])
    if how == "attr":
        node = d.choice(list(g.node))
        names = [a.name for a in node.attribute] + ["kernel_shape", "strides", "pads", "group", "axis", "alpha",
                                                    "transA", "dilations", "auto_pad", "ceil_mode"]
        name = d.choice(names)
        value = _MISSING if d.coin(0.25) else d.choice(HOSTILE)
        _set_attr(node, name, value)
        return f"{node.op_type}.{name} = {'missing' if value is _MISSING else repr(value)}"
    if how == "init" and g.initializer:
        t = d.choice(list(g.initializer))
        what = d.choice(["dims", "dtype", "cut", "nan", "strings"])
        if what == "dims":
            t.dims[:] = d.choice([[2 ** 40, 4], [-1, 3], [], [0], list(t.dims)[::-1] + [1], [3, 2 ** 31]])
        elif what == "dtype":
            t.data_type = d.choice([7, 8, 9, 6, 99, 0, 16])
        elif what == "cut":
            t.raw_data = t.raw_data[: len(t.raw_data) // 2]
        elif what == "nan":
            a = np.frombuffer(t.raw_data, np.float32).copy()
            a[d.integers(0, max(len(a) - 1, 0))] = d.choice([np.nan, np.inf])
            t.raw_data = a.tobytes()
        else:
            t.data_type, t.raw_data = 8, b""
            t.string_data[:] = [b"w"] * max(1, math.prod(t.dims))
        return f"initializer {t.name}: {what}"
    if how == "external" and g.initializer:
        t = d.choice(list(g.initializer))
        files["w.bin"] = t.raw_data
        t.ClearField("raw_data")
        t.data_location = 1
        where = d.choice(PATHS + ("w.bin",) * 3)
        t.external_data.add(key="location", value=where)
        if d.coin(0.5):
            t.external_data.add(key=d.choice(["offset", "length"]), value=str(d.choice([-1, 2 ** 62, "x", 10 ** 9, 3])))
        return f"initializer {t.name} external at {where!r}"
    if how == "shared" and g.initializer:  # the size attack: one outside region for many tensors
        files["w.bin"] = b"\x00" * 4096
        for i in range(d.integers(8, 40)):
            t = g.initializer.add(name=f"big{i}", data_type=1, dims=[BOMB_VALUES // 64, 64])
            t.data_location = 1
            t.external_data.add(key="location", value="w.bin")
            g.node[0].input.append(f"big{i}")
        return "many initializers referencing one outside region"
    what = d.choice(["op", "chain", "input", "output"])
    node = d.choice(list(g.node))
    if what == "op":
        node.op_type = d.choice(["Sigmoid", "Loop", "", "Conv", "Gemm", "\x00bad"])
    elif what == "chain":
        node.input[0] = d.choice(["nowhere", "x", ""])
    elif what == "input":
        dims = g.input[0].type.tensor_type.shape.dim
        dims[d.integers(0, len(dims) - 1)].dim_value = d.choice([0, -5, 2 ** 40, 10 ** 6])
    else:
        g.output[0].name = "elsewhere"
    return f"graph: {what}"


# --------------------------------------------------------------------------- Keras


def keras_model(d: Draw) -> tuple[dict, dict]:
    layers, shape = _plan(d)
    cl = shape[1:] + shape[:1]  # channels-last
    conf = [{"class_name": "InputLayer", "config": {"name": "input_layer", "batch_shape": [None, *cl]}}]
    arrays, seen = {}, {}
    for kind, p in layers:
        cls = {"dense": "Dense", "conv": "Conv2D", "pool": "AveragePooling2D", "flatten": "Flatten"}[kind]
        base = {"Dense": "dense", "Conv2D": "conv2d", "AveragePooling2D": "average_pooling2d",
                "Flatten": "flatten"}[cls]
        k = seen.get(base, 0)
        seen[base] = k + 1
        name = base if k == 0 else f"{base}_{k}"
        c = {"name": name, "data_format": "channels_last"}
        if kind == "dense":
            c.update(units=p["units"], activation="relu" if p["relu"] else "linear", use_bias=p["bias"])
            vars_ = {"0": _weights(d, (p["in"], p["units"]))}
        elif kind == "conv":
            c.update(filters=p["filters"], kernel_size=[p["kernel"]] * 2, strides=[p["stride"]] * 2,
                     padding="valid", activation="relu", use_bias=p["bias"], dilation_rate=[1, 1], groups=1)
            vars_ = {"0": _weights(d, (p["kernel"], p["kernel"], p["in"], p["filters"]))}
        elif kind == "pool":
            c.update(pool_size=[2, 2], strides=[2, 2], padding="valid")
            vars_ = None
        else:
            vars_ = None
        if vars_ is not None:
            if p["bias"]:
                vars_["1"] = _weights(d, (p.get("units") or p["filters"],))
            arrays[name] = vars_
        conf.append({"class_name": cls, "config": c})
    return {"class_name": "Sequential", "config": {"name": "seq", "layers": conf}}, arrays


def keras_bytes(config, arrays: dict, extra=None) -> bytes:
    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        f.create_group("layers")
        for name, vars_ in arrays.items():
            for k, a in vars_.items():
                f.create_dataset(f"layers/{name}/vars/{k}", data=a)
        if extra is not None:
            extra(f)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("config.json", config if isinstance(config, str) else json.dumps(config))
        z.writestr("model.weights.h5", buf.getvalue())
    return out.getvalue()


def _set_path(root, path, value) -> None:
    for p in path[:-1]:
        root = root[p]
    if value is _MISSING:
        del root[path[-1]]
    else:
        root[path[-1]] = value


def break_keras(d: Draw, config: dict, arrays: dict):
    """(config, arrays, extra writer, what) broken at one place."""
    how = d.choice(["field", "field", "field", "array", "unused", "link"])
    if how == "field":
        paths = [p for p in _paths(config) if p[:2] == ("config", "layers") and len(p) >= 4]
        path = d.choice(paths)
        value = _MISSING if d.coin(0.25) and isinstance(path[-1], str) else d.choice(HOSTILE)
        _set_path(config, path, value)
        return config, arrays, None, f"config {'.'.join(map(str, path))} = " + (
            "missing" if value is _MISSING else repr(value))
    if how == "array" and arrays:
        name = d.choice(sorted(arrays))
        var = d.choice(sorted(arrays[name]))
        arrays[name][var] = d.choice([np.array([b"w"] * 4), np.full(3, np.nan), np.zeros((7, 7, 7)),
                                      np.ones(2, bool), np.zeros(0)])
        return config, arrays, None, f"weights {name}/{var} replaced"
    if how == "link":
        return config, arrays, lambda f: f.__setitem__("layers/evil", __import__("h5py").ExternalLink(
            "@SENTINEL@/secret.env", "/")), "external link in the weights"

    def unused(f):  # a layer the model never calls, compressed: kilobytes on disk, GiB declared
        for i in range(6):
            f.create_dataset(f"layers/unused_{i}/vars/0", shape=(BOMB_VALUES // 1024, 1024), dtype="f8",
                             chunks=(1024, 1024), compression="gzip", fillvalue=0.0)
    return config, arrays, unused, "huge compressed datasets in layers the model does not call"


# --------------------------------------------------------------------------- NIR


def nir_graph(d: Draw):
    import nir

    layers, shape = _plan(d)
    nodes, edges, prev = {"input": nir.Input(input_type={"input": np.array(shape)})}, [], "input"
    neuron = d.choice(["IF", "LIF"])
    cur = shape
    for i, (kind, p) in enumerate(layers):
        name = f"{kind}{i}"
        if kind == "dense":
            w = _weights(d, (p["units"], p["in"]))
            nodes[name] = nir.Affine(weight=w, bias=_weights(d, (p["units"],))) if p["bias"] else nir.Linear(weight=w)
            cur = (p["units"],)
        elif kind == "conv":
            w = _weights(d, (p["filters"], p["in"], p["kernel"], p["kernel"]))
            out = (cur[1] - p["kernel"]) // p["stride"] + 1
            nodes[name] = nir.Conv2d(input_shape=cur[1:], weight=w, stride=p["stride"], padding=0, dilation=1,
                                     groups=1, bias=_weights(d, (p["filters"],)))
            cur = (p["filters"], out, out)
        elif kind == "pool":
            nodes[name] = nir.AvgPool2d(kernel_size=np.array([2, 2]), stride=np.array([2, 2]), padding=np.array([0, 0]))
            cur = (cur[0], (cur[1] - 2) // 2 + 1, (cur[2] - 2) // 2 + 1)
        else:
            nodes[name] = nir.Flatten(input_type={"input": np.array(cur)}, start_dim=0, end_dim=-1)
            cur = (int(np.prod(cur)),)
        edges.append((prev, name))
        prev = name
        if p.get("relu") and i < len(layers) - 1:  # a NIR chain nspec imports ends in a readout, not in spikes
            n = int(np.prod(cur))
            one = np.ones(cur) if len(cur) > 1 else np.ones(n)
            nodes[f"n{i}"] = nir.IF(r=one, v_threshold=one, v_reset=one * 0) if neuron == "IF" else nir.LIF(
                tau=one * 0.02, r=one, v_leak=one * 0, v_threshold=one, v_reset=one * 0)
            edges.append((prev, f"n{i}"))
            prev = f"n{i}"
            nodes[f"s{i}"] = nir.Scale(scale=np.ones(cur) if len(cur) > 1 else np.ones(n))
            edges.append((prev, f"s{i}"))
            prev = f"s{i}"
    nodes["output"] = nir.Output(output_type={"output": np.array(cur)})
    edges.append((prev, "output"))
    return nir.NIRGraph(nodes=nodes, edges=edges)


def nir_bytes(graph) -> bytes:
    import nir

    buf = io.BytesIO()
    nir.write(buf, graph)
    return buf.getvalue()


def break_nir(d: Draw, data: bytes) -> tuple[bytes, str]:
    import h5py

    buf = io.BytesIO(data)
    with h5py.File(buf, "r+") as f:
        names: list[str] = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        how = d.choice(["field", "field", "field", "missing", "meta", "bomb", "link"])
        if how == "bomb":
            for i in range(6):
                f.create_dataset(f"node/nodes/input/pad{i}", shape=(BOMB_VALUES // 1024, 1024), dtype="f8",
                                 chunks=(1024, 1024), compression="gzip", fillvalue=0.0)
            what = "huge compressed datasets"
        elif how == "link":
            f["node/nodes/evil"] = h5py.ExternalLink("@SENTINEL@/secret.env", "/")
            what = "external link"
        elif how == "meta":
            node = d.choice(sorted({n.split("/")[2] for n in names if n.startswith("node/nodes/")}))
            key = d.choice(["nspec_neuron", "nspec_tau_ref", "nspec_scale", "nspec_bias", "nspec_tau_rc"])
            f.create_dataset(f"node/nodes/{node}/metadata/{key}", data=d.choice(["abc", b"\xff", "nan", "1e999"]))
            f["node/metadata/nspec_dt"] = d.choice(["x", "nan", "-1"]) if "node/metadata/nspec_dt" not in f else 0
            what = f"metadata {node}.{key} not a number"
        else:
            name = d.choice([n for n in names if "/nodes/" in n and not n.endswith("/type")] or names)
            del f[name]
            if how == "field":
                f[name] = d.choice([np.array(b"abc"), np.zeros(0), np.full((2, 3), np.nan), np.array(0),
                                    np.array(-3), np.ones((9, 9, 9)), np.array(2 ** 62), np.array([0, 0])])
            what = f"{name} {how}"
    return buf.getvalue(), what


# --------------------------------------------------------------------------- cases


def _cut(d: Draw, data: bytes) -> tuple[bytes, str]:
    if d.coin(0.5):
        return data[: d.integers(0, max(len(data) - 1, 0))], "file cut short"
    at = d.integers(0, max(len(data) - 8, 0))
    return data[:at] + bytes(d.integers(0, 255) for _ in range(8)) + data[at + 8:], f"8 bytes overwritten at {at}"


def gen_model(d: Draw, broken_share: float = 0.7) -> ModelCase:
    kind = d.choice(KINDS)
    broken = d.coin(broken_share)
    files: dict[str, bytes] = {}
    what = "valid"
    if kind == "onnx":
        m = onnx_model(d)
        if broken and not d.coin(0.1):
            what = break_onnx(d, m, files)
        data = m.SerializeToString()
    elif kind == "keras":
        config, arrays = keras_model(d)
        extra = None
        if broken and not d.coin(0.1):
            config, arrays, extra, what = break_keras(d, config, arrays)
        data = keras_bytes(config, arrays, extra)
    else:
        data = nir_bytes(nir_graph(d))
        if broken and not d.coin(0.1):
            data, what = break_nir(d, data)
    if broken and what == "valid":
        data, what = _cut(d, data)
    return ModelCase(kind, {f"model.{kind}": data, **files}, f"{kind}: {what}", valid=not broken)


def _check(e, case_dir: Path) -> Outcome:
    from nspec.diagnostics import CODES, render_text

    codes = tuple(d.code for d in e.diagnostics)
    text = render_text(e.diagnostics, dict(e.sources))
    if SECRET in text or "root:x:0:0" in text:
        return Outcome("disclosure", text[:300], codes)
    bad = [c for c in codes if c not in CODES and not c.startswith("W")]
    if bad or not codes:
        return Outcome("traceback", f"unregistered codes {bad}" if bad else "NSpecError without diagnostics", codes)
    ghosts = [d for d in e.diagnostics if d.loc is not None and d.loc.file and not os.path.exists(d.loc.file)]
    if ghosts:  # a line of a file that was never written
        return Outcome("unlocated", f"{ghosts[0].code} at {ghosts[0].loc.file}:{ghosts[0].loc.line}", codes)
    return Outcome("rejected", "", codes)


def run_import(case: ModelCase, box, max_memory: str = "1G") -> Outcome:
    """``nspec import MODEL -o spec.yaml`` in the case folder, then validate, compile and run 5 steps on cpu."""
    import nspec
    from nspec.commands.interchange import read_stack
    from nspec.diagnostics import NSpecError
    from nspec.interchange.stack import write_spec

    box.fresh("")
    (box.case / "spec.yaml").unlink()  # the import writes it
    sentinel = str(box.sentinel)
    for name, data in case.files.items():
        (box.case / name).write_bytes(data.replace(b"@SENTINEL@", sentinel.encode()))
    model = box.case / case.model

    def go() -> Outcome:
        try:
            imp = read_stack(str(model), max_memory)
            spec, _ = write_spec(imp, str(box.case / "spec.yaml"), "net", {"type": "relu"}, 1.0)
            sim = nspec.compile(nspec.load(spec), "cpu").simulator()
            for _ in range(5):
                sim.step({"x": np.zeros(imp.input_shape)})
            if not all(np.all(np.isfinite(sim.data[k])) for k in sim.data):
                return Outcome("non-finite", case.what)
        except NSpecError as e:
            out = _check(e, box.case)
            return Outcome("refused-valid", f"{out.codes}: {str(e)[:200]}", out.codes) \
                if out.status == "rejected" and case.valid else out
        return Outcome("ok")

    out = _guard(go)
    moved = box.escaped()
    return Outcome("escape", moved) if moved and out.status not in ("hang", "over-budget") else out


fuzzing.STAGES["import"] = run_import
