"""Located diagnostics: stable codes, source locations, rendering.

Every user-facing problem nspec finds is a :class:`Diagnostic` with a stable
code from :data:`CODES`, a severity, a message, the dotted path of the object
it is about (``ensembles.steer.n_neurons``) and, where known, a
:class:`SourceLoc` into the spec file. Renderers turn lists of diagnostics into
text (with the source line and a caret), JSON or SARIF 2.1.0. The source line
comes from the texts the caller holds, else from a bounded prefix of a regular
file (never a FIFO or device, never a whole large file).

Code ranges: NS1xx schema (file, YAML, structure), NS2xx semantics, NS3xx
lowering and passes, NS4xx targets and hardware fit, NS5xx robots, W... lint.
"""

from __future__ import annotations

import difflib
import json
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Iterable, Sequence

# Stable codes and their one-line titles. Codes are never reused or renumbered.
CODES: dict[str, str] = {
    # NS1xx: reading the file and its structure
    "NS100": "file cannot be read",
    "NS101": "file is not valid UTF-8",
    "NS102": "YAML syntax error",
    "NS103": "duplicate key",
    "NS104": "too many YAML alias expansions",
    "NS105": "file too large",
    "NS106": "nesting too deep",
    "NS107": "too many YAML nodes",
    "NS108": "document is not a single mapping",
    "NS109": "unsupported YAML feature",
    "NS110": "unknown key",
    "NS111": "missing required key",
    "NS112": "wrong type",
    "NS113": "invalid choice",
    "NS114": "value out of range",
    "NS115": "unsupported format version",
    "NS116": "malformed reference",
    "NS117": "invalid value",
    # NS12x: where nspec writes and what it reads
    "NS120": "output location refused",
    "NS121": "output name not allowed",
    "NS122": "output path leaves the output folder",
    "NS123": "output cannot be written",
    "NS125": "file outside the project root",
    "NS126": "not a regular file",
    "NS127": "named file is not of the expected kind",
    # NS2xx: meaning
    "NS201": "unknown reference",
    "NS202": "duplicate name",
    "NS203": "slice out of range",
    "NS204": "dimension mismatch",
    "NS205": "loop without a synapse",
    "NS206": "learning error has the wrong size",
    "NS207": "firing rate out of range for the neuron type",
    "NS208": "intercepts out of range",
    "NS209": "invalid connection endpoint",
    "NS210": "array file problem",
    "NS211": "invalid distribution",
    "NS212": "layer shape error",
    "NS213": "invalid learning rule use",
    "NS214": "invalid solver use",
    "NS215": "invalid input projection",
    "NS216": "unknown name in a numeric field",
    "NS217": "input shape unknown",
    "NS218": "value is not finite",
    "NS219": "function is not finite at a point it is evaluated at",
    "NS220": "param shadows a reserved name",
    "NS221": "numeric value out of the range the model can compute",
    "NS222": "a run produced a non-finite value",
    # NS23x: the expression language
    "NS230": "expression syntax error",
    "NS231": "construct not allowed in expressions",
    "NS232": "unknown name in expression",
    "NS233": "unknown function in expression",
    "NS234": "expression exceeds a size bound",
    "NS235": "expression cannot be evaluated",
    "NS236": "function called with the wrong arguments",
    # NS24x: experiment files
    "NS240": "unknown override path",
    "NS241": "invalid sweep",
    "NS242": "unknown metric",
    # NS3xx: lowering and passes
    "NS300": "internal IR verification failure",
    "NS301": "decoder solve failed",
    "NS302": "artifact problem",
    "NS303": "training data problem",
    "NS304": "layer weights problem",
    "NS305": "decoder cache cannot be used (warning)",
    "NS306": "results file problem",
    "NS307": "lint configuration problem",
    # NS4xx: targets and hardware fit
    "NS400": "unknown target",
    "NS401": "feature not supported by the target",
    "NS402": "model does not fit the hardware",
    "NS403": "hardware profile problem",
    "NS404": "allocation failed",
    # NS5xx: robots
    "NS500": "MJCF problem",
    "NS501": "unknown robot name",
    "NS502": "unknown task or controller",
    "NS503": "simulation unstable",
}


class Severity(StrEnum):
    ERROR = "error"
    WARNING = "warning"
    NOTE = "note"


@dataclass(frozen=True, slots=True)
class SourceLoc:
    """A position in a source file; line and col are 1-based."""

    file: str
    line: int
    col: int
    end_line: int | None = None
    end_col: int | None = None

    def shifted(self, cols: int) -> "SourceLoc":
        """The same place moved right by ``cols`` columns (inside a scalar)."""
        return SourceLoc(self.file, self.line, self.col + cols)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


@dataclass(frozen=True, slots=True)
class Diagnostic:
    code: str
    message: str
    loc: SourceLoc | None = None
    path: str | None = None
    notes: tuple[str, ...] = ()
    severity: Severity = Severity.ERROR

    def __post_init__(self) -> None:
        if self.code not in CODES and not self.code.startswith("W"):
            raise ValueError(f"unregistered diagnostic code {self.code!r}")

    @property
    def is_error(self) -> bool:
        return self.severity == Severity.ERROR


class NSpecError(Exception):
    """Raised by the Python API when a spec has errors; carries them all."""

    def __init__(self, diagnostics: Sequence[Diagnostic], sources: dict[str, str] | None = None):
        self.diagnostics = list(diagnostics)
        self.sources = sources or {}
        super().__init__(render_text(self.diagnostics, self.sources, color=False))

    @property
    def codes(self) -> list[str]:
        return [d.code for d in self.diagnostics]


def did_you_mean(word: str, options: Iterable[str]) -> str | None:
    """A 'did you mean ...?' note for a misspelt name, or None."""
    matches = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f"did you mean '{matches[0]}'?" if matches else None


def one_of(options: Iterable[str]) -> str:
    """A note listing the valid choices."""
    opts = sorted(str(o) for o in options)
    if not opts:
        return "nothing is defined that could be used here"
    return "valid: " + ", ".join(opts)


# --------------------------------------------------------------------------- text


_SOURCE_PREFIX = 8 * 1024 * 1024  # bytes of a file read to show its line (the spec size limit)


def _source_line(sources: dict[str, str], loc: SourceLoc) -> str | None:
    text = sources.get(loc.file)
    if text is None:
        from .files import read_prefix  # a bounded read of a regular file only: never blocks, never reads 1 GiB

        data = read_prefix(loc.file, _SOURCE_PREFIX)
        if data is None:
            return None
        text = data.decode("utf-8", "replace")
        sources[loc.file] = text
    lines = text.splitlines()
    if 1 <= loc.line <= len(lines):
        return lines[loc.line - 1]
    return None


def render_one(d: Diagnostic, sources: dict[str, str], color: bool = False) -> str:
    red, yellow, cyan, bold, reset = (
        ("\033[31m", "\033[33m", "\033[36m", "\033[1m", "\033[0m") if color else ("",) * 5
    )
    sev_color = red if d.severity == Severity.ERROR else yellow if d.severity == Severity.WARNING else cyan
    where = f"{d.loc}: " if d.loc else ""
    label = "" if d.severity == Severity.ERROR else f" ({d.severity})"
    head = f"{bold}{where}{sev_color}{d.code}{label}{reset}{bold} {d.message}{reset}"
    if d.path:
        head += f" [{d.path}]"
    out = [head]
    if d.loc:
        src = _source_line(sources, d.loc)
        if src is not None:
            out.append(f"  {d.loc.line:>4} | {src}")
            width = 1
            if d.loc.end_line == d.loc.line and d.loc.end_col and d.loc.end_col > d.loc.col:
                width = d.loc.end_col - d.loc.col
            out.append("       | " + " " * (d.loc.col - 1) + sev_color + "^" + "~" * (width - 1) + reset)
    for note in d.notes:
        out.append(f"       = {note}")
    return "\n".join(out)


def render_text(diags: Sequence[Diagnostic], sources: dict[str, str] | None = None, color: bool = False) -> str:
    sources = {} if sources is None else sources
    return "\n".join(render_one(d, sources, color) for d in diags)


# --------------------------------------------------------------------------- JSON / SARIF


def to_dict(d: Diagnostic) -> dict:
    out: dict = {"code": d.code, "severity": str(d.severity), "message": d.message}
    if d.path:
        out["path"] = d.path
    if d.loc:
        out.update(file=d.loc.file, line=d.loc.line, col=d.loc.col)
    if d.notes:
        out["notes"] = list(d.notes)
    return out


def render_json(diags: Sequence[Diagnostic], files: Sequence[str] = ()) -> str:
    return json.dumps(
        {"files": list(files), "diagnostics": [to_dict(d) for d in diags]}, indent=2
    )


def render_sarif(diags: Sequence[Diagnostic], tool_version: str, titles: dict[str, str] | None = None) -> str:
    used = sorted({d.code for d in diags})
    titles = {**CODES, **(titles or {})}
    rules = [
        {"id": code, "shortDescription": {"text": titles.get(code, code)}} for code in used
    ]
    level = {Severity.ERROR: "error", Severity.WARNING: "warning", Severity.NOTE: "note"}
    results = []
    for d in diags:
        text = d.message + (f" [{d.path}]" if d.path else "")
        if d.notes:
            text += " (" + "; ".join(d.notes) + ")"
        r: dict = {
            "ruleId": d.code,
            "ruleIndex": used.index(d.code),
            "level": level[d.severity],
            "message": {"text": text},
        }
        if d.loc:
            r["locations"] = [
                {
                    "physicalLocation": {
                        "artifactLocation": {"uri": Path(d.loc.file).as_posix()},
                        "region": {"startLine": d.loc.line, "startColumn": d.loc.col},
                    }
                }
            ]
        results.append(r)
    doc = {
        "$schema": "https://json.schemastore.org/sarif-2.1.0.json",
        "version": "2.1.0",
        "runs": [
            {
                "tool": {
                    "driver": {
                        "name": "nspec",
                        "version": tool_version,
                        "informationUri": "https://pypi.org/project/nspec/",
                        "rules": rules,
                    }
                },
                "results": results,
            }
        ],
    }
    return json.dumps(doc, indent=2)


def render_github(diags: Sequence[Diagnostic]) -> str:
    """GitHub Actions workflow commands: one annotation per diagnostic."""
    level = {Severity.ERROR: "error", Severity.WARNING: "warning", Severity.NOTE: "notice"}

    def esc(text: str) -> str:
        return text.replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")

    lines = []
    for d in diags:
        where = f" file={d.loc.file},line={d.loc.line},col={d.loc.col}," if d.loc else " "
        msg = d.message + (f" [{d.path}]" if d.path else "") + "".join(f"; {n}" for n in d.notes)
        lines.append(f"::{level[d.severity]}{where}title={d.code}::{esc(msg)}".replace(" ,title", " title"))
    return "\n".join(lines)


@dataclass
class Collector:
    """Accumulates diagnostics during a check so that all are reported at once."""

    diagnostics: list[Diagnostic] = field(default_factory=list)

    def add(self, code: str, message: str, loc: SourceLoc | None = None, path: str | None = None,
            notes: Iterable[str | None] = (), severity: Severity = Severity.ERROR) -> None:
        self.diagnostics.append(
            Diagnostic(code, message, loc, path, tuple(n for n in notes if n), severity)
        )

    @property
    def has_errors(self) -> bool:
        return any(d.is_error for d in self.diagnostics)
