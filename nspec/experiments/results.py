"""The results directory of a sweep.

    RESULTS/
      rows/<key>.json   one file per finished trial (ok or failed), the source of truth
      results.csv       the table, one row per trial of the experiment, in trial order
      sweep.json        what the columns are: swept parameters, metrics, targets
      .lock             held while a sweep writes here

Every file is written to a temporary file in the same directory, flushed to
disk and renamed into place, so a reader (or a rerun after a crash) sees each
file whole or not at all. A row is keyed by its trial's key, so a trial that
runs twice (a worker died after finishing) still leaves one row.

Reading treats the files as untrusted (edited, truncated, copied from
elsewhere): only regular files of bounded size are read; a row file or
sweep.json that is not what nspec writes is skipped with an NS306 warning
naming it (:attr:`Store.warnings`); a results.csv that cannot be read is an
NS306 error at its line, and a line of the wrong width is skipped with a warning.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
from pathlib import Path
from typing import Any, Iterable

from ..diagnostics import Diagnostic, NSpecError, Severity, SourceLoc
from ..outputs import write_file

FIRST = ("trial", "key", "status", "target", "seed")
STATUSES = ("ok", "failed")
MAX_ROW_BYTES = 16 << 20
MAX_TABLE_BYTES = 1 << 30
LAST = ("wall_s", "nspec_version", "spec_sha256", "worker", "finished_at", "error")


class StoreBusy(Exception):
    pass


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


class Store:
    def __init__(self, directory: str | os.PathLike):
        self.dir = Path(directory)
        self.rows_dir = self.dir / "rows"
        self._lock = None
        self.warnings: list[Diagnostic] = []  # files skipped while reading

    def _read_json(self, directory: Path, name: str, what: str) -> Any:
        """The JSON of a file we wrote, or None (with a warning) if it is not readable JSON."""
        from ..artifact_manifest import read_json

        try:
            return read_json(directory, name, MAX_ROW_BYTES, code="NS306", note=what)
        except NSpecError as e:
            self.warnings.extend(_warning(d) for d in e.diagnostics)
            return None

    def _skip(self, path: Path, message: str, what: str) -> None:
        self.warnings.append(Diagnostic("NS306", f"{path}: {message}", notes=(what,), severity=Severity.WARNING))

    # -- locking ------------------------------------------------------------------
    def lock(self) -> None:
        from ..outputs import claim_dir, fail

        claim_dir(self.dir, self.recognised, "sweep results")  # never into a folder of other files

        try:  # O_NOFOLLOW: a .lock symlink is neither followed nor truncated
            f = os.fdopen(os.open(self.dir / ".lock", os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o666), "w")
        except OSError as e:
            raise fail("NS123", f"cannot lock {self.dir / '.lock'}: {e.strerror or e}",
                       "it must be a regular file in a writable folder") from None
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            raise StoreBusy(f"another sweep is writing to {self.dir}") from None
        self._lock = f

    @staticmethod
    def recognised(d: Path) -> bool:
        """Whether ``d`` is a results directory a sweep wrote: its sweep.json, or the .lock a sweep takes
        before writing it (a folder that merely holds a rows/ folder may be the user's)."""
        return any(p.is_file() and not p.is_symlink() for p in (d / "sweep.json", d / ".lock"))

    def unlock(self) -> None:
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    # -- rows -----------------------------------------------------------------------
    def rows(self) -> dict[str, dict]:
        """Every stored row by key; a file that is not a row of ours is skipped with a warning."""
        out: dict[str, dict] = {}
        if not self.rows_dir.is_dir():
            return out
        what = "the row is ignored; its trial runs again in the next sweep"
        for p in sorted(self.rows_dir.glob("*.json")):
            row = self._read_json(self.rows_dir, p.name, what)
            if row is None:
                continue
            if not isinstance(row, dict) or row.get("key") != p.stem or row.get("status") not in STATUSES:
                self._skip(p, "is not a result row (an object with this file's key and a status ok or failed)",
                           what)
                continue
            out[p.stem] = row
        return out

    def put(self, row: dict) -> None:
        write_file(self.rows_dir / f"{row['key']}.json", json.dumps(row, sort_keys=False) + "\n", sync=True)

    # -- the table ------------------------------------------------------------------
    def write_meta(self, meta: dict) -> None:
        write_file(self.dir / "sweep.json", json.dumps(meta, indent=1) + "\n", sync=True)

    def meta(self) -> dict:
        """sweep.json, or {} (with a warning) if it is missing or not what nspec writes."""
        if not os.path.lexists(self.dir / "sweep.json"):
            return {}
        what = "the columns are guessed from results.csv instead"
        meta = self._read_json(self.dir, "sweep.json", what)
        if meta is None:
            return {}
        lists = ("params", "metrics", "targets")
        if not isinstance(meta, dict) or not all(
                meta.get(k) is None or isinstance(meta[k], list) and all(isinstance(x, str) for x in meta[k])
                for k in lists):
            self._skip(self.dir / "sweep.json", "is not a sweep description (params, metrics: lists of names)",
                       what)
            return {}
        return meta

    def write_table(self, trials: Iterable, rows: dict[str, dict], params: list[str], metrics: list[str]) -> int:
        """results.csv: one line per trial that has a row, in trial order; returns the number of lines."""
        columns = [*FIRST, *params, *metrics, *LAST]
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(columns)
        n = 0
        for trial in trials:
            row = rows.get(trial.key)
            if row is None:
                continue
            row = {**row, "trial": trial.index}
            w.writerow([_cell(row.get(c)) for c in columns])
            n += 1
        write_file(self.dir / "results.csv", buf.getvalue(), sync=True)
        return n


def _warning(d: Diagnostic) -> Diagnostic:
    return Diagnostic(d.code, d.message, d.loc, d.path, d.notes, Severity.WARNING)


def read_table(path: str | os.PathLike, warnings: list[Diagnostic] | None = None) -> list[dict[str, Any]]:
    """Rows of a results.csv (or of RESULTS/results.csv), numbers as floats, empty cells as None.

    Raises NSpecError (NS306) if the file cannot be read as CSV; a line with the wrong
    number of cells is skipped and, if ``warnings`` is given, reported there.
    """
    from ..artifact_manifest import regular_file

    p = Path(path)
    if p.is_dir():
        p = p / "results.csv"
    what = "rerun the sweep to write it again"
    raw = regular_file(p.parent, p.name, MAX_TABLE_BYTES, code="NS306", note=what).read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _table_error(p, raw.count(b"\n", 0, e.start) + 1, "is not UTF-8 text", what, echo=False) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    out = []
    try:
        header = next(reader, None)
        if not header or "key" not in header or "status" not in header:
            raise _table_error(p, 1, "has no header line naming the columns (key, status, ...)", what, echo=False)
        for cells in reader:
            if len(cells) != len(header):
                if warnings is not None and cells:
                    warnings.append(_warning(_table_error(p, reader.line_num, f"has {len(cells)} cells where the "
                                                          f"header names {len(header)}; the line is skipped",
                                                          what).diagnostics[0]))
                continue
            out.append({k: _value(k, v) for k, v in zip(header, cells)})
    except csv.Error as e:
        raise _table_error(p, reader.line_num, f"is not valid CSV ({e})", what) from None
    return out


def _value(column: str, cell: str) -> Any:
    if cell == "":
        return None
    if column in ("key", "spec_sha256", "nspec_version"):
        return cell
    try:
        return float(cell)
    except ValueError:
        return cell


def _table_error(path: Path, line: int, message: str, note: str, echo: bool = True) -> NSpecError:
    """NS306 at a line of a results table; echo=False (a file that may be no table at all) names it only."""
    if not echo:
        return NSpecError([Diagnostic("NS306", f"{path} (line {line}) {message}", notes=(note,))])
    return NSpecError([Diagnostic("NS306", f"{path.name} {message}", SourceLoc(str(path), max(line, 1), 1),
                                  notes=(note,))])
