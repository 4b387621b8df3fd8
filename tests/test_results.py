"""The docs quote the committed results: every table between reproduce markers is what
bench/reproduce.py writes from results/, and every result says where and when it was made."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def reproduce():
    spec = importlib.util.spec_from_file_location("reproduce", ROOT / "bench" / "reproduce.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["reproduce"] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _freshness_known(reproduce) -> None:
    """The tables say which results are stale, which needs git and the commits the results were made at."""
    if not reproduce.freshness.has_git():
        pytest.skip("no git repository: freshness unknown")
    commits = {r["commit"] for f in (ROOT / "results").glob("*/section.json")
               for r in json.loads(f.read_text())["jobs"].values()}
    missing = sorted(c[:7] for c in commits if not reproduce.freshness.known(c))
    if missing:
        pytest.skip(f"results made at commits this clone lacks (a shallow clone?): {', '.join(missing)}")


def test_docs_quote_the_committed_results(reproduce):
    _freshness_known(reproduce)
    stale = [doc for doc, (old, new) in reproduce.render_docs().items() if old != new]
    assert not stale, f"{stale}: rerun python bench/reproduce.py --write-docs"


def test_every_table_has_its_place_in_the_docs(reproduce):
    used = {m.group(2) for doc in reproduce.DOCS for m in reproduce.MARKER.finditer((ROOT / doc).read_text())}
    assert used == set(reproduce.BLOCKS)
    for doc in reproduce.DOCS:  # no marker left unclosed (it would not be filled)
        text = (ROOT / doc).read_text()
        assert text.count("<!-- reproduce:") == text.count("<!-- /reproduce -->") == \
            len(reproduce.MARKER.findall(text)), doc


def test_each_result_records_its_commit_date_machine_and_load(reproduce):
    files = sorted((ROOT / "results").glob("*/section.json"))
    assert files, "no results committed"
    for f in files:
        section = json.loads(f.read_text())
        assert section["section"] in reproduce.SECTIONS, f
        jobs = {j.name: j for j in reproduce.SECTIONS[section["section"]].jobs}
        for name, rec in section["jobs"].items():
            assert name in jobs, (f, name)
            assert re.fullmatch(r"[0-9a-f]{40}", rec["commit"]), (f, name)
            assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", rec["started"]), (f, name)
            assert isinstance(rec["cpu_count"], int) and rec["cpu_count"] > 0
            assert len(rec["load_average_start"]) == 3
            if rec["returncode"] is not None:  # finished: its output is committed beside it
                assert len(rec["load_average_end"]) == 3 and rec["wall_s"] >= 0
                out = f.parent / jobs[name].output
                assert out.exists(), out
                assert rec["argv"] == jobs[name].command(Path("results") / section["section"] / jobs[name].output)[1:]


def test_a_result_is_stale_once_its_code_changed(reproduce, tmp_path):
    head = reproduce._git("rev-parse", "HEAD")
    assert not reproduce.same_code({"commit": head, "dirty": True, "code": ["nspec"]})
    assert not reproduce.same_code({"commit": "0" * 40, "dirty": False, "code": ["nspec"]})
    first = reproduce._git("rev-list", "--max-parents=0", "HEAD").split()[0]
    assert not reproduce.same_code({"commit": first, "dirty": False, "code": ["nspec"]})


def test_a_table_says_what_was_not_run(reproduce, monkeypatch, tmp_path):
    monkeypatch.setattr(reproduce, "RESULTS", tmp_path)
    text = reproduce.rover_targets()
    assert text.count(f"| {reproduce.NOT_RUN}") == 9 and "`rover`: not run" in text
    assert reproduce.NOT_RUN in reproduce.arm_table() and reproduce.NOT_RUN in reproduce.loihi_table()


PHRASE = re.compile(r"`([a-z_]+)` at ([0-9a-f]{7}[^,]*), [^;(]*?(?=; `|\s\(`python bench/reproduce.py)")


def test_no_table_presents_a_stale_result_as_current(reproduce):
    """Each doc table's provenance names its sections; a section whose code changed since its results must say
    'stale' there (checked against git here, not against the renderer)."""
    _freshness_known(reproduce)
    seen = 0
    for doc in reproduce.DOCS:
        for m in reproduce.MARKER.finditer((ROOT / doc).read_text()):
            for p in PHRASE.finditer(m.group(3)):
                name, phrase = p.group(1), p.group(0)
                recs = [r for r in reproduce.read_section(name)["jobs"].values() if r.get("returncode") is not None]
                stale = reproduce.freshness.section_note(recs, reproduce.SECTIONS[name].code)
                assert ("stale" in phrase) == bool(stale), (doc, m.group(2), phrase, stale)
                seen += 1
    assert seen >= len(reproduce.SECTIONS)


def test_a_table_says_since_when_and_why_its_result_is_stale(reproduce, monkeypatch, tmp_path):
    first = reproduce._git("rev-list", "--max-parents=0", "HEAD").split()[0]
    rec = {"commit": first, "dirty": False, "code": ["nspec"], "argv": [], "started": "2026-01-01T00:00:00+00:00",
           "cpu_count": 2, "load_average_start": [0, 0, 0], "load_average_end": [0, 0, 0], "wall_s": 1.0,
           "returncode": 0}
    (tmp_path / "nef").mkdir()
    (tmp_path / "nef" / "section.json").write_text(json.dumps({"section": "nef", "jobs": {"bench_nef": rec}}))
    monkeypatch.setattr(reproduce, "RESULTS", tmp_path)
    text = reproduce._provenance(["nef"])
    assert f"**stale since {first[:7]}: bench/bench_nef.py, " in text and "more**" in text
    rec["dirty"] = True
    (tmp_path / "nef" / "section.json").write_text(json.dumps({"section": "nef", "jobs": {"bench_nef": rec}}))
    assert "with uncommitted changes**" in reproduce._provenance(["nef"])


TRACE = """
import sys, nspec
art = nspec.compile(nspec.loads(sys.argv[1], path="t.yaml"), sys.argv[2])
art.simulator().run(0.01)
print("\\n".join(sorted({m.__file__ for m in list(sys.modules.values()) if getattr(m, "__file__", None)})))
"""


@pytest.mark.parametrize("target, section", [("cpu", "nef"), ("loihi", "loihi")])
def test_a_sections_code_holds_every_nspec_module_its_runs_import(reproduce, target, section):
    """What a section's freshness watches (its pathspecs) covers the nspec modules a run on its target loads."""
    import subprocess

    sys.path.insert(0, str(ROOT / "tests"))
    from helpers import channel

    p = subprocess.run([sys.executable, "-c", TRACE, channel(0), target], capture_output=True, text=True,
                       cwd=ROOT, timeout=300, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr[-2000:]
    loaded = {str(Path(f).resolve().relative_to(ROOT)) for f in p.stdout.split()
              if Path(f).resolve().is_relative_to(ROOT / "nspec")}
    watched = set(reproduce._git("ls-files", "--", *reproduce.freshness.pathspecs(reproduce.SECTIONS[section].code))
                  .split())
    assert loaded and loaded <= watched, sorted(loaded - watched)


def test_cost_ratios_hold_the_bands_the_docs_state(reproduce):
    """results/cost: each published measurement against the model within its band (docs/cost.md renders both);
    the profile's host I/O is the fit the result made, and still the profile's now."""
    d = reproduce._cost_result()
    assert d is not None, "python bench/reproduce.py --only cost"
    for c in d["checks"]:
        lo, hi = c["band"]
        assert lo <= c["ratio"] <= hi, c
    assert {c["sample"] for c in d["checks"]} == {"in", "out"}
    from nspec.targets.loihi import profile as profiles

    cost = profiles.load("loihi1")["cost"]
    for key, entry in d["profile_io"].items():
        assert cost[key] == entry, key
        fitted = d["fit"]["io_time_ns"] if key.endswith("time") else d["fit"]["io_energy_pJ"]
        assert entry["value"] == pytest.approx(fitted, rel=0.005), key
    text = (ROOT / "docs" / "cost.md").read_text()
    for c in d["checks"]:
        assert f"| {c['band'][0]:.2f}-{c['band'][1]:.2f} |" in text


def test_a_rover_headline_is_mean_and_range_once_five_seeds_are_recorded(reproduce, monkeypatch, tmp_path):
    """Until 5 task seeds of a spec x target are recorded its cell is seed 0's, and says so; then mean [min, max]."""
    head = reproduce._git("rev-parse", "HEAD")
    rec = {"commit": head, "dirty": False, "code": ["nspec"], "argv": [], "started": "2026-01-01T00:00:00+00:00",
           "cpu_count": 2, "load_average_start": [0, 0, 0], "load_average_end": [0, 0, 0], "wall_s": 1.0,
           "returncode": 0}

    def record(section, job, targets):
        (tmp_path / section / job).mkdir(parents=True)
        (tmp_path / section / job / "metrics.json").write_text(json.dumps({"targets_reached": targets}))
        f = tmp_path / section / "section.json"
        st = json.loads(f.read_text()) if f.is_file() else {"section": section, "jobs": {}}
        st["jobs"][job] = rec
        f.write_text(json.dumps(st))

    monkeypatch.setattr(reproduce, "RESULTS", tmp_path)
    record("rover", "rover_ideal_cpu", 30)
    record("rover", "rover_full_loihi", 29)
    assert "| 29 (97%) (seed 0) |" in reproduce.rover_targets()
    for seed, n in zip((1, 2, 3, 4), (26, 18, 10, 21)):
        record("rover_seeds", f"rover_full_loihi_seed{seed}", n)
    text = reproduce.rover_targets()
    assert "| 20.8 [10, 29] (5 seeds, 69%) |" in text and "`rover_seeds` at" in text
