"""A deterministic text form of a graph, for golden tests and --print-after-each.

Arrays print as dtype, shape and a short content hash, so a dump is small,
stable across runs, and changes whenever any value changes.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from .core import Graph, Op, op_fields
from .ensemble import Neuron


def _value(v) -> str:
    if isinstance(v, np.ndarray):
        digest = hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()[:10]
        return f"{v.dtype}{list(v.shape)}#{digest}"
    if isinstance(v, Neuron):  # its kind and parameters, as a spec writes them
        return f"Neuron(kind={v.kind!r}" + "".join(f", {k}={_value(x)}" for k, x in v.values) + ")"
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        inner = ", ".join(f"{f.name}={_value(getattr(v, f.name))}" for f in dataclasses.fields(v))
        return f"{type(v).__name__}({inner})"
    if isinstance(v, float):
        return repr(round(v, 12))
    if isinstance(v, tuple):
        return "(" + ", ".join(_value(x) for x in v) + ("," if len(v) == 1 else "") + ")"
    return repr(v)


def format_op(o: Op) -> str:
    parts = [f"{k}={_value(v)}" for k, v in op_fields(o) if k not in ("name", "loc", "path") and v is not None]
    where = f"  # {o.loc.line}" if o.loc else ""
    return f"  {type(o).__name__} {o.name}: " + ", ".join(parts) + where


def format_graph(g: Graph) -> str:
    lines = [f"graph {g.name} dt={_value(g.dt)} seed={g.seed}"]
    for s in g.signals:
        shape = f" shape={list(s.shape)}" if s.shape else ""
        lines.append(f"  signal {s.name}[{s.size}]{shape}")
    lines.extend(format_op(o) for o in g.ops)
    return "\n".join(lines) + "\n"
