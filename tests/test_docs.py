"""The commands in README.md and docs/*.md run: a documented command cannot break silently.

A fenced block preceded by ``<!-- runnable -->`` is run: a shell block (``bash``, ``sh``,
``console``; ``$ `` prompts and ``#`` comments are dropped, a trailing backslash
continues a line) one command after another, each of which must exit 0; a ``python``
block as one script. Each block runs in its own temporary copy of the files the docs
use (``specs/``, ``pyproject.toml``), with ``nspec`` and ``python`` from this checkout.
Every other shell block must say why it is not run (``<!-- not run: REASON -->``):
installs, long runs and sweeps stay unmarked on purpose.
"""

import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"", "bash", "sh", "shell", "console"}
MARK = re.compile(r"<!--\s*(runnable|not run:[^>]*)\s*-->")
COPIED = ["specs", "pyproject.toml"]
TIMEOUT = 60  # seconds a command may take; a cheap command takes under 10


def blocks(path: Path) -> list[tuple[int, str, str | None, str]]:
    """(line, language, marker or None, body) of every fenced block of a markdown file."""
    out, lines, i = [], path.read_text(encoding="utf-8").splitlines(), 0
    while i < len(lines):
        fence = re.match(r"^\s*```(\w*)\s*$", lines[i])
        if not fence:
            i += 1
            continue
        before = next((lines[j] for j in range(i - 1, -1, -1) if lines[j].strip()), "")
        mark = MARK.search(before)
        end = next(j for j in range(i + 1, len(lines)) if re.match(r"^\s*```\s*$", lines[j]))
        out.append((i + 1, fence.group(1), mark.group(1) if mark else None, "\n".join(lines[i + 1:end])))
        i = end + 1
    return out


def commands(body: str, console: bool = False) -> list[str]:
    """The commands of a shell block: comments and prompts dropped, continuations joined (in a
    ``console`` block only the lines after a ``$ `` prompt; the others are output)."""
    out, pending = [], ""
    for raw in body.splitlines():
        if console and not pending and not re.match(r"^\s*\$ ", raw):
            continue
        text = pending + (raw.lstrip() if pending else re.sub(r"^\s*\$ ", "", raw))
        pending = ""
        if text.rstrip().endswith("\\"):
            pending = text.rstrip()[:-1].rstrip() + " "
            continue
        text = re.sub(r"(^|\s)#.*$", "", text).strip()
        if text:
            out.append(text)
    return out


ALL = [(p, *b) for p in DOCS for b in blocks(p)]
RUNNABLE = [b for b in ALL if b[3] == "runnable"]


def _id(b) -> str:
    return f"{b[0].relative_to(ROOT)}:{b[1]}"


@pytest.fixture
def workdir(tmp_path) -> tuple[Path, dict]:
    """A copy of the files the docs use, and an environment whose nspec is this checkout's."""
    for name in COPIED:
        src = ROOT / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, tmp_path / name)
    bin_dir = tmp_path / ".bin"
    bin_dir.mkdir()
    shim = bin_dir / "nspec"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -c "import sys; from nspec.cli import main; '
                    f'sys.exit(main())" "$@"\n')
    shim.chmod(shim.stat().st_mode | stat.S_IXUSR)
    (bin_dir / "python").symlink_to(sys.executable)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
           "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "NO_COLOR": "1"}
    return tmp_path, env


def test_every_shell_block_is_run_or_says_why_not():
    unmarked = [_id(b) for b in ALL if b[2] in SHELL and b[3] is None]
    assert not unmarked, f"mark these <!-- runnable --> or <!-- not run: why -->: {unmarked}"
    assert len(RUNNABLE) >= 5


@pytest.mark.parametrize("block", RUNNABLE, ids=_id)
def test_documented_commands_run(block, workdir):
    path, line, lang, _, body = block
    cwd, env = workdir
    if lang == "python":
        script = cwd / "session.py"
        script.write_text(body)
        runs = [[sys.executable, str(script)]]
    else:
        assert lang in SHELL, f"{_id(block)}: a runnable block is shell or python, not {lang!r}"
        runs = [["bash", "-c", c] for c in commands(body, console=lang == "console")]
    assert runs, f"{_id(block)}: a runnable block with nothing to run"
    for argv in runs:
        r = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT)
        assert r.returncode == 0, f"{_id(block)}: `{argv[-1]}` exited {r.returncode}\n{r.stdout[-2000:]}{r.stderr[-2000:]}"


def test_the_command_parser():
    assert commands("$ nspec a  # note\n\n# only a comment\nnspec b \\\n  --c 1\n") == ["nspec a", "nspec b --c 1"]
    assert commands("$ nspec a\noutput # not a command\n", console=True) == ["nspec a"]


def test_the_readme_error_example_is_what_nspec_says(workdir):
    """The README says where a bad value in its Python session is reported: check the claim."""
    (block,) = [b for b in RUNNABLE if b[0].name == "README.md" and "nspec.Builder(" in b[4]]
    cwd, env = workdir
    script = cwd / "session.py"
    script.write_text(block[4].replace("n_neurons=100", "n_neurons=0"))
    r = subprocess.run([sys.executable, "session.py"], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=TIMEOUT)
    assert r.returncode == 1
    claim = re.search(r"`(session\.py:\d+:\d+: NS\d+ [^`]*)`", (ROOT / "README.md").read_text()).group(1)
    assert claim in r.stderr, r.stderr[-2000:]
    assert 'a = b.ensemble("a", n_neurons=0, dimensions=1)' in r.stderr  # the line under it
