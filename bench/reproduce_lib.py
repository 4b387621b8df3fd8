"""bench/reproduce.py's parts: its jobs and sections, records written whole, a section's lock, clearing a stale
output."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

# what a section's results depend on unless it names its own code (bench/freshness.py): all of nspec/ and specs/
CODE = ("nspec", "specs", "pyproject.toml")


@dataclass(frozen=True)
class Job:
    name: str
    argv: tuple[str, ...]  # run from the repository root; "{out}" is this job's output path
    estimate_s: float      # wall time on the idle 2-core machine
    output: str            # path under results/SECTION/: a folder (nspec run, sweep) or a file
    ok_codes: tuple[int, ...] = (0,)  # a bench exits 1 when a goal is missed: its numbers still stand

    def command(self, out: Path) -> list[str]:
        return [a.replace("{out}", str(out)) for a in self.argv]


@dataclass(frozen=True)
class Section:
    name: str
    what: str
    jobs: tuple[Job, ...] = field(default_factory=tuple)
    code: tuple[str, ...] = CODE


def write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(data, indent=1) + "\n")
    os.chmod(tmp, 0o644)  # mkstemp's 0600 would keep the record from other users
    os.replace(tmp, path)


def clear_stale(out: Path) -> None:
    """Remove a stale output of an nspec command (a run's folder, a sweep's results), never anything else."""
    if out.is_file():
        out.unlink()
    elif out.is_dir() and any((out / m).exists() for m in (".nspec-run.json", "sweep.json", "rows")):
        shutil.rmtree(out)


def lock(path: Path) -> Path | None:
    """The lock file ``path`` (results/SECTION/.lock) holding this process's id, or None if a live process
    holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(path.read_text().strip() or 0)
                os.kill(pid, 0)
                return None  # alive
            except (ValueError, ProcessLookupError, FileNotFoundError):
                path.unlink(missing_ok=True)  # left by a process that is gone
                continue
            except PermissionError:
                return None
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        return path
    return None
