"""Overrides by dotted path into a spec's YAML data, checked against the spec's models.

A path is ``ensembles.adapt.n_neurons``; list items are ``connections[0].synapse``
or ``connections.0.synapse``. :func:`resolve` walks the pydantic model of the
spec beside its data: a mapping of named objects (``ensembles``) only has the
names the spec defines, a model only its fields (which may be absent from the
data and are then created), a list only its items. :func:`apply` sets the
values in a copy of the data and builds a :class:`~nspec.schema.loader.Loaded`
whose positions point into the experiment file for every overridden value, so
that checking the overridden spec reports problems at the override's line.
"""

from __future__ import annotations

import copy
import re
import types
import typing
from dataclasses import dataclass
from typing import Any

import yaml
from pydantic import BaseModel

from ..schema.loader import Loaded, Pos
from ..schema.models import Spec

_PART = re.compile(r"([^.\[\]]+)|\[(-?\d+)\]")


class PathError(Exception):
    """An override path that does not exist; ``depth`` is the index of the part that failed."""

    def __init__(self, message: str, depth: int, options: tuple[str, ...] = (), note: str | None = None):
        super().__init__(message)
        self.message, self.depth, self.options, self.note = message, depth, options, note


def parse_path(text: str) -> tuple:
    """``a.b[0].c`` or ``a.b.0.c`` -> ('a', 'b', 0, 'c'); raises PathError on bad syntax."""
    if not isinstance(text, str) or not text.strip():
        raise PathError("an override path is a dotted name such as ensembles.a.n_neurons", 0)
    parts: list = []
    pos = 0
    for m in _PART.finditer(text):
        between = text[pos:m.start()]
        if between not in ("", ".") or (between == "." and not parts):
            raise PathError(f"'{text}' is not a dotted path", len(parts))
        if m.group(1) is not None:
            word = m.group(1)
            parts.append(int(word) if word.isdigit() else word)
        else:
            parts.append(int(m.group(2)))
        pos = m.end()
    if pos != len(text) or not parts or text.endswith("."):
        raise PathError(f"'{text}' is not a dotted path", len(parts))
    return tuple(parts)


def dotted(path: tuple) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


# --------------------------------------------------------------------------- walking the model


def _members(tp: Any) -> list:
    """The concrete types a field annotation allows (Annotated and unions unwrapped)."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _members(typing.get_args(tp)[0])
    if origin is typing.Union or origin is types.UnionType:
        return [m for a in typing.get_args(tp) for m in _members(a)]
    return [tp]


def _field_names(model: type[BaseModel]) -> dict[str, Any]:
    return {(f.alias or n): f.annotation for n, f in model.model_fields.items()}


def _walk(tp: Any, data: Any, path: tuple, depth: int) -> None:
    """Raise PathError unless ``path[depth:]`` exists under a value of type ``tp`` holding ``data``."""
    if depth == len(path):
        return
    part = path[depth]
    errors: list[PathError] = []
    for member in _members(tp):
        try:
            _step(member, data, path, depth, part)
            return
        except PathError as e:
            errors.append(e)
    raise max(errors, key=lambda e: (e.depth, len(e.options))) if errors else PathError(
        f"'{dotted(path[:depth])}' has nothing inside it", depth)


def _step(tp: Any, data: Any, path: tuple, depth: int, part: Any) -> None:
    origin = typing.get_origin(tp)
    here = dotted(path[:depth]) or "the spec"
    if tp is Any or (isinstance(tp, type) and issubclass(tp, BaseModel) and tp.model_config.get("extra") == "allow"
                     and isinstance(part, str) and part not in _field_names(tp)):
        return  # a plugin's free-form parameters
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        fields = _field_names(tp)
        if data is not None and not isinstance(data, dict):
            raise PathError(f"'{here}' is written as {data!r} in the spec, not as a mapping", depth,
                            note=f"override '{here}' as a whole instead")
        if not isinstance(part, str) or part not in fields:
            raise PathError(f"'{here}' has no field '{part}'", depth, tuple(sorted(fields)))
        _walk(fields[part], (data or {}).get(part), path, depth + 1)
        return
    if origin is dict:
        value_type = typing.get_args(tp)[1]
        names = tuple(data) if isinstance(data, dict) else ()
        if part not in names:
            what = "defines nothing" if not names else "has no entry"
            raise PathError(f"'{here}' {what} '{part}'" if names else f"'{here}' {what}", depth, names)
        _walk(value_type, data[part], path, depth + 1)
        return
    if origin in (list, tuple):
        items = data if isinstance(data, list) else None
        if not isinstance(part, int):
            raise PathError(f"'{here}' is a list; address its items as {here}[0]", depth)
        if items is None or not -len(items) <= part < len(items):
            n = len(items) if items is not None else 0
            raise PathError(f"'{here}' has {n} item(s); [{part}] is out of range", depth)
        args = typing.get_args(tp)
        item_type = args[0] if origin is list or (len(args) == 2 and args[1] is Ellipsis) else \
            (args[part] if part < len(args) else Any)
        _walk(item_type, items[part], path, depth + 1)
        return
    raise PathError(f"'{here}' is a single value; there is nothing inside it", depth)


def resolve(path: tuple, data: dict) -> None:
    """Raise PathError unless ``path`` names a value the spec model allows (see module docstring)."""
    _walk(Spec, data, path, 0)


# --------------------------------------------------------------------------- applying


@dataclass(frozen=True)
class Value:
    """One override value with where it is written in the experiment file."""

    path: tuple  # path into the spec data
    value: Any
    source: tuple  # path of the value inside the experiment file's data
    key_source: tuple  # path of the override's key (for the key location)


def set_path(data: dict, path: tuple, value: Any) -> None:
    node = data
    for part in path[:-1]:
        if isinstance(node, dict):
            if not isinstance(node.get(part), (dict, list)):
                node[part] = {}
            node = node[part]
        else:
            node = node[part]
    node[path[-1]] = copy.deepcopy(value)


_INDEX: dict[int, tuple[dict, dict]] = {}  # id(positions) -> (positions, prefix -> paths under it)


def _under(positions: dict, prefix: tuple) -> list[tuple]:
    """The paths of ``positions`` that start with ``prefix``, from an index built once per positions dict
    (so that applying each of N grid values costs the size of the value, not N)."""
    hit = _INDEX.get(id(positions))
    if hit is None or hit[0] is not positions:
        index: dict[tuple, list[tuple]] = {}
        for p in positions:
            for i in range(len(p) + 1):
                index.setdefault(p[:i], []).append(p)
        _INDEX.clear()
        _INDEX[id(positions)] = hit = (positions, index)
    return hit[1].get(tuple(prefix), [])


def apply(base: Loaded, exp: Loaded, values: list[Value]) -> Loaded:
    """The base spec with ``values`` set, with positions pointing at the experiment file for them."""
    data = copy.deepcopy(base.data)
    positions = dict(base.positions)
    for v in values:
        set_path(data, v.path, v.value)
        cut = len(v.path)
        for p in [p for p in positions if p[:cut] == v.path]:
            del positions[p]
        n = len(v.source)
        for p in _under(exp.positions, v.source):
            pos = exp.positions[p]
            if pos is not None:
                key = exp.positions[v.key_source].key if len(p) == n else pos.key
                positions[v.path + p[n:]] = Pos(key, pos.value, pos.quoted)
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=1000)
    return Loaded(base.file, text, data, positions, base.root)
