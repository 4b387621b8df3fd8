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
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
from pathlib import Path
from typing import Any, Iterable

FIRST = ("trial", "key", "status", "target", "seed")
LAST = ("wall_s", "nspec_version", "spec_sha256", "worker", "finished_at", "error")


class StoreBusy(Exception):
    pass


def write_atomic(path: Path, text: str) -> None:
    from ..outputs import write_file

    write_file(path, text, sync=True)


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
        """Whether ``d`` is a results directory a sweep wrote (its sweep.json, rows/ or .lock)."""
        return (d / "sweep.json").is_file() or (d / "rows").is_dir() or (d / ".lock").is_file()

    def unlock(self) -> None:
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    # -- rows -----------------------------------------------------------------------
    def rows(self) -> dict[str, dict]:
        """Every stored row by key; an unreadable file (never written by us whole) is ignored."""
        out: dict[str, dict] = {}
        if not self.rows_dir.is_dir():
            return out
        for p in sorted(self.rows_dir.glob("*.json")):
            try:
                row = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if isinstance(row, dict) and row.get("key") == p.stem:
                out[p.stem] = row
        return out

    def put(self, row: dict) -> None:
        write_atomic(self.rows_dir / f"{row['key']}.json", json.dumps(row, sort_keys=False) + "\n")

    # -- the table ------------------------------------------------------------------
    def write_meta(self, meta: dict) -> None:
        write_atomic(self.dir / "sweep.json", json.dumps(meta, indent=1) + "\n")

    def meta(self) -> dict:
        try:
            return json.loads((self.dir / "sweep.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}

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
        write_atomic(self.dir / "results.csv", buf.getvalue())
        return n


def read_table(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a results.csv (or of RESULTS/results.csv), numbers as floats, empty cells as None."""
    p = Path(path)
    if p.is_dir():
        p = p / "results.csv"
    with open(p, newline="", encoding="utf-8") as f:
        out = []
        for raw in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in raw.items():
                if v == "":
                    row[k] = None
                    continue
                try:
                    row[k] = float(v) if k not in ("key", "spec_sha256", "nspec_version") else v
                except ValueError:
                    row[k] = v
            out.append(row)
    return out
