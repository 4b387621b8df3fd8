"""Reading and checking spec files: YAML with positions -> pydantic models -> semantic checks."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from .. import expr
from ..diagnostics import Diagnostic, NSpecError
from .check import Checker, Facts
from .errors import from_validation_error
from .loader import Limits, Loaded, load_file, load_text
from .models import Spec

__all__ = ["LoadedSpec", "Spec", "check", "check_files", "load", "loads", "Limits"]


@dataclass(frozen=True)
class LoadedSpec:
    """A checked spec with where it came from and what the checks inferred."""

    spec: Spec
    source: Loaded
    facts: Facts
    warnings: tuple[Diagnostic, ...] = ()

    @property
    def base_dir(self) -> Path:
        f = self.source.file
        return Path(f).parent if f and not f.startswith("<") else Path.cwd()

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source.text.encode("utf-8")).hexdigest()

    def loc(self, path: tuple, key: bool = False):
        return self.source.loc(path, key=key)


def _params(raw) -> dict[str, float]:
    """Params that evaluate, in order (a param may use earlier ones); bad ones are reported by the models."""
    out: dict[str, float] = {}
    for name, value in (raw.items() if isinstance(raw, dict) else ()):
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out[name] = float(value)
        elif isinstance(value, str):
            try:
                v = expr.constant(value, out)
            except expr.ExprError:
                continue
            if isinstance(v, float):
                out[name] = v
    return out


def check(loaded: Loaded, budget=None) -> tuple[LoadedSpec | None, list[Diagnostic]]:
    """Validate loaded YAML; returns the spec (None on errors) and every diagnostic found.

    A spec that would not fit the memory ``budget`` (a :class:`nspec.budget.Budget`; None: the
    default one) once compiled is an error too (NS405), found from its declared sizes alone."""
    data = loaded.data
    context = {"params": _params(data.get("params"))}
    try:
        spec = Spec.model_validate(data, context=context)
    except ValidationError as exc:
        return None, from_validation_error(exc, loaded)
    facts, found = Checker(spec, loaded).run()
    if found.has_errors:
        return None, found.diagnostics
    from .. import budget as budgets

    result = LoadedSpec(spec, loaded, facts, tuple(found.diagnostics))
    over = budgets.check_spec(result, budgets.resolve(budget))
    if over:
        return None, found.diagnostics + over
    return result, found.diagnostics


def check_files(files: list[str], budget=None) -> tuple[list[LoadedSpec], list[Diagnostic], dict[str, str]]:
    """Read and check several files: the valid specs, every diagnostic, and the sources read."""
    specs: list[LoadedSpec] = []
    diags: list[Diagnostic] = []
    sources: dict[str, str] = {}
    for f in files:
        try:
            loaded = load_file(f)
        except NSpecError as e:
            diags.extend(e.diagnostics)
            continue
        sources[f] = loaded.text
        ls, found = check(loaded, budget)
        diags.extend(found)
        if ls is not None:
            specs.append(ls)
    return specs, diags, sources


def _finish(loaded: Loaded, budget=None) -> LoadedSpec:
    result, diags = check(loaded, budget)
    if result is None:
        raise NSpecError(diags, {loaded.file: loaded.text})
    return result


def load(path: str | os.PathLike, limits: Limits = Limits(), budget=None) -> LoadedSpec:
    """Read and check a spec file; raises NSpecError carrying every diagnostic."""
    return _finish(load_file(path, limits), budget)


def loads(text: str, path: str = "<string>", limits: Limits = Limits(), budget=None) -> LoadedSpec:
    """Check spec text; ``path`` names it in diagnostics and anchors relative file paths."""
    return _finish(load_text(text, file=str(path), limits=limits), budget)
