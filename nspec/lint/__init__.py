"""``nspec lint``: will this spec work? Rules that predict accuracy and fit before anything runs.

Each rule has a stable code (``W1xx``), a name and a docs entry (docs/lint.md).
A rule gets a :class:`Context` holding the checked spec, its IR after the NEF
build, and each ensemble's eval points, and yields diagnostics. Findings on a
line carrying ``# nspec: ignore`` (all rules) or ``# nspec: ignore[W101,W108]``
are suppressed. Settings come from ``[tool.nspec.lint]`` in pyproject.toml or
``[lint]`` in nspec.toml (the nearest one above the spec), then the command line.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator

from .. import files
from ..diagnostics import Diagnostic, NSpecError, Severity, SourceLoc
from ..schema import LoadedSpec

SUPPRESS = re.compile(r"#\s*nspec:\s*ignore(?:\[([A-Z0-9,\s]+)\])?")


@dataclass(frozen=True)
class Settings:
    select: frozenset[str] | None = None  # None: every rule
    ignore: frozenset[str] = frozenset()
    max_rmse: float = 0.05  # W101 threshold, in the units of the decoded value
    min_rate: float = 50.0  # W104: below this spiking neurons barely fire
    max_quantisation: float = 0.05  # W105, W112: relative error of Loihi's snapped rates
    targets: frozenset[str] = frozenset()  # lint for these targets too, beside those the spec configures

    def enabled(self, code: str) -> bool:
        return (self.select is None or code in self.select) and code not in self.ignore


@dataclass(frozen=True)
class Rule:
    code: str
    name: str
    summary: str
    check: Callable[["Context"], Iterable[Diagnostic]]


RULES: dict[str, Rule] = {}


def rule(code: str, name: str, summary: str):
    def register(fn):
        RULES[code] = Rule(code, name, summary, fn)
        return fn

    return register


@dataclass
class Context:
    ls: LoadedSpec
    settings: Settings
    graph: object = None  # the IR after the NEF build (cpu pipeline, without pruning)
    points: dict = field(default_factory=dict)  # ensemble name -> nef_build.Built
    cache: object = None  # the decoder cache the build used
    memo: dict = field(default_factory=dict)  # values several rules derive (input bounds), computed once

    def for_target(self, name: str) -> bool:
        """Whether the spec is linted for target ``name``: it configures it (``targets: NAME: ...``), or the
        lint was asked (``nspec lint --target NAME``)."""
        return name in self.ls.spec.targets.model_fields_set or name in self.settings.targets

    def warn(self, code: str, message: str, path: tuple, *notes: str) -> Diagnostic:
        from ..schema.errors import dotted

        return Diagnostic(code, message, self.ls.loc(path, key=len(path) == 2), dotted(path), tuple(notes),
                          Severity.WARNING)


def load_settings(start: Path) -> Settings:
    """Settings from the nearest pyproject.toml ([tool.nspec.lint]) or nspec.toml ([lint]).

    A file that is not valid TOML, or a lint table with an unknown key or a value of
    the wrong type, is an NS307 error at its line (never silently ignored).
    """
    for d in [start, *start.parents]:
        for name, keys in (("nspec.toml", ("lint",)), ("pyproject.toml", ("tool", "nspec", "lint"))):
            f = d / name
            if not f.is_file():
                continue
            try:
                text = files.read_text(f)
            except files.FileProblem as e:  # not a regular UTF-8 file: named, never echoed
                raise _config_error(e.message, SourceLoc(str(f), 1, 1), "", *e.notes) from None
            try:
                table = tomllib.loads(text)
            except tomllib.TOMLDecodeError as e:
                where = re.search(r"line (\d+), column (\d+)", str(e))
                loc = SourceLoc(str(f), int(where[1]), int(where[2])) if where else SourceLoc(str(f), 1, 1)
                raise _config_error(f"{f.name} is not valid TOML: {str(e).split(' (at')[0]}", loc, text) from None
            for k in keys:
                table = table.get(k, {}) if isinstance(table, dict) else {}
            if table:
                return settings_from(table, str(f), text)
    return Settings()


NUMBERS = ("max_rmse", "min_rate", "max_quantisation")


def _config_error(message: str, loc: SourceLoc | None, text: str, *notes: str | None) -> NSpecError:
    d = Diagnostic("NS307", message, loc, notes=tuple(n for n in notes if n))
    return NSpecError([d], {loc.file: text} if loc else {})


def _key_loc(file: str | None, text: str, key: str) -> SourceLoc | None:
    """Where ``key = ...`` is set in the file (the last such line: the lint table comes late in pyproject)."""
    if file is None:
        return None
    hits = [i for i, line in enumerate(text.splitlines(), 1) if re.match(rf"\s*{re.escape(key)}\s*=", line)]
    if not hits:
        return SourceLoc(file, 1, 1)
    line = text.splitlines()[hits[-1] - 1]
    return SourceLoc(file, hits[-1], len(line) - len(line.lstrip()) + 1)


def settings_from(table: dict, file: str | None = None, text: str = "") -> Settings:
    """Settings from a lint table; raises NSpecError (NS307) at the bad key."""
    from ..diagnostics import did_you_mean, one_of

    s = Settings()
    known = {r.code for r in iter_rules()}
    spellings = {k: k for k in ("select", "ignore", *NUMBERS)} | {k.replace("_", "-"): k for k in NUMBERS}
    for spelled, value in table.items():
        loc = _key_loc(file, text, spelled)
        key = spellings.get(spelled)
        if key is None:
            raise _config_error(f"unknown lint setting '{spelled}'", loc, text, did_you_mean(spelled, spellings),
                                one_of(spellings))
        if key in ("select", "ignore"):
            if not isinstance(value, list) or not all(isinstance(c, str) for c in value):
                raise _config_error(f"'{spelled}' must be a list of rule codes, e.g. [\"W101\"]", loc, text)
            bad = [c for c in value if c not in known]
            if bad:
                raise _config_error(f"'{spelled}' names unknown rule '{bad[0]}'", loc, text,
                                    did_you_mean(bad[0], known), one_of(known))
            s = replace(s, **{key: frozenset(value)})
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise _config_error(f"'{spelled}' must be a finite number > 0, not {str(value)[:40]!r}", loc, text)
            s = replace(s, **{key: float(value)})
    return s


def suppressed(text: str) -> dict[int, frozenset[str] | None]:
    """Line -> codes ignored on it (None: every code)."""
    out: dict[int, frozenset[str] | None] = {}
    for i, line in enumerate(text.splitlines(), start=1):
        m = SUPPRESS.search(line)
        if m:
            out[i] = frozenset(c.strip() for c in m.group(1).split(",")) if m.group(1) else None
    return out


def build_context(ls: LoadedSpec, settings: Settings) -> Context:
    from ..lower import lower
    from ..nef.cache import DecoderCache
    from ..passes import Context as PassContext
    from ..passes import nef_build, run_pipeline

    from ..ir import Ensemble

    ctx = Context(ls, settings)
    sources = {ls.source.file: ls.source.text}
    seeded = run_pipeline(lower(ls), ["seed"], PassContext(source=sources))
    for o in seeded.of_type(Ensemble):  # the same draws the NEF build makes
        ctx.points[o.name] = nef_build.build_ensemble(o, seeded.dt)[1]
    ctx.cache = DecoderCache()
    ctx.graph = nef_build.run(seeded, PassContext(cache=ctx.cache, source=sources))
    return ctx


def lint_spec(ls: LoadedSpec, settings: Settings) -> list[Diagnostic]:
    from . import rules  # noqa: F401  (registers the rules)

    ctx = build_context(ls, settings)
    quiet = suppressed(ls.source.text)
    out: list[Diagnostic] = []
    for code in sorted(RULES):
        if not settings.enabled(code):
            continue
        for d in RULES[code].check(ctx):
            ignored = quiet.get(d.loc.line if d.loc else -1, frozenset())
            if ignored is None or d.code in ignored:
                continue
            out.append(d)
    return out


def lint_files(paths: list[str], settings: Settings | None = None, root=None, budget=None, kinds=None
               ) -> tuple[list[Diagnostic], dict[str, str]]:
    """Validate (within the memory ``budget``, an nspec.budget.Budget), then lint, every file; returns all
    diagnostics and the sources read. ``kinds``: checkers of other files, as for check_files."""
    from ..schema import check_files

    specs, diags, sources = check_files(paths, root=root, budget=budget, kinds=kinds)
    for ls in specs:
        try:
            diags.extend(lint_spec(ls, settings or load_settings(ls.base_dir.resolve())))
        except NSpecError as e:
            diags.extend(e.diagnostics)
    return diags, sources


def iter_rules() -> Iterator[Rule]:
    from . import rules  # noqa: F401

    return iter(sorted(RULES.values(), key=lambda r: r.code))


__all__ = ["RULES", "Rule", "Settings", "lint_files", "lint_spec", "load_settings", "iter_rules"]
