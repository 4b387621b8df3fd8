"""Reading and checking spec files: YAML with positions -> pydantic models -> semantic checks."""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pydantic import ValidationError

from .. import expr, files
from ..diagnostics import Diagnostic, NSpecError, SourceLoc
from .check import Checker, Facts
from .errors import from_validation_error
from .loader import _FLOAT_12, Limits, Loaded, Pos, load_file, load_text
from .models import Spec, finite

__all__ = ["LoadedSpec", "Spec", "check", "check_files", "load", "loads", "to_yaml", "Limits"]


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
    def root(self) -> Path:
        """The project root: the files the spec names must lie inside it."""
        return Path(self.source.root) if self.source.root else files.project_root(self.base_dir)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source.text.encode("utf-8")).hexdigest()

    def loc(self, path: tuple, key: bool = False):
        return self.source.loc(path, key=key)

    def to_yaml(self) -> str:
        """The spec as YAML text that loads to an equal spec (see :func:`to_yaml`)."""
        return to_yaml(self.spec)


def to_yaml(spec: Spec) -> str:
    """``spec`` written back as YAML: the keys it was given (defaults left out), in the schema's
    order, so that loading the text gives an equal spec. Comments are not kept."""
    return yaml_text(spec.model_dump(mode="json", by_alias=True, exclude_unset=True))


def yaml_text(data: dict) -> str:
    """Plain data as YAML text that the loader reads back to the same data: PyYAML's safe dump,
    with the strings the loader would read as numbers (YAML 1.2 floats such as ``1e3``) quoted."""
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    def text(dumper, value: str):
        style = "'" if _FLOAT_12.match(value) else None
        return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)

    Dumper.add_representer(str, text)
    return yaml.dump(data, Dumper=Dumper, sort_keys=False, allow_unicode=True, width=100)


def _params(raw) -> dict[str, float]:
    """Params that evaluate to numbers, in order (a param may use earlier ones), as floats.

    Bad ones are reported by the models: vectors and errors are left out here; a
    non-finite one (inf, NaN, an integer beyond float range) stays as inf or NaN,
    so that each field using it is NS218 too rather than an unknown name.
    """
    out: dict[str, float] = {}
    for name, value in (raw.items() if isinstance(raw, dict) else ()):
        if isinstance(value, bool):
            continue
        if isinstance(value, str):
            try:
                value = expr.constant(value, out)
            except expr.ExprError:
                continue
        if isinstance(value, float):
            out[name] = value
        elif isinstance(value, int):  # beyond float range: inf, never an OverflowError
            out[name] = finite(value) if finite(value) is not None else math.inf if value > 0 else -math.inf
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


def check_files(paths: list[str], root: str | os.PathLike | None = None, budget=None,
                kinds: dict[str, Callable[[Loaded], list[Diagnostic]]] | None = None
                ) -> tuple[list[LoadedSpec], list[Diagnostic], dict[str, str]]:
    """Read and check several files: the valid specs, every diagnostic, and the sources read.

    ``kinds`` maps a top-level key to the checker of files of another kind: a file whose
    mapping has that key (``nspec_experiment``) is checked by it instead of as a spec."""
    specs: list[LoadedSpec] = []
    diags: list[Diagnostic] = []
    sources: dict[str, str] = {}
    for f in paths:
        try:
            loaded = load_file(f, root=root)
        except NSpecError as e:
            diags.extend(e.diagnostics)
            continue
        sources[f] = loaded.text
        other = next((k for k in (kinds or {}) if k in loaded.data), None)
        if other is not None:
            diags.extend(kinds[other](loaded))
            continue
        ls, found = check(loaded, budget)
        diags.extend(found)
        if ls is not None:
            specs.append(ls)
    return specs, diags, sources


def _finish(loaded: Loaded, budget=None, python: bool = False) -> LoadedSpec:
    """The checked spec, or NSpecError; ``python``: its diagnostics point at Python lines."""
    result, diags = check(loaded, budget)
    if result is None:
        raise NSpecError(diags, site_sources(diags) if python else {loaded.file: loaded.text})
    return result


def load(path: str | os.PathLike, limits: Limits = Limits(), root: str | os.PathLike | None = None,
         budget=None) -> LoadedSpec:
    """Read and check a spec file; raises NSpecError carrying every diagnostic.

    Files the spec names must lie inside ``root`` (default: the nearest folder above
    the spec holding pyproject.toml, nspec.toml or .git, else the spec's folder); ``budget``:
    the memory budget (an nspec.budget.Budget; None: the default)."""
    return _finish(load_file(path, limits, root=root), budget)


def loads(text: str | bytes | dict, path: str | None = None, limits: Limits = Limits(),
          root: str | os.PathLike | None = None, budget=None) -> LoadedSpec:
    """Check spec text (or a dict of plain data); ``path`` names it in diagnostics and anchors relative paths.

    A dict is written out as YAML first, so it passes exactly the checks a file does; its
    diagnostics point at the Python line that called ``loads`` and name the dict path
    (``ensembles.a.n_neurons``). Its name is ``<dict>`` unless ``path`` is given.
    """
    if isinstance(text, dict):
        loaded = loaded_dict(text, path or "<dict>", {(): call_site()}, limits)
    elif isinstance(text, (str, bytes, bytearray)):
        loaded = load_text(text, file=str(path or "<string>"), limits=limits)
    else:
        raise NSpecError([Diagnostic("NS108", f"a spec is text or a dict, not a {type(text).__name__}",
                                     call_site(), notes=("pass the YAML text, or a dict of plain data",))])
    if root is not None:
        loaded.root = str(Path(root).resolve())
    return _finish(loaded, budget, python=isinstance(text, dict))


def call_site() -> SourceLoc | None:
    """Where the first frame outside nspec is (the user's call): file, line and column."""
    frame = sys._getframe(1)
    while frame is not None and frame.f_globals.get("__name__", "").partition(".")[0] == "nspec":
        frame = frame.f_back
    if frame is None:
        return None
    at = inspect.getframeinfo(frame, context=0).positions  # the call expression, from its first line
    # No end column: a diagnostic inside a value (an expression's column) must not shift into Python text.
    return SourceLoc(frame.f_code.co_filename, at.lineno or frame.f_lineno, (at.col_offset or 0) + 1)


def site_sources(diags: list[Diagnostic]) -> dict[str, str]:
    """The Python source of each file the diagnostics point into, for their caret lines (from
    linecache, which also holds notebook cells that are not files)."""
    import linecache

    out = {}
    for f in {d.loc.file for d in diags if d.loc}:
        text = "".join(linecache.getlines(f))
        if text:
            out[f] = text
    return out


def loaded_dict(data: dict, name: str, sites: dict[tuple, SourceLoc | None], limits: Limits = Limits()) -> Loaded:
    """A dict of plain data loaded as a file would be (through its YAML text), with every position
    moved to the Python call site of the nearest enclosing path in ``sites`` (``()`` for the rest)."""
    here = sites.get(()) or SourceLoc(name, 1, 1)
    try:
        loaded = load_text(_dict_text(data, name, here), file=name, limits=limits)
    except NSpecError as e:  # a limit met while reading the text: at the call too
        diags = [dataclasses.replace(d, loc=here) if d.loc and d.loc.file == name else d for d in e.diagnostics]
        raise NSpecError(diags, site_sources(diags)) from None

    def site(path: tuple) -> SourceLoc:
        for i in range(len(path), 0, -1):
            if sites.get(path[:i]) is not None:
                return sites[path[:i]]
        return here

    loaded.positions = {p: Pos(site(p), site(p), False) for p in loaded.positions}
    return loaded


def _plain(value):
    """Python data as YAML's plain types: tuples as lists, numpy arrays and scalars as their values."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        return value.tolist()
    return value


def _dict_text(data: dict, path: str, loc: SourceLoc | None = None) -> str:
    import yaml

    try:
        return yaml_text(_plain(data))
    except (yaml.YAMLError, RecursionError, TypeError, ValueError) as e:
        kind = "nested too deeply" if isinstance(e, RecursionError) else str(e).split("\n")[0][:120]
        raise NSpecError([Diagnostic("NS112", f"{path}: the dict is not plain data ({kind})", loc,
                                     notes=("use str, int, float, bool, None, lists and dicts only",))]) from None
