"""Keras 3 ``.keras`` import: a Sequential or functional chain of Conv2D, Dense, AveragePooling2D, Flatten, ReLU.

A ``.keras`` file is a zip of ``config.json`` (the model's layers) and
``model.weights.h5`` (``layers/<name>/vars/0`` the kernel, ``vars/1`` the bias).
nspec reads both as data, with the zip module, json and h5py: nothing is
deserialised by Keras, so no layer code, lambda or custom object in the file ever
runs. Keras is channels_last, as nspec is: the stack is written with
``layout: channels_last`` and the kernels as Keras holds them (Conv2D
(kh, kw, in, filters), Dense (in, units)); the input is the model's input without
the batch axis.

==================  ===========================================================
Conv2D              conv2d (channels_last; valid or same, dilation 1, groups 1)
Conv1D              conv1d (likewise)
Dense               dense
AveragePooling2D    avg_pool2d (valid)
Flatten             flatten
activation          ``relu``: the layer's neuron (the stack's); ``linear``: none
ReLU, Activation    relu after a weighted layer: its neuron
InputLayer,         nothing
Dropout
==================  ===========================================================

Any other layer or activation is an error naming the layer (NS461, NS462).
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
import zlib

import numpy as np

from . import MAX_MODEL_BYTES, MAX_TENSOR_VALUES, need, problem
from . import fields as F
from .reading import Holding, model_bytes, walk_hdf5
from .stack import ImportedStack

MAX_CONFIG_BYTES = 8 * 1024 * 1024
SKIP = ("InputLayer", "Dropout")


def _member(z: zipfile.ZipFile, name: str, limit: int, path: str) -> bytes:
    try:
        info = z.getinfo(name)
    except KeyError:
        raise problem("NS460", f"'{path}' has no {name}; a .keras file holds config.json and model.weights.h5",
                      "save the model with model.save('model.keras') (Keras 3)") from None
    if info.file_size > limit:
        raise problem("NS460", f"{name} in '{path}' declares {info.file_size} bytes; the limit is {limit}")
    try:
        with z.open(info) as f:
            data = f.read(limit + 1)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError, zlib.error) as e:
        raise problem("NS460", f"{name} in '{path}' cannot be read ({type(e).__name__})") from None
    if len(data) > limit:
        raise problem("NS460", f"{name} in '{path}' is over {limit} bytes")
    return data


WEIGHTED = ("Conv2D", "Conv1D", "Dense")


def read_keras(path: str) -> tuple[dict, bytes]:
    """(config, the bytes of model.weights.h5) of a .keras file, each member's size checked before reading."""
    data = model_bytes(path)
    try:
        z = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError, OSError):
        raise problem("NS460", f"'{path}' is not a .keras file (not a zip)") from None
    with z:
        try:
            config = json.loads(_member(z, "config.json", MAX_CONFIG_BYTES, path))
        except (ValueError, RecursionError):
            raise problem("NS460", f"config.json in '{path}' is not JSON") from None
        weights = _member(z, "model.weights.h5", MAX_MODEL_BYTES, path)
    return config, weights


def read_vars(weights: bytes, path: str, wanted: list[str], max_memory=None) -> dict[str, dict[str, np.ndarray]]:
    """{layer group: {var index: array}} of the groups ``wanted`` (the weighted layers the model calls) in
    model.weights.h5: the file walked first, every array read declared against the memory budget before any
    is read (:mod:`.reading`); other groups are never read."""
    h5py = need("h5py")
    datasets = walk_hdf5(weights, path, "a .keras file's weights")
    holding = Holding(path, max_memory, len(weights))
    wanted_set = set(wanted)

    def used(name: str) -> bool:  # /layers/<group>/vars/<index>
        parts = name.split("/")
        return len(parts) == 5 and parts[1] == "layers" and parts[2] in wanted_set and parts[3] == "vars"

    picked = {name: v for name, v in datasets.items() if used(name)}
    for name, (n, size) in picked.items():
        holding.declare(n, size, f"dataset {name}")
    out: dict[str, dict[str, np.ndarray]] = {}
    try:
        with h5py.File(io.BytesIO(weights), "r") as f:
            for name in picked:
                _, _, layer, _, var = name.split("/")
                out.setdefault(layer, {})[var] = _array(f[name], path)
    except (OSError, KeyError, RuntimeError, ValueError) as e:  # h5py's errors for damaged data
        raise problem("NS460", f"the weights in '{path}' cannot be read ({type(e).__name__}): the file is "
                      "damaged") from None
    return out


def _array(d, path: str) -> np.ndarray:
    if d.dtype.kind not in "fiu" or math.prod(d.shape) > MAX_TENSOR_VALUES:
        raise problem("NS460", f"dataset {d.name} of '{path}' is not a weight array")
    a = np.asarray(d[()], dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise problem("NS460", f"dataset {d.name} of '{path}' holds NaN or inf")
    return a


def _histories(x, out: list) -> list:
    """The layer names a functional layer's inbound_nodes refer to (``keras_history``)."""
    if isinstance(x, dict):
        if "keras_history" in x and isinstance(x["keras_history"], list) and x["keras_history"]:
            out.append(str(x["keras_history"][0]))
        for v in x.values():
            _histories(v, out)
    elif isinstance(x, list):
        for v in x:
            _histories(v, out)
    return out


def _layers(config: dict, path: str) -> list[dict]:
    if not isinstance(config, dict) or not isinstance(config.get("config"), dict):
        raise problem("NS460", f"config.json in '{path}' is not a Keras model config")
    kind, cfg = config.get("class_name"), config["config"]
    layers = cfg.get("layers")
    if kind not in ("Sequential", "Functional") or not isinstance(layers, list) or not all(
            isinstance(la, dict) and isinstance(la.get("config"), dict) for la in layers):
        raise problem("NS463", f"'{path}' holds a {kind} model; nspec imports Sequential and functional models "
                      "that are one chain of layers")
    if kind == "Functional":
        prev = None
        for la in layers:
            ins = _histories(la.get("inbound_nodes", []), [])
            want = [] if prev is None else [prev]
            if ins != want:
                raise problem("NS463", f"layer '{la['config'].get('name')}' of '{path}' takes "
                              f"{ins or 'no input'}; nspec imports a single chain of layers")
            prev = la["config"].get("name")
    return layers


def _input_shape(layers: list[dict], path: str) -> tuple[int, ...]:
    for la in layers:
        c = la["config"]
        shape = c.get("batch_shape") or c.get("batch_input_shape") or \
            (la.get("build_config") or {}).get("input_shape")
        if shape:
            dims = shape[1:] if isinstance(shape, list) else None
            if dims is None:
                raise problem("NS463", f"the input of '{path}' has shape {str(shape)[:60]}; a list is expected")
            if not 1 <= len(dims) <= 3 or not all(isinstance(d, int) and 0 < d <= F.MAX_SIZE for d in dims) \
                    or math.prod(dims) > MAX_TENSOR_VALUES:
                raise problem("NS463", f"the input of '{path}' has shape {shape}; nspec needs fixed sizes "
                              "after the batch axis")
            return tuple(dims)
    raise problem("NS463", f"'{path}' does not say its input shape", "build the model with keras.Input(shape)")


def _snake(name: str) -> str:
    """Keras's snake_case of a class name (ReLU -> re_lu), which names a layer's group in the weights file."""
    name = re.sub(r"\W+", "", name)
    name = re.sub("(.)([A-Z][a-z]+)", r"\1_\2", name)
    return re.sub("([a-z])([A-Z])", r"\1_\2", name).lower()


def _h5_names(config: dict, layers: list[dict]) -> list[str]:
    """Each layer's group in model.weights.h5: Keras saves model.layers by snake_case class name, counted
    per name (dense, dense_1, ...); a Sequential model's InputLayer is not among them."""
    seen: dict[str, int] = {}
    out = []
    for la in layers:
        kind = str(la.get("class_name"))
        if kind == "InputLayer" and config.get("class_name") == "Sequential":
            out.append("")
            continue
        base = _snake(kind)
        k = seen.get(base, 0)
        seen[base] = k + 1
        out.append(base if k == 0 else f"{base}_{k}")
    return out


def _act(name: str, act, path: str) -> bool:
    """True for relu, False for linear; NS462 otherwise."""
    if act in (None, "linear"):
        return False
    if act == "relu":
        return True
    raise problem("NS462", f"layer '{name}' of '{path}' has activation {act!r}; nspec maps relu (to the stack's "
                  "neuron) and linear")


def _weighted(kind: str, c: dict, at: str) -> dict:
    """The spec entry of a Dense, Conv1D or Conv2D config, every field checked (NS462)."""
    nd = 2 if kind == "Conv2D" else 1
    if kind != "Dense" and (any(d != 1 for d in F.wholes(c.get("dilation_rate", 1), at, "dilation_rate", nd))
                            or F.whole(c.get("groups", 1), at, "groups") != 1):
        raise problem("NS462", f"{at} is dilated or grouped")
    if kind == "Dense":
        return {"type": "dense", "units": F.whole(F.get(c, "units"), at, "units")}
    k = F.wholes(F.get(c, "kernel_size"), at, "kernel_size", nd)
    s = F.wholes(c.get("strides", 1), at, "strides", nd)
    entry = {"type": kind.lower(), "filters": F.whole(F.get(c, "filters"), at, "filters"),
             "kernel": (k[0] if len(set(k)) == 1 else k) if kind == "Conv2D" else k[0]}
    if any(x != 1 for x in s):
        entry["strides"] = s[0] if len(set(s)) == 1 else s
    if F.choice(c.get("padding", "valid"), at, "padding", ("valid", "same")) == "same":
        entry["padding"] = "same"
    return entry


def import_keras(path: str, max_memory: int | str | None = None) -> ImportedStack:
    config, h5 = read_keras(path)
    layers = _layers(config, path)
    stored = _h5_names(config, layers)
    weights = read_vars(h5, path, [g for la, g in zip(layers, stored) if la.get("class_name") in WEIGHTED], max_memory)
    imp = ImportedStack(source=str(path), input_shape=_input_shape(layers, path), layout="channels_last")
    last = None
    for la, group in zip(layers, stored):
        kind, c = la.get("class_name"), la["config"]
        name = str(c.get("name", kind))
        if kind in SKIP:
            continue
        if F.choice(c.get("data_format", "channels_last"), f"layer '{name}' of '{path}'", "data_format",
                    ("channels_last", "channels_first")) != "channels_last":
            raise problem("NS462", f"layer '{name}' of '{path}' is channels_first; nspec reads channels_last Keras "
                          "models")
        if kind in WEIGHTED:
            entry = _weighted(kind, c, f"layer '{name}' of '{path}'")
            w = weights.get(group, {})
            if "0" not in w:
                raise problem("NS460", f"'{path}' holds no weights for layer '{name}'")
            bias = w.get("1") if F.flag(c.get("use_bias", True), f"layer '{name}' of '{path}'", "use_bias") else None
            if not _act(name, c.get("activation"), path):
                entry["neuron"] = None
            last = imp.add(entry, w["0"], bias)
            continue
        if kind in ("ReLU", "Activation"):
            relu = kind == "ReLU" and not c.get("max_value") and not c.get("negative_slope") and \
                not c.get("threshold")
            if kind == "Activation":
                relu = _act(name, c.get("activation"), path)
            if not relu or last is None or "neuron" not in imp.layers[last]:
                raise problem("NS462", f"layer '{name}' of '{path}' is not a plain ReLU right after a linear "
                              "Conv or Dense; nspec puts neurons only there")
            del imp.layers[last]["neuron"]
            last = None
            continue
        last = None
        if kind == "AveragePooling2D":
            at = f"layer '{name}' of '{path}'"
            if F.choice(c.get("padding", "valid"), at, "padding", ("valid", "same")) != "valid":
                raise problem("NS462", f"layer '{name}' of '{path}' pads; nspec's avg_pool2d is valid")
            pool = F.wholes(c.get("pool_size", 2), at, "pool_size", 2)
            strides = F.wholes(c.get("strides") or pool, at, "strides", 2)
            imp.add({"type": "avg_pool2d", "pool": pool[0] if len(set(pool)) == 1 else pool,
                     "strides": strides[0] if len(set(strides)) == 1 else strides})
        elif kind == "Flatten":
            imp.add({"type": "flatten"})
        else:
            raise problem("NS461", f"layer '{name}' of '{path}' is a {kind}, which nspec does not import",
                          "supported: Conv1D, Conv2D, Dense, AveragePooling2D, Flatten, ReLU, Activation, "
                          "Dropout, InputLayer")
    if not imp.layers:
        raise problem("NS463", f"'{path}' has no layers")
    return imp
