"""Whether a recorded result is fresh: the code it depends on is what it ran.

A section's ``code`` is a list of git pathspecs (folders and files, with ``:(exclude)...``
entries for the parts of nspec it never imports, such as another target). A result
recorded at commit C, from a clean tree, is fresh while ``git diff C`` over those paths
(docs and figures excepted) shows nothing, whatever commits came since; it is stale since
C otherwise, and the files that changed say why. One ``git diff --name-only`` per distinct
(commit, code), cached for the process: the doc tables ask for every job of every section.
"""

from __future__ import annotations

import os
import subprocess
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOT_CODE = ("*.md", "*.png")
SHOWN = 6  # changed files named in a table before "and N more"

# what no section's commands import (checked by tracing a run's modules: tests/test_results.py)
NEVER = (":(exclude)nspec/interchange", ":(exclude)nspec/lint", ":(exclude)nspec/targets/ref")
TARGET_DIRS = {"cpu": "nspec/targets/cpu", "loihi": "nspec/targets/loihi", "torch": "nspec/targets/torch"}
# the loihi emulator runs its host side with the cpu engine
NEEDS = {"cpu": ("cpu",), "loihi": ("cpu", "loihi"), "torch": ("cpu", "torch")}


def code(targets: tuple[str, ...], *paths: str) -> tuple[str, ...]:
    """nspec/ as the given targets use it, pyproject.toml, and ``paths`` (specs, bench scripts)."""
    used = {t for name in targets for t in NEEDS[name]}
    unused = tuple(f":(exclude){d}" for t, d in TARGET_DIRS.items() if t not in used)
    return ("nspec", "pyproject.toml", *paths, *NEVER, *unused)


def pathspecs(code: tuple[str, ...]) -> list[str]:
    return [*code, *(f":(exclude,glob)**/{p}" for p in NOT_CODE)]


def _git(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # read-only: never refresh the index
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, env=env, timeout=60)


@lru_cache(maxsize=None)
def has_git() -> bool:
    try:
        return _git("rev-parse", "HEAD").returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


@lru_cache(maxsize=None)
def known(commit: str) -> bool:
    """Whether ``commit`` is in this repository (a shallow clone may lack the commits results were made at)."""
    return _git("cat-file", "-e", f"{commit}^{{commit}}").returncode == 0


@lru_cache(maxsize=None)
def changed_files(commit: str, code: tuple[str, ...]) -> tuple[str, ...] | None:
    """The files under ``code`` that differ between ``commit`` and the working tree; None: unknown commit."""
    p = _git("diff", "--name-only", commit, "--", *pathspecs(code))
    return tuple(p.stdout.split()) if p.returncode == 0 else None


def stale_reason(record: dict, code: tuple[str, ...]) -> str | None:
    """None when ``record`` is fresh for ``code``; else why not, in a few words for a table."""
    commit = record.get("commit") or ""
    if record.get("dirty", True):
        return f"stale: recorded at {commit[:7]} with uncommitted changes"
    files = changed_files(commit, tuple(code)) if commit else None
    if files is None:
        return f"stale: commit {commit[:7] or '?'} is not in this repository"
    if not files:
        return None
    more = len(files) - SHOWN
    return f"stale since {commit[:7]}: " + ", ".join(files[:SHOWN]) + (f" and {more} more" if more > 0 else "")


def section_note(records: list[dict], code: tuple[str, ...]) -> str:
    """One phrase for a section's finished records: '' when all are fresh, else each distinct reason."""
    if not has_git():
        return "freshness unknown (no git repository)"
    reasons = sorted({r for r in (stale_reason(rec, code) for rec in records) if r})
    return "; ".join(reasons)
