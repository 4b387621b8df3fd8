"""Turn pydantic validation errors into located nspec diagnostics."""

from __future__ import annotations

import re
from typing import Any

from pydantic import ValidationError

from ..diagnostics import Diagnostic, did_you_mean, one_of
from .loader import Loaded
from .models import FINITE_NOTE

_RANGE = {"greater_than", "greater_than_equal", "less_than", "less_than_equal", "too_short", "too_long"}
_CHOICE = {"literal_error", "enum", "union_tag_invalid", "union_tag_not_found"}
_CODE_RE = re.compile(r"^NS\d{3}$")


def data_path(data: Any, loc: tuple) -> tuple[tuple, bool]:
    """Follow a pydantic error loc through the data, skipping union tags and validator names.

    Returns the path of data keys and list indexes, and whether its last element
    is missing from the data (a missing key).
    """
    path: list = []
    node = data
    missing = False
    for part in loc:
        if isinstance(node, dict) and isinstance(part, str) and part in node:
            path.append(part)
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            path.append(part)
            node = node[part]
        elif isinstance(node, dict) and isinstance(part, str) and part == loc[-1]:
            path.append(part)
            missing = True
            break
    return tuple(path), missing


def dotted(path: tuple) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _code(err: dict, path: tuple) -> str:
    kind = err["type"]
    if _CODE_RE.match(kind):
        return kind
    if path == ("nspec",) and kind in _CHOICE:
        return "NS115"
    if kind == "missing":
        return "NS111"
    if kind == "finite_number":
        return "NS218"
    if kind in _CHOICE:
        return "NS113"
    if kind in _RANGE:
        return "NS114"
    return "NS112"


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_tag(data: Any, loc: tuple, i: int) -> bool:
    """Whether loc[i] names a union member (pydantic's tag) rather than a key or index of the data."""
    node = data
    for part in loc[:i]:
        if isinstance(node, dict) and isinstance(part, str) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
    part = loc[i]
    return isinstance(part, str) and not (isinstance(node, dict) and part in node)


def _specific(errors: list[dict], data: Any) -> list[dict]:
    """Drop generic errors that an nspec-coded error explains.

    When every member of a union fails (a transform may be a number, a vector or a
    matrix), pydantic reports each member. An nspec-coded error (a ragged matrix, a
    NaN) says what is wrong; the other members' type mismatches, on the same value
    or its ancestors, are noise.
    """
    custom = [e["loc"] for e in errors if _CODE_RE.match(e["type"])]
    if not custom:
        return errors

    def explained(loc: tuple) -> bool:
        for c in custom:
            i = next((j for j, (a, b) in enumerate(zip(loc, c)) if a != b), min(len(loc), len(c)))
            if i == len(loc) <= len(c):  # an ancestor of the specific error (or the same place)
                return True
            if i < len(loc) and i < len(c) and _is_tag(data, loc, i) and _is_tag(data, c, i):
                return True  # another member of the same union
        return False

    return [e for e in errors if _CODE_RE.match(e["type"]) or not explained(e["loc"])]


def from_validation_error(exc: ValidationError, loaded: Loaded) -> list[Diagnostic]:
    """One diagnostic per distinct place; the first error at a place wins."""
    out: list[Diagnostic] = []
    seen: set[tuple] = set()
    for err in _specific(exc.errors(include_url=False), loaded.data):
        path, missing = data_path(loaded.data, err["loc"])
        code = _code(err, path)
        ctx = err.get("ctx") or {}
        notes: list[str | None] = []
        if code == "NS110":
            keys = ctx.get("keys", [ctx.get("key")])
            for key in keys:
                kpath = path + (key,)
                if kpath in seen:
                    continue
                seen.add(kpath)
                out.append(Diagnostic(
                    code, f"unknown key '{key}'", loaded.loc(kpath, key=True), dotted(kpath),
                    tuple(n for n in (did_you_mean(key, ctx["valid"]), one_of(ctx["valid"])) if n),
                ))
            continue
        if err["type"] == "union_tag_invalid" and ctx.get("discriminator") == "'type'":
            path, missing = path + ("type",), False  # point at the type, not the whole object
            err = {**err, "input": ctx.get("tag")}
        if path in seen:
            continue
        seen.add(path)
        loc = loaded.loc(path, key=missing or code in ("NS111", "NS220"))
        if code == "NS111":
            msg = f"missing required key '{path[-1]}'"
        elif code in ("NS113", "NS115"):
            msg = f"{_describe(err.get('input'))} is not a valid choice"
            if "expected" in ctx:
                notes.append(f"valid: {ctx['expected']}")
            elif "expected_tags" in ctx:
                notes.append(f"valid: {ctx['expected_tags']}")
        elif code == "NS114":
            msg = f"{_describe(err.get('input'))}: {err['msg'][0].lower()}{err['msg'][1:]}"
        elif code.startswith("NS23") or code == "NS216":
            pos = loaded.positions.get(path)
            offset = int(ctx.get("offset", 0))
            if pos and pos.value.end_line == pos.value.line:
                loc = pos.value.shifted(offset + (1 if pos.quoted else 0))
            msg = err["msg"]
            notes.extend(ctx.get("notes", ()))
        elif code == "NS112":
            msg = f"{_describe(err.get('input'))}: {err['msg'][0].lower()}{err['msg'][1:]}"
        elif code in ("NS220", "NS221"):
            msg = err["msg"]
            notes.extend(ctx.get("notes", ()))
        elif code == "NS218":
            msg = err["msg"] if "notes" in ctx else f"{_describe(err.get('input'))} is not finite"
            notes.extend(ctx.get("notes", [FINITE_NOTE]))
        else:
            msg = err["msg"]
            notes.extend(ctx.get("notes", ()))
        out.append(Diagnostic(code, msg, loc, dotted(path) or None, tuple(n for n in notes if n)))
    return out
