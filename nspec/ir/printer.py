"""A deterministic text form of a graph, for golden tests and --print-after-each.

Arrays print as dtype, shape and a short content hash, so a dump is small,
stable across runs, and changes whenever any value changes. Typed tables a
target keeps in ``graph.meta`` (dataclasses, e.g. the loihi chip IR) print
after the ops, one object a line, the objects a field holds indented below it.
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


def _is_object(v) -> bool:
    return dataclasses.is_dataclass(v) and not isinstance(v, type)


def _field(v) -> str:
    """A field of a meta object: a 0-d array as its value, a long string as its length and hash."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        return repr(v.item())
    if isinstance(v, str) and len(v) > 80:
        return f"str[{len(v)}]#{hashlib.sha256(v.encode()).hexdigest()[:10]}"
    return _value(v)


def format_object(v, indent: str = "  ") -> list[str]:
    """Lines for a dataclass: its name and plain fields, then the objects its fields hold, indented."""
    plain, inner = [], []
    for f in dataclasses.fields(v):
        x = getattr(v, f.name)
        if _is_object(x):
            inner.append(f"{indent}  {f.name}:")
            inner.extend(format_object(x, indent + "    "))
        elif isinstance(x, tuple) and x and all(_is_object(i) for i in x):
            inner.append(f"{indent}  {f.name}: {len(x)}")
            for i in x:
                inner.extend(format_object(i, indent + "    "))
        elif f.name != "name" and x is not None and not (isinstance(x, tuple) and not x):
            plain.append(f"{f.name}={_field(x)}")
    name = f" {v.name}" if isinstance(getattr(v, "name", None), str) else ""
    return [f"{indent}{type(v).__name__}{name}: " + ", ".join(plain)] + inner


def format_graph(g: Graph) -> str:
    lines = [f"graph {g.name} dt={_value(g.dt)} seed={g.seed}"]
    for s in g.signals:
        shape = f" shape={list(s.shape)}" if s.shape else ""
        lines.append(f"  signal {s.name}[{s.size}]{shape}")
    lines.extend(format_op(o) for o in g.ops)
    for key, v in g.meta:
        if _is_object(v):
            lines.append(f"  meta {key}:")
            lines.extend(format_object(v, "    "))
    return "\n".join(lines) + "\n"
