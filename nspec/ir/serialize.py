"""Graphs to and from JSON plus named arrays (the artifact's manifest and .npz).

Encoding is generic over the IR's dataclasses: an array becomes
``{"$array": key}`` with the array stored under ``key``, a dataclass
``{"$type": name, field: value, ...}`` and a tuple ``{"$tuple": [...]}``.

Decoding treats its input as untrusted: every value is checked against the
annotation of the field it fills (ints, floats, strings, tuples, arrays, the
IR's own dataclasses), arrays must exist, be numeric and finite, and a failure
is a :class:`DecodeError` naming the dotted path of the bad value. It works
with an explicit stack of hints, so no input nests deeper than the IR does.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

import numpy as np

from ..diagnostics import SourceLoc
from .connection import Solver, Synapse
from .core import OP_TYPES, Graph, Signal
from .ensemble import Dist, Neuron, Projection

VALUE_TYPES: dict[str, type] = {c.__name__: c for c in (Graph, Signal, Neuron, Dist, Projection, Solver, Synapse, SourceLoc)}
MAX_DEPTH = 64  # deeper than any graph nspec writes


class DecodeError(ValueError):
    """A value in the data does not fit the IR; ``where`` is its dotted path."""

    def __init__(self, where: str, message: str):
        self.where, self.message = where, message
        super().__init__(f"{where or '(top)'}: {message}")


def encode(value: Any, arrays: dict[str, np.ndarray], key: str) -> Any:
    if isinstance(value, np.ndarray):
        arrays[key] = value
        return {"$array": key}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {"$type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = encode(getattr(value, f.name), arrays, f"{key}.{f.name}" if key else f.name)
        return out
    if isinstance(value, tuple):
        return {"$tuple": [encode(v, arrays, f"{key}.{i}") for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [encode(v, arrays, f"{key}.{i}") for i, v in enumerate(value)]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


# --------------------------------------------------------------------------- checked decoding


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _options(hint: Any) -> tuple:
    """The alternatives of a union hint (``X | None``), else the hint alone."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return typing.get_args(hint)
    return (hint,)


def _array(value: dict, arrays: dict[str, np.ndarray], where: str) -> np.ndarray:
    key = value.get("$array")
    if not isinstance(key, str) or key not in arrays:
        raise DecodeError(where, f"names array {key!r}, which the arrays file lacks")
    arr = np.array(arrays[key])
    if arr.dtype.kind not in "biuf":
        raise DecodeError(where, f"array {key!r} has dtype {arr.dtype}; numbers were expected")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise DecodeError(where, f"array {key!r} is not finite at index {bad}")
    arr.setflags(write=False)
    return arr


def _scalar(value: Any, hint: type, where: str) -> Any:
    ok = (isinstance(value, bool) if hint is bool else
          isinstance(value, int) and not isinstance(value, bool) if hint is int else
          isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
          if hint is float else isinstance(value, hint))
    if not ok:
        raise DecodeError(where, f"expected {hint.__name__}, got {type(value).__name__} {str(value)[:40]!r}")
    return float(value) if hint is float else value


def _dataclass(value: Any, cls: type, arrays, where: str, depth: int) -> Any:
    if not isinstance(value, dict) or not isinstance(value.get("$type"), str):
        raise DecodeError(where, f"expected a {cls.__name__} object")
    name = value["$type"]
    sub = OP_TYPES.get(name) or VALUE_TYPES.get(name)
    if sub is None or not issubclass(sub, cls):
        raise DecodeError(where, f"unknown or misplaced type {name[:40]!r}; expected a {cls.__name__}")
    hints, fields = _hints(sub), {f.name: f for f in dataclasses.fields(sub)}
    unknown = [k for k in value if k != "$type" and k not in fields]
    if unknown:
        raise DecodeError(f"{where}.{unknown[0]}", f"{name} has no field {unknown[0][:40]!r}")
    kwargs = {}
    for fname, f in fields.items():
        if fname in value:
            kwargs[fname] = decode(value[fname], arrays, hints[fname], f"{where}.{fname}", depth + 1)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise DecodeError(f"{where}.{fname}", f"{name} lacks its required field")
    return sub(**kwargs)


def _tuple(value: Any, hint: Any, arrays, where: str, depth: int) -> tuple:
    if not isinstance(value, dict) or not isinstance(value.get("$tuple"), list):
        raise DecodeError(where, "expected a tuple")
    items, args = value["$tuple"], typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
        args = (args[0],) * len(items)
    elif not args:
        args = (Any,) * len(items)
    elif len(args) != len(items):
        raise DecodeError(where, f"expected {len(args)} items, got {len(items)}")
    return tuple(decode(v, arrays, h, f"{where}.{i}", depth + 1) for i, (v, h) in enumerate(zip(items, args)))


def _untyped(value: Any, arrays, where: str, depth: int) -> Any:
    """A value under an ``Any`` hint (graph meta): plain JSON, arrays, tuples or IR objects."""
    if isinstance(value, dict):
        if "$array" in value:
            return _array(value, arrays, where)
        if "$tuple" in value:
            return _tuple(value, tuple, arrays, where, depth)
        if "$type" in value:
            return _dataclass(value, object, arrays, where, depth)
        return {str(k): _untyped(v, arrays, f"{where}.{k}", depth + 1) for k, v in value.items()}
    if isinstance(value, list):
        return [_untyped(v, arrays, f"{where}.{i}", depth + 1) for i, v in enumerate(value)]
    return value


def decode(value: Any, arrays: dict[str, np.ndarray], hint: Any = Any, where: str = "", depth: int = 0) -> Any:
    """``value`` decoded as ``hint``; raises DecodeError at the first value that does not fit."""
    if depth > MAX_DEPTH:
        raise DecodeError(where, f"nested deeper than {MAX_DEPTH} levels")
    if hint is Any:
        return _untyped(value, arrays, where, depth)
    options = _options(hint)
    if value is None:
        if type(None) in options:
            return None
        raise DecodeError(where, "is null")
    errors = []
    for h in (o for o in options if o is not type(None)):
        try:
            if h is np.ndarray:
                if not isinstance(value, dict) or "$array" not in value:
                    raise DecodeError(where, "expected an array")
                return _array(value, arrays, where)
            if h is tuple or typing.get_origin(h) is tuple:
                return _tuple(value, h, arrays, where, depth)
            if dataclasses.is_dataclass(h):
                return _dataclass(value, h, arrays, where, depth)
            if h in (bool, int, float, str):
                return _scalar(value, h, where)
            return _untyped(value, arrays, where, depth)
        except DecodeError as e:
            errors.append(e)
    raise errors[0]


def graph_to_data(g: Graph) -> tuple[dict, dict[str, np.ndarray]]:
    arrays: dict[str, np.ndarray] = {}
    ops = [encode(o, arrays, o.name) for o in g.ops]
    data = encode(dataclasses.replace(g, ops=()), arrays, "graph")
    data["ops"] = {"$tuple": ops}
    return data, arrays


def graph_from_data(data: Any, arrays: dict[str, np.ndarray]) -> Graph:
    """The graph in ``data`` (checked field by field); raises DecodeError."""
    return decode(data, arrays, Graph, "graph")
