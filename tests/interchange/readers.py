"""The reader table of docs/nir.md, from the cross-check tests' results.

Each cross-check (test_snntorch.py, test_norse.py) calls :func:`record` with what it measured; the
results are kept in ``docs/nir_readers.json`` (the worst of each tool, direction and net), and
``python -m tests.interchange.readers`` renders that file into docs/nir.md between the markers
``<!-- readers: begin -->`` and ``<!-- readers: end -->``. test_nir_docs.py checks that the doc is the
rendering of the file, and that each row of the file is one a test records.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "nir_readers.json"
DOC, README = ROOT / "docs" / "nir.md", ROOT / "README.md"
BEGIN, END = "<!-- readers: begin -->", "<!-- readers: end -->"
TOOLS = {"snntorch": "snnTorch 1.0", "norse": "Norse 1.1"}


def _load() -> dict:
    return json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}


def record(tool: str, direction: str, net: str, output: float | None, counts: float | None) -> None:
    """Keep one measurement (fractions): the worst output and spike-count error of (tool, direction, net).
    Written only when NSPEC_RECORD_READERS=1, so that an ordinary test run leaves the repository as it is."""
    import os

    if os.environ.get("NSPEC_RECORD_READERS") != "1":
        return
    data = _load()
    net = net.split(",")[0]
    key = f"{tool}|{direction}|{net}"
    row = data.get(key, {"output": None, "counts": None})
    for name, value in (("output", output), ("counts", counts)):
        if value is not None:
            row[name] = max(value, row[name] or 0.0)
    data[key] = row
    RESULTS.write_text(json.dumps(dict(sorted(data.items())), indent=1) + "\n")


def _pct(v: float | None) -> str:
    return "not measured" if v is None else f"{100 * v:.2g}%"


def render(data: dict | None = None) -> str:
    data = _load() if data is None else data
    lines = ["| reader / writer | direction | net | outputs (of the largest) | spike counts per neuron |",
             "|---|---|---|---|---|"]
    for key, row in data.items():
        tool, direction, net = key.split("|")
        way = f"{TOOLS[tool]} → nspec" if direction == "from" else f"nspec → {TOOLS[tool]}"
        lines.append(f"| {TOOLS[tool]} | {way} | {net} | {_pct(row['output'])} | {_pct(row['counts'])} |")
    return "\n".join(lines)


def sentence(data: dict | None = None) -> str:
    """The README's list of the tools whose NIR nspec is checked against, and in which directions."""
    data = _load() if data is None else data
    ways: dict[str, set] = {}
    for key in data:
        tool, direction, _ = key.split("|")
        ways.setdefault(tool, set()).add(direction)
    parts = [f"{TOOLS[t]} ({'both ways' if len(w) == 2 else ('its files in' if 'from' in w else 'reads ours')})"
             for t, w in sorted(ways.items())]
    return "Checked against " + ", ".join(parts) + " by running both tools on the same nets (docs/nir.md)."


def with_block(text: str, block: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{block}\n{END}{tail}"


if __name__ == "__main__":
    DOC.write_text(with_block(DOC.read_text(), render()))
    README.write_text(with_block(README.read_text(), sentence()))
    sys.stdout.write(render() + "\n" + sentence() + "\n")
