"""IR core: the Op base class, the op registry and the Graph.

Ops are frozen, slotted, keyword-only dataclasses holding tuples, read-only
arrays and a ``loc`` back into the spec. They carry no behaviour beyond
declaring, from their own fields, which signals they ``reads``, ``writes``
(every writer of a signal adds into it) and which state they ``updates``.
Change one with ``dataclasses.replace``.

Signal names: an object's output is its own name (``u``, ``relay``); a sink's
summed input is ``name.in``; an ensemble's neuron activities ``name.act``, its
direct neuron-current input ``name.J`` and its dynamic state ``name.state``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Iterator, TypeVar

import numpy as np

from ..diagnostics import SourceLoc

OP_TYPES: dict[str, type["Op"]] = {}

T = TypeVar("T", bound="Op")


def frozen_array(a: Any, dtype: Any = float) -> np.ndarray:
    """A read-only copy of ``a`` (IR arrays are never modified in place)."""
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


def op(cls: type[T]) -> type[T]:
    """Decorator for op classes: frozen, slotted, keyword-only, registered by class name."""
    cls = dataclass(frozen=True, slots=True, kw_only=True, eq=False)(cls)
    OP_TYPES[cls.__name__] = cls
    return cls


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Op:
    """Base of all ops. ``name`` is unique in a graph."""

    name: str
    loc: SourceLoc | None = None
    path: str = ""  # dotted spec path, e.g. "ensembles.steer"

    @property
    def reads(self) -> tuple[str, ...]:
        return ()

    @property
    def writes(self) -> tuple[str, ...]:
        return ()

    @property
    def updates(self) -> tuple[str, ...]:
        return ()


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Signal:
    """A named vector; ``shape`` is set for image-like values (flat storage, row-major)."""

    name: str
    size: int
    shape: tuple[int, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Graph:
    name: str
    dt: float
    seed: int
    ops: tuple[Op, ...]
    signals: tuple[Signal, ...] = ()
    params: tuple[tuple[str, float], ...] = ()  # names usable in function expressions
    meta: tuple[tuple[str, Any], ...] = ()  # (key, value) pairs: spec hash, file, ...

    def __iter__(self) -> Iterator[Op]:
        return iter(self.ops)

    def by_name(self) -> dict[str, Op]:
        return {o.name: o for o in self.ops}

    def of_type(self, cls: type[T]) -> list[T]:
        return [o for o in self.ops if isinstance(o, cls)]

    def signal_sizes(self) -> dict[str, int]:
        return {s.name: s.size for s in self.signals}

    def replace_ops(self, ops: list[Op] | tuple[Op, ...]) -> "Graph":
        return dataclasses.replace(self, ops=tuple(ops))

    def meta_dict(self) -> dict[str, Any]:
        return dict(self.meta)


def op_fields(o: Op) -> list[tuple[str, Any]]:
    """(name, value) of every dataclass field of an op, in declaration order."""
    return [(f.name, getattr(o, f.name)) for f in dataclasses.fields(o)]


__all__ = ["OP_TYPES", "Graph", "Op", "Signal", "field", "frozen_array", "op", "op_fields"]
