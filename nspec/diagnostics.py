"""Located diagnostics: stable codes, source locations, rendering.

Every user-facing problem nspec finds is a :class:`Diagnostic` with a stable
code from :data:`CODES`, a severity, a message, the dotted path of the object
it is about (``ensembles.steer.n_neurons``) and, where known, a
:class:`SourceLoc` into the spec file. Renderers turn lists of diagnostics into
text (with the source line and a caret), JSON or SARIF 2.1.0. The source line
comes from the texts the caller holds, else from a bounded prefix of a regular
file (never a FIFO or device, never a whole large file).

Output stays small whatever the input: every renderer shows at most
:data:`MAX_PER_FILE` diagnostics per file and then says how many it left out
(text: one line per file; JSON: ``not_shown``; SARIF: the run's
``properties.notShown``), and an echoed source line is cut to a window of
:data:`MAX_LINE_WIDTH` characters around the caret. Only a regular file of at
most :data:`MAX_SOURCE_BYTES` is read to echo a line.

Code ranges: NS1xx schema (file, YAML, structure), NS2xx semantics, NS3xx
lowering and passes, NS4xx targets and hardware fit, NS5xx robots, W... lint.
"""

from __future__ import annotations

import difflib
import functools
import json
import os
import stat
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
    "NS243": "confidence interval from fewer than 5 seeds (warning)",
    "NS244": "no confidence interval: a single seed (warning)",
    # NS245-NS249: neuron-level connections and probes, learned weights
    "NS245": "'.neurons' where it cannot be used",
    "NS246": "function on a connection from neurons",
    "NS247": "learning on a neuron-level connection not supported",
    "NS248": "initial learned weights do not fit the connection",
    "NS249": "probe kind not available for neurons",
    "NS255": "unknown synapse kind",
    "NS256": "invalid synapse parameters",
    "NS257": "synapse kind not allowed here",
    "NS260": "camera frame rate out of range",
    # NS3xx: lowering and passes
    "NS300": "internal IR verification failure",
    "NS301": "decoder solve failed",
    "NS302": "artifact problem",
    "NS303": "training data problem",
    "NS304": "layer weights problem",
    "NS305": "decoder cache cannot be used (warning)",
    "NS306": "results file problem",
    "NS307": "lint configuration problem",
    "NS310": "a loihi pass runs before a pass it requires",
    # NS4xx: targets and hardware fit
    "NS400": "unknown target",
    "NS401": "feature not supported by the target",
    "NS402": "model does not fit the hardware",
    "NS403": "hardware profile problem",
    "NS404": "allocation failed",
    "NS405": "memory estimate over the budget",
    "NS406": "too many steps",
    "NS407": "work limited to a budget",
    "NS410": "host input of the wrong shape or type",
    "NS411": "host input not finite",
    "NS420": "figure reference does not fit its probe",
    "NS425": "probe sample_every is not a whole number of steps",
    "NS426": "band-limited noise band or period out of range",
    "NS427": "connection weights not readable on this target",
    "NS428": "unknown connection",
    "NS429": "no learned weights to save",
    "NS430": "unknown target option",
    "NS431": "invalid target option value",
    "NS432": "unknown pass",
    "NS433": "pass not in the target's pipeline, or out of its order",
    "NS434": "pipeline leaves out a pass the target needs",
    "NS440": "object placed on the host instead of the chip (info)",
    "NS441": "object the chip cannot run, with strict placement",
    "NS442": "on_host names no ensemble or layer of the spec",
    "NS443": "nothing placed on the chip (warning; with strict placement, an error)",
    "NS450": "not a cost report",
    "NS460": "model file cannot be read",
    "NS461": "unsupported operation in an imported model",
    "NS462": "imported layer cannot be expressed in nspec",
    "NS463": "imported graph is not a chain of layers",
    "NS464": "import destination conflict",
    "NS465": "part of the spec cannot be expressed in NIR",
    "NS466": "NIR mapping approximates the spec",
    "NS467": "NIR dialect assumed on import (note)",
    "NS485": "compiled torch step cache cannot be used",
    # NS5xx: robots
    "NS500": "MJCF problem",
    "NS501": "unknown robot name",
    "NS502": "unknown task or controller",
    "NS503": "simulation unstable",
    "NS504": "network input the closed loop cannot feed",
}


# The CLI's exit codes: ok, findings (errors in a spec, a failed run), usage error, a bug in nspec.
EXIT_OK, EXIT_FINDINGS, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


class UsageError(Exception):
    """A command used wrongly (a bad flag, a missing file argument): exit code 2, the message and the usage."""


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


MAX_PER_FILE = 100  # diagnostics shown per file; the rest are counted
MAX_LINE_WIDTH = 200  # characters of an echoed source line, around the caret
MAX_SOURCE_BYTES = 8 * 1024 * 1024  # a larger file (or one that is not a regular file) is not echoed


def _read_source(file: str) -> str | None:
    try:
        st = os.stat(file)
        if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_SOURCE_BYTES:
            return None
        return Path(file).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError, ValueError):
        return None


@functools.lru_cache(maxsize=8)
def _lines(text: str) -> list[str]:
    return text.splitlines()


def _source_line(sources: dict[str, str], loc: SourceLoc) -> str | None:
    text = sources.get(loc.file)
    if text is None:
        text = _read_source(loc.file)
        if text is None:
            return None
        sources[loc.file] = text
    lines = _lines(text)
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
            width = 1
            if d.loc.end_line == d.loc.line and d.loc.end_col and d.loc.end_col > d.loc.col:
                width = d.loc.end_col - d.loc.col
            src, col, width = clip_line(src, d.loc.col, width)
            out.append(f"  {d.loc.line:>4} | {src}")
            out.append("       | " + " " * (col - 1) + sev_color + "^" + "~" * (width - 1) + reset)
    for note in d.notes:
        out.append(f"       = {note}")
    return "\n".join(out)


def clip_line(src: str, col: int, width: int = 1) -> tuple[str, int, int]:
    """A source line cut to MAX_LINE_WIDTH characters around column ``col`` (1-based), with '...'
    where text was cut; returns (line, caret column, caret width) in the cut line."""
    if len(src) <= MAX_LINE_WIDTH:
        return src, col, width
    start = min(max(0, col - 1 - MAX_LINE_WIDTH // 2), len(src) - MAX_LINE_WIDTH)
    start = max(start, 0)
    end = start + MAX_LINE_WIDTH
    head, tail = ("..." if start > 0 else ""), ("..." if end < len(src) else "")
    col = col - start + len(head)
    width = max(1, min(width, MAX_LINE_WIDTH - (col - 1 - len(head))))
    return head + src[start:end] + tail, col, width


def capped(diags: Sequence[Diagnostic], limit: int = MAX_PER_FILE) -> tuple[list[Diagnostic], dict[str, int]]:
    """The first ``limit`` diagnostics of each file (those without a file count as one), in order,
    and how many were left out per file."""
    seen: dict[str, int] = {}
    kept: list[Diagnostic] = []
    for d in diags:
        key = d.loc.file if d.loc else ""
        seen[key] = seen.get(key, 0) + 1
        if seen[key] <= limit:
            kept.append(d)
    return kept, {k: n - limit for k, n in seen.items() if n > limit}


def _not_shown_line(file: str, n: int) -> str:
    return f"{n} more diagnostic(s) not shown" + (f" in {file}" if file else "")


def render_text(diags: Sequence[Diagnostic], sources: dict[str, str] | None = None, color: bool = False) -> str:
    sources = {} if sources is None else sources
    kept, dropped = capped(diags)
    return "\n".join([*(render_one(d, sources, color) for d in kept),
                      *(_not_shown_line(f, n) for f, n in dropped.items())])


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
    kept, dropped = capped(diags)
    doc: dict = {"files": list(files), "diagnostics": [to_dict(d) for d in kept]}
    if dropped:
        doc["not_shown"] = dropped  # file ("" for none) -> how many diagnostics were left out
    return json.dumps(doc, indent=2)


def render_sarif(diags: Sequence[Diagnostic], tool_version: str, titles: dict[str, str] | None = None) -> str:
    diags, dropped = capped(diags)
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
                **({"properties": {"notShown": sum(dropped.values())}} if dropped else {}),
            }
        ],
    }
    return json.dumps(doc, indent=2)


def render_github(diags: Sequence[Diagnostic]) -> str:
    """GitHub Actions workflow commands: one annotation per diagnostic."""
    level = {Severity.ERROR: "error", Severity.WARNING: "warning", Severity.NOTE: "notice"}

    def esc(text: str) -> str:
        return text.replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")

    diags, dropped = capped(diags)
    lines = []
    for d in diags:
        where = f" file={d.loc.file},line={d.loc.line},col={d.loc.col}," if d.loc else " "
        msg = d.message + (f" [{d.path}]" if d.path else "") + "".join(f"; {n}" for n in d.notes)
        lines.append(f"::{level[d.severity]}{where}title={d.code}::{esc(msg)}".replace(" ,title", " title"))
    lines.extend(f"::notice::{_not_shown_line(f, n)}" for f, n in dropped.items())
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
