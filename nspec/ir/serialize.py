"""Graphs to and from JSON plus named arrays (the artifact's manifest and .npz).

Encoding is generic over the IR's dataclasses: an array becomes
``{"$array": key}`` with the array stored under ``key``, a dataclass
``{"$type": name, field: value, ...}`` and a tuple ``{"$tuple": [...]}``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..diagnostics import SourceLoc
from .connection import Solver
from .core import OP_TYPES, Graph, Signal
from .ensemble import Dist, Neuron, Projection

VALUE_TYPES: dict[str, type] = {c.__name__: c for c in (Graph, Signal, Neuron, Dist, Projection, Solver, SourceLoc)}


def _type(name: str) -> type:
    """An op class (looked up when needed, so ops registered later are found) or a value type."""
    return OP_TYPES.get(name) or VALUE_TYPES[name]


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


def decode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, dict):
        if "$array" in value:
            arr = np.array(arrays[value["$array"]])
            arr.setflags(write=False)
            return arr
        if "$tuple" in value:
            return tuple(decode(v, arrays) for v in value["$tuple"])
        if "$type" in value:
            cls = _type(value["$type"])
            return cls(**{k: decode(v, arrays) for k, v in value.items() if k != "$type"})
        return {k: decode(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [decode(v, arrays) for v in value]
    return value


def graph_to_data(g: Graph) -> tuple[dict, dict[str, np.ndarray]]:
    arrays: dict[str, np.ndarray] = {}
    ops = [encode(o, arrays, o.name) for o in g.ops]
    data = encode(dataclasses.replace(g, ops=()), arrays, "graph")
    data["ops"] = {"$tuple": ops}
    return data, arrays


def graph_from_data(data: dict, arrays: dict[str, np.ndarray]) -> Graph:
    return decode(data, arrays)
