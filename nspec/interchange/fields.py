"""Fields of an imported model, checked by type and range where they are read.

Every importer reads a layer's attributes (an ONNX node's, a Keras layer config's, a
NIR node's parameters and metadata) through these functions, so that a missing, mistyped
or out-of-range field is a diagnostic naming the file, the layer and the field, with
what would be valid: NS462 for a field nspec cannot express, NS460 for an array that is
not numbers. Nothing here converts a value it has not checked (``int("abc")``,
``float([1])``, ``int(inf)`` never run).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import problem

MAX_SIZE = 2 ** 20  # units, filters, kernel sizes, strides, pads: far above any layer nspec builds
_MISSING = object()


def _whole(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _scalar(v: Any) -> Any:
    """A 0-d array's value, or a whole float's integer (an HDF5 file may store 2 as 2.0); else ``v``."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer() and abs(v) < 2 ** 53:
        return int(v)
    return v


def _show(v: Any) -> str:
    text = "missing" if v is _MISSING else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def bad(where: str, name: str, value: Any, valid: str, code: str = "NS462"):
    """The NSpecError for field ``name`` of ``where`` (e.g. "layer 'dense' of 'm.keras'")."""
    return problem(code, f"{where}: '{name}' is {_show(value)}", f"valid: {valid}")


def get(mapping: Any, name: str, default: Any = _MISSING) -> Any:
    """``mapping[name]``, ``default`` when absent (``_MISSING``: a required field)."""
    return mapping.get(name, default) if isinstance(mapping, dict) else default


def whole(value: Any, where: str, name: str, least: int = 1, most: int = MAX_SIZE) -> int:
    """An integer from ``least`` to ``most``."""
    value = _scalar(value)
    if not _whole(value) or not least <= int(value) <= most:
        raise bad(where, name, value, f"an integer from {least} to {most}")
    return int(value)


def wholes(value: Any, where: str, name: str, n: int, least: int = 1, most: int = MAX_SIZE) -> list[int]:
    """``n`` integers from ``least`` to ``most``: a list (or tuple, or array) of ``n``, or one for all."""
    value = _scalar(value)
    if _whole(value):
        value = [value] * n
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "iuf":
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        value = [_scalar(v) for v in value]
    if not isinstance(value, list) or len(value) != n or not all(_whole(v) and least <= int(v) <= most for v in value):
        raise bad(where, name, value, f"{n} integer(s) from {least} to {most}")
    return [int(v) for v in value]


def real(value: Any, where: str, name: str, least: float = -math.inf, most: float = math.inf,
         strict: bool = False) -> float:
    """A finite number in [least, most] (above ``least`` when ``strict``); numpy scalars and numeric text too."""
    if isinstance(value, (bytes, np.bytes_)):
        value = value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    x = float(value) if ok else math.nan
    if not (math.isfinite(x) and (x > least if strict else x >= least) and x <= most):
        bound = f"{'>' if strict else '>='} {least:g}" if least > -math.inf else ""
        bound += (" and " if bound else "") + f"<= {most:g}" if most < math.inf else ""
        raise bad(where, name, value, "a finite number" + (f" {bound}" if bound else ""))
    return x


def choice(value: Any, where: str, name: str, options: tuple) -> Any:
    if not isinstance(value, (str, bytes, bool, type(None))) or value not in options:
        raise bad(where, name, value, "one of " + ", ".join(repr(o) for o in options))
    return value


def flag(value: Any, where: str, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)) and not (_whole(value) and int(value) in (0, 1)):
        raise bad(where, name, value, "true or false (1 or 0)")
    return bool(value)


def array(value: Any, where: str, name: str, ndim: tuple[int, ...] | None = None) -> np.ndarray:
    """A numeric array as float64, every value finite (NS460 otherwise), of ``ndim`` dimensions if given (NS462)."""
    a = np.asarray(value) if not isinstance(value, np.ndarray) else value
    if a.dtype.kind not in "biuf" or a.dtype.kind == "b" and a.ndim == 0:
        raise bad(where, name, f"an array of {a.dtype}", "an array of numbers", "NS460")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise bad(where, name, "an array holding NaN or inf", "finite numbers", "NS460")
    if ndim is not None and a.ndim not in ndim:
        raise bad(where, name, f"an array of shape {list(a.shape)}", " or ".join(f"{d}-D" for d in ndim))
    return a
