"""Regenerate the results behind every table of nspec's docs, and the tables themselves.

Run from anywhere: ``python bench/reproduce.py [--only rover,arm,...] [--list] [--force]
[--write-docs] [--no-run] [--check-docs]``.

Each section runs commands (``nspec run``, ``nspec sweep``, the bench scripts with
``--json``) that write their result files under ``results/SECTION/``, and records each
command in ``results/SECTION/section.json`` with the git commit, the date, the machine's
CPU count, its load average before and after, and the wall time. A section whose
commands all ran at a commit with the same code as now (the section's ``code`` paths,
nspec/, specs/ and its bench script, unchanged but for .md and .png files, and clean
when it ran) is skipped unless ``--force``; an interrupted section goes on with the
commands it had not finished (an interrupted sweep resumes its trials). ``--write-docs`` then writes the
doc tables between ``<!-- reproduce:NAME -->`` and ``<!-- /reproduce -->`` markers from
the results; ``--check-docs`` only compares them (tests/test_results.py does the same).
With no section named, every section runs (``--list`` gives their estimated times);
``--write-docs --no-run`` only writes the tables.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import re
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import freshness  # noqa: E402
import reproduce_lib  # noqa: E402
from reproduce_lib import CODE, Job, Section  # noqa: E402

RESULTS = ROOT / "results"
PY = sys.executable
NSPEC = [str(Path(PY).with_name("nspec"))]  # the console script next to this interpreter
NENGO_LOIHI = "/tmp/nlvenv/bin/python"

# The code a section's results depend on (git pathspecs): while these are as they were at the commit a
# result was recorded at (docs, figures and READMEs excepted), the result is fresh. CODE, all of nspec/
# and specs/, is the safe default; the sections below name what their commands import (bench/freshness.py).
ROVER_CODE = freshness.code(("cpu", "loihi"), "specs/rover")
ARM_CODE = freshness.code(("cpu", "loihi", "torch"), "specs/arm", "specs/experiments/arm_adapt.yaml",
                          "specs/experiments/arm_adapt_torch64.yaml", "specs/experiments/arm_adapt_loihi.yaml")


def _rover(spec: str, target: str, dtype: str | None = None, seed: int | None = None,
           estimate: float = 60.0, duration: float = 60.0) -> Job:
    name = f"{spec}_{target}" + (f"_{dtype}" if dtype else "") + (f"_seed{seed}" if seed is not None else "")
    argv = [*NSPEC, "run", f"specs/rover/{spec}.yaml", "--target", target, "--duration", f"{duration:g}",
            "-o", "{out}"]
    if dtype:
        argv += ["--option", f"dtype={dtype}"]
    if seed is not None:
        argv += ["--seed", str(seed)]
    return Job(name, tuple(argv), estimate, name)


def _sweep(experiment: str, estimate: float) -> Job:
    return Job(experiment, (*NSPEC, "sweep", f"specs/experiments/{experiment}.yaml", "--workers", "2",
                            "-o", "{out}"), estimate, experiment)


SECTIONS = {s.name: s for s in [
    Section("rover", "the rover's targets reached in 60 s, seed 0: rover_ideal, rover_nef and rover_full "
            "on cpu and loihi", (
                _rover("rover_ideal", "cpu", estimate=10),
                _rover("rover_nef", "cpu", estimate=15),
                _rover("rover_nef", "loihi", estimate=25),
                _rover("rover_full", "cpu", estimate=200),
                _rover("rover_full", "loihi", estimate=170)), ROVER_CODE),
    Section("rover_torch", "rover_nef and rover_full on torch, 60 s, float32 and float64", (
        _rover("rover_nef", "torch", "float32", estimate=700),
        _rover("rover_nef", "torch", "float64", estimate=700),
        _rover("rover_full", "torch", "float32", estimate=240),
        _rover("rover_full", "torch", "float64", estimate=300)), freshness.code(("torch",), "specs/rover")),
    Section("rover_seeds", "rover_ideal and rover_nef (cpu, loihi), 60 s, task seeds 1-3", tuple(
        _rover(spec, target, seed=seed, estimate=est)
        for seed in (1, 2, 3)
        for spec, target, est in (("rover_ideal", "cpu", 10), ("rover_nef", "cpu", 15), ("rover_nef", "loihi", 25))),
        ROVER_CODE),
    Section("arm", "the adaptive arm, 50 reaches x 5 seeds: PD, PID, adaptive on cpu and torch (float32), "
            "adaptive on torch float64 and on loihi; then the learning-curve figure", (
                _sweep("arm_adapt", 1500),
                _sweep("arm_adapt_torch64", 600),
                _sweep("arm_adapt_loihi", 400),
                Job("learning_curve", (PY, "-m", "nspec.experiments.arm_curve", "results/arm/arm_adapt",
                                       "results/arm/arm_adapt_torch64", "results/arm/arm_adapt_loihi", "{out}"),
                    10, "learning_curve.png")), ARM_CODE),
    Section("arm_bench", "the arm network's step() latency on each target against Nengo 4.1.0 "
            "(bench/bench_arm.py)", (
                Job("bench_arm", (PY, "bench/bench_arm.py", "--json", "{out}"), 90, "bench_arm.json", (0, 1)),),
            freshness.code(("cpu", "loihi", "torch"), "specs/arm", "bench/bench_arm.py")),
    Section("nef", "the cpu target against Nengo 4.1.0 on the NEF models (a)-(e) (bench/bench_nef.py)", (
        Job("bench_nef", (PY, "bench/bench_nef.py", "--json", "{out}"), 420, "bench_nef.json", (0, 1)),),
        freshness.code(("cpu",), "bench/bench_nef.py", "bench/nef_report.py", "bench/models.py")),
    Section("loihi", "the loihi emulator against NengoLoihi 1.1.0's (bench/bench_loihi.py; the peer runs in "
            f"{NENGO_LOIHI} when it exists)", (
                Job("bench_loihi", (PY, "bench/bench_loihi.py", "--nengo-loihi", NENGO_LOIHI, "--json", "{out}"),
                    900, "bench_loihi.json", (0, 1)),),
            freshness.code(("loihi",), "bench/bench_loihi.py", "bench/models.py")),
    Section("cost", "the loihi cost model against published measurements: host I/O fitted on Blouw et al.'s keyword "
            "spotter, tested on the founding paper's arm; rover_full's cores and real time (bench/bench_cost.py)", (
                Job("bench_cost", (PY, "bench/bench_cost.py", "--json", "{out}", "--figure",
                                   "results/cost/cost_comparison.png"), 180, "bench_cost.json", (0, 1)),),
            freshness.code(("loihi",), "specs/arm", "specs/rover", "bench/bench_cost.py", "bench/bench_arm.py")),
    Section("conformance", "differential conformance: 5,000 generated specs on every target, every pair at its "
            "tolerance (bench/conformance.py)", (
                Job("conformance", (PY, "bench/conformance.py", "--specs", "5000", "--seed", "0", "--out", "{out}"),
                    2400, "run", (0, 1)),),
            ("nspec", "pyproject.toml", "bench/conformance.py", "tests/conformance.py", "tests/fuzzing.py",
             ":(exclude)nspec/interchange", ":(exclude)nspec/lint")),
]}


# --------------------------------------------------------------------------- the rover over task seeds 0-9
# One section per (spec, target) group, so that each can be run (and scheduled) alone; the
# rover-task-seeds table (specs/rover/README.md) reads them all.
TASK_SEEDS = tuple(range(10))
ROVER_SEED_RUNS = {  # section -> (spec, target, torch dtype, estimated wall s a run on the idle machine)
    "rover_seeds_ideal": (("rover_ideal", "cpu", None, 30), ("rover_ideal_paper", "cpu", None, 30)),
    "rover_seeds_nef": (("rover_nef", "cpu", None, 50), ("rover_nef_paper", "cpu", None, 50),
                        ("rover_nef", "loihi", None, 60)),
    "rover_seeds_nef_torch": (("rover_nef", "torch", None, 170),),
    "rover_seeds_full_cpu": (("rover_full", "cpu", None, 150),),
    "rover_seeds_full_loihi": (("rover_full", "loihi", None, 150),),
    "rover_seeds_full_torch": (("rover_full", "torch", None, 400),),
}
for _name, _runs in ROVER_SEED_RUNS.items():
    SECTIONS[_name] = Section(_name, "60 s over task seeds 0-9: " + ", ".join(
        f"{spec} on {target}" for spec, target, _, _ in _runs), tuple(
            _rover(spec, target, dtype, seed=seed, estimate=est) for spec, target, dtype, est in _runs for seed in TASK_SEEDS))

# --------------------------------------------------------------------------- running

def _git(*args: str) -> str:
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}
    p = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, env=env, timeout=60)
    return p.stdout.strip() if p.returncode == 0 else ""


def code_state(code: tuple[str, ...]) -> dict:
    """The commit, and whether the section's code differs from it in the working tree."""
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no", "--", *freshness.pathspecs(tuple(code)))
    return {"commit": commit, "dirty": bool(dirty), "code": list(code)}


def same_code(record: dict, code: tuple[str, ...] | None = None) -> bool:
    """True if the code now is what the record ran (its commit, clean), whatever commits came since; ``code``
    (the section's paths now) defaults to the paths recorded with it."""
    commit = record.get("commit")
    if not commit or record.get("dirty", True):
        return False
    return freshness.changed_files(commit, tuple(code or record["code"])) == ()


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _section_file(name: str) -> Path:
    return RESULTS / name / "section.json"


def read_section(name: str) -> dict:
    p = _section_file(name)
    return json.loads(p.read_text()) if p.is_file() else {"section": name, "jobs": {}}


def job_fresh(job: Job, section: str, record: dict | None) -> bool:
    if not record or record.get("returncode") not in job.ok_codes:
        return False
    out = RESULTS / section / job.output
    argv = job.command(Path("results") / section / job.output)
    return record.get("argv") == argv[1:] and out.exists() and same_code(record, SECTIONS[section].code)


def run_section(section: Section, force: bool) -> bool:
    lock = reproduce_lib.lock(RESULTS / section.name / ".lock")
    if lock is None:
        print(f"[{section.name}] another bench/reproduce.py is running this section "
              f"({RESULTS / section.name / '.lock'} names it); skipped")
        return False
    try:
        return _run_section(section, force)
    finally:
        lock.unlink(missing_ok=True)


def _run_section(section: Section, force: bool) -> bool:
    state = read_section(section.name)
    todo = [j for j in section.jobs if force or not job_fresh(j, section.name, state["jobs"].get(j.name))]
    if not todo:
        print(f"[{section.name}] fresh for this code (recorded {state.get('finished', '?')}); --force reruns it")
        return True
    est = sum(j.estimate_s for j in todo)
    print(f"[{section.name}] {len(todo)} of {len(section.jobs)} command(s) to run, about {_human(est)} "
          f"on an idle 2-core machine", flush=True)
    t_section = time.perf_counter()
    ok = True
    for i, job in enumerate(todo, 1):
        rel = Path("results") / section.name / job.output
        out = ROOT / rel
        argv = job.command(rel)
        old = state["jobs"].get(job.name)
        if force or not (old and old.get("returncode") is None and same_code(old, section.code)
                         and old.get("argv") == argv[1:]):
            reproduce_lib.clear_stale(out)  # else: an interrupted run of the same code, which resumes (sweeps do)
        out.parent.mkdir(parents=True, exist_ok=True)
        shown = " ".join(["nspec" if argv[0] == NSPEC[0] else "python", *argv[1:]])
        print(f"[{section.name} {i}/{len(todo)}] {shown}  (about {_human(job.estimate_s)})", flush=True)
        rec = {**code_state(section.code), "argv": argv[1:], "started": _now(), "cpu_count": os.cpu_count(),
               "load_average_start": _load(), "returncode": None}
        state["jobs"][job.name] = rec
        reproduce_lib.write_json(_section_file(section.name), state)
        t0 = time.perf_counter()
        rc = subprocess.run(argv, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}).returncode
        rec.update(returncode=rc, wall_s=round(time.perf_counter() - t0, 1), finished=_now(),
                   load_average_end=_load())
        reproduce_lib.write_json(_section_file(section.name), state)
        status = "ok" if rc in job.ok_codes else f"FAILED (exit {rc})"
        print(f"[{section.name} {i}/{len(todo)}] {status} in {_human(rec['wall_s'])}", flush=True)
        ok &= rc in job.ok_codes
    state.update(finished=_now(), wall_s=round(sum(r.get("wall_s") or 0 for r in state["jobs"].values()), 1))
    print(f"[{section.name}] {_human(time.perf_counter() - t_section)} now; its results took "
          f"{_human(state['wall_s'])} in all", flush=True)
    reproduce_lib.write_json(_section_file(section.name), state)
    return ok


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _human(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.0f} min"


# --------------------------------------------------------------------------- doc tables

def _record(section: str, job: str) -> dict | None:
    rec = read_section(section)["jobs"].get(job)
    return rec if rec and rec.get("returncode") is not None else None


def _metrics(job: str, section: str = "rover") -> dict | None:
    p = RESULTS / section / job / "metrics.json"
    rec = _record(section, job)
    if not (rec and rec["returncode"] == 0 and p.is_file()):
        return None
    return json.loads(p.read_text())


NOT_RUN = "not run"


def _targets_cell(job: str, ideal: int | None, section: str = "rover") -> str:
    m = _metrics(job, section)
    if m is None:
        return NOT_RUN
    n = m["targets_reached"]
    return f"{n} ({100 * n / ideal:.0f}%)" if ideal else f"{n}"


SEED_JOB = re.compile(r"(.+)_seed(\d+)")
MIN_SEEDS = 5  # a headline is the mean and range over at least this many task seeds, once they are recorded


def _seed_targets(job: str, section: str) -> dict[int, tuple[int, str]]:
    """Task seed -> (targets reached, section) for one spec x target: ``job`` (seed 0, in ``section``) and
    every ``JOB_seedN`` of any section."""
    found = {0: (_metrics(job, section), section)}
    for name in SECTIONS:
        for j in read_section(name)["jobs"]:
            m = SEED_JOB.fullmatch(j)
            if m and m.group(1) == job:
                found[int(m.group(2))] = (_metrics(j, name), name)
    return {k: (v["targets_reached"], s) for k, (v, s) in found.items() if v is not None}


def _seeds_cell(job: str, section: str, ideal: float | None) -> tuple[str, float | None, set[str]]:
    """mean [min, max] (n seeds) once MIN_SEEDS seeds are recorded, else seed 0; the mean; sections used."""
    runs = _seed_targets(job, section)
    if len(runs) < MIN_SEEDS:
        return _targets_cell(job, ideal, section) + (" (seed 0)" if 0 in runs else ""), None, {section}
    n = [t for t, _ in runs.values()]
    mean = sum(n) / len(n)
    share = f", {100 * mean / ideal:.0f}%" if ideal else ""
    return f"{mean:.1f} [{min(n)}, {max(n)}] ({len(n)} seeds{share})", mean, {s for _, s in runs.values()}


def rover_targets() -> str:
    """README: targets reached per spec and target, over the task seeds recorded (seed 0 alone until 5 are)."""
    ideal_cell, ideal_mean, used = _seeds_cell("rover_ideal_cpu", "rover", None)
    ideal = ideal_mean if ideal_mean is not None else (_metrics("rover_ideal_cpu") or {}).get("targets_reached")
    rows = ["| spec | cpu | torch float32 | torch float64 | loihi |", "|---|---|---|---|---|",
            f"| `rover_ideal` (the control law, host) | {ideal_cell} | | | |"]
    for spec, what in (("rover_nef", "NEF ensembles from ground truth"),
                       ("rover_full", "spiking vision into the ensembles")):
        cells = []
        for job, section in ((f"{spec}_cpu", "rover"), (f"{spec}_torch_float32", "rover_torch"),
                             (f"{spec}_torch_float64", "rover_torch"), (f"{spec}_loihi", "rover")):
            cell, _, secs = _seeds_cell(job, section, ideal)
            cells.append(cell)
            used |= secs
        rows.append(f"| `{spec}` ({what}) | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n\n" + _provenance([s for s in SECTIONS if s in used | {"rover", "rover_torch"}])


def rover_wall() -> str:
    """specs/rover/README: targets and wall time per run."""
    rows = ["| spec | target | targets reached in 60 s (seed 0) | wall time | load average (start, end) |",
            "|---|---|---|---|---|"]
    ideal = (_metrics("rover_ideal_cpu") or {}).get("targets_reached")
    runs = [("rover_ideal", "cpu", "rover"), ("rover_nef", "cpu", "rover"), ("rover_nef", "loihi", "rover"),
            ("rover_nef", "torch_float32", "rover_torch"), ("rover_nef", "torch_float64", "rover_torch"),
            ("rover_full", "cpu", "rover"), ("rover_full", "loihi", "rover"),
            ("rover_full", "torch_float32", "rover_torch"), ("rover_full", "torch_float64", "rover_torch")]
    for spec, target, section in runs:
        job = f"{spec}_{target}"
        rec = _record(section, job)
        m = _metrics(job, section)
        if m is None:
            rows.append(f"| `{spec}` | {target.replace('_', ' ')} | {NOT_RUN} | | |")
            continue
        rows.append(f"| `{spec}` | {target.replace('_', ' ')} | "
                    f"{_targets_cell(job, None if spec == 'rover_ideal' else ideal, section)} | "
                    f"{rec['wall_s']:.0f} s | {rec['load_average_start'][0]:.1f}, {rec['load_average_end'][0]:.1f} |")
    return "\n".join(rows) + "\n\n" + _provenance(["rover", "rover_torch"])


def rover_seeds() -> str:
    """specs/rover/README: targets reached over task seeds 0-3."""
    rows = ["| spec | target | seed 0 | seed 1 | seed 2 | seed 3 |", "|---|---|---|---|---|---|"]
    for spec, target in (("rover_ideal", "cpu"), ("rover_nef", "cpu"), ("rover_nef", "loihi")):
        cells = [_targets_cell(f"{spec}_{target}", None)]
        cells += [_targets_cell(f"{spec}_{target}_seed{s}", None, "rover_seeds") for s in (1, 2, 3)]
        rows.append(f"| `{spec}` | {target} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n\n" + _provenance(["rover", "rover_seeds"])


def rover_vision() -> str:
    """specs/rover/README: closed-loop vision RMSE of rover_full per target."""
    rows = ["| target | closed-loop vision RMSE, (x, y)/pi |", "|---|---|"]
    for target, job, section in (("cpu", "rover_full_cpu", "rover"), ("loihi", "rover_full_loihi", "rover"),
                                 ("torch float32", "rover_full_torch_float32", "rover_torch")):
        m = _metrics(job, section)
        v = None if m is None else m.get("vision_rmse")
        rows.append(f"| {target} | {NOT_RUN if v is None else f'{v:.3f}'} |")
    return "\n".join(rows)


ARM_ROWS = [("PD", "osc_pd", False), ("PID", "osc_pid", False), ("adaptive (PD + PES ensemble)", "osc_pd", True)]
ARM_SWEEPS = {"cpu": ("arm_adapt", "cpu"), "torch float32": ("arm_adapt", "torch"),
              "torch float64": ("arm_adapt_torch64", "torch"), "loihi": ("arm_adapt_loihi", "loihi")}


def _arm_groups() -> dict:
    """(sweep, target, controller, adapt) -> Group, from the committed results.csv files."""
    from nspec.experiments.summary import summarize

    out = {}
    for sweep in ("arm_adapt", "arm_adapt_torch64", "arm_adapt_loihi"):
        d = RESULTS / "arm" / sweep
        rec = _record("arm", sweep)
        if not (rec and rec["returncode"] == 0 and (d / "results.csv").is_file()):
            continue
        for g in summarize(d, plots=False)["groups"]:
            adapt = g.params.get("robot.task.adapt")
            out[(sweep, g.target, g.params.get("robot.controller.type"), adapt in (True, 1.0, "True"))] = g
    return out


def _ci(g, metric: str, interval: bool = True) -> str:
    if g is None or metric not in g.stats:
        return NOT_RUN
    mean, lo, hi, _ = g.stats[metric]
    if not interval or math.isclose(lo, hi, abs_tol=0.05):
        return f"{mean:.1f}".replace("-", "−")
    return f"{mean:.1f} [{lo:.1f}, {hi:.1f}]".replace("-", "−")


def arm_summary() -> str:
    """README: normalised error after 50 reaches, per controller and target."""
    groups = _arm_groups()
    rows = ["| controller | " + " | ".join(ARM_SWEEPS) + " |", "|---" * (len(ARM_SWEEPS) + 1) + "|"]
    for label, ctrl, adapt in ARM_ROWS:
        cells = []
        for sweep, target in ARM_SWEEPS.values():
            g = groups.get((sweep, target, ctrl, adapt))
            cells.append("" if g is None and not adapt else _ci(g, "norm_last"))
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n\n" + _provenance(["arm"])


def arm_table() -> str:
    """specs/arm/README: the learning curve in numbers."""
    groups = _arm_groups()
    rows = ["| controller | target | n | reach 1 | reaches 1-10 | reaches 41-50 | reach 50 |",
            "|---|---|---|---|---|---|---|"]
    for label, ctrl, adapt in ARM_ROWS:
        for name, (sweep, target) in ARM_SWEEPS.items():
            g = groups.get((sweep, target, ctrl, adapt))
            if g is None:
                if adapt:
                    rows.append(f"| {label.split(' ')[0]} | {name} | | {NOT_RUN} | | | |")
                continue
            cells = [_ci(g, m) for m in ("norm_first", "norm_b1", "norm_b5", "norm_last")]
            rows.append(f"| {label.split(' ')[0]} | {name} | {g.n_ok} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n\n" + _provenance(["arm"])


def arm_curve() -> str:
    """specs/arm/README: the learning-curve figure, once the arm section drew it."""
    rec = _record("arm", "learning_curve")
    if not (rec and rec["returncode"] == 0 and (RESULTS / "arm" / "learning_curve.png").is_file()):
        return f"(The learning-curve figure: {NOT_RUN}; `python bench/reproduce.py --only arm` draws it.)"
    return "![learning curve](../../results/arm/learning_curve.png)"


def arm_control_step() -> str:
    """specs/arm/README: the sweeps' own timings of the whole control step (controller + network)."""
    groups = _arm_groups()
    rows = ["| controller | target | control step median (us) | of which the network (us) |", "|---|---|---|---|"]
    for label, ctrl, adapt in ARM_ROWS:
        for name, (sweep, target) in ARM_SWEEPS.items():
            g = groups.get((sweep, target, ctrl, adapt))
            if g is None or "ctrl_us_median" not in g.stats:
                continue
            net = g.stats.get("net_us_median", (math.nan,))[0] if adapt else math.nan
            rows.append(f"| {label.split(' ')[0]} | {name} | {g.stats['ctrl_us_median'][0]:.0f} | "
                        f"{'' if math.isnan(net) else f'{net:.0f}'} |")
    return "\n".join(rows) + "\n\nMeans over the seeds of each trial's median; the sweep ran two trials at a time " \
        "(`--workers 2`). " + _provenance(["arm"])


def arm_latency() -> str:
    """specs/arm/README and README: bench_arm.py's step() latencies."""
    p = RESULTS / "arm_bench" / "bench_arm.json"
    if not (_record("arm_bench", "bench_arm") and p.is_file()):
        return f"{NOT_RUN}: `python bench/reproduce.py --only arm_bench`"
    d = json.loads(p.read_text())
    nengo = d["rows"].get("nengo")
    rows = ["| network `step()` | input path | threads | median (us) | p99 (us) | vs Nengo (median) | goal |",
            "|---|---|---|---|---|---|---|"]
    for name, r in d["rows"].items():
        ratio = _ratio(nengo["median_us"] / r["median_us"]) if nengo and name != "nengo" else ""
        goal = "" if r.get("goal_us") is None else \
            f"<= {r['goal_us']:g}: {'met' if r['median_us'] <= r['goal_us'] else 'missed'}"
        rows.append(f"| {r['label']} | {r['input_path']} | {r['threads']} | {r['median_us']:.1f} | "
                    f"{r['p99_us']:.0f} | {ratio} | {goal} |")
    return "\n".join(rows) + "\n\n" + _conditions(d["meta"]) + "\n\n" + _provenance(["arm_bench"])


def _conditions(meta: dict) -> str:
    return "Conditions: " + "; ".join(f"{k}: {v}" for k, v in meta.get("conditions", {}).items()) + "."


def _ratio(x: float) -> str:
    return f"{x:.1f}x" if x >= 1 else f"{x:.2g}x"


def nef_table() -> str:
    """bench/README: bench_nef.py's table, as bench_nef.py writes it."""
    p = RESULTS / "nef" / "bench_nef.json"
    if not (_record("nef", "bench_nef") and p.is_file()):
        return f"{NOT_RUN}: `python bench/reproduce.py --only nef`"
    sys.path.insert(0, str(ROOT / "bench"))
    import bench_nef

    d = json.loads(p.read_text())
    return bench_nef.markdown(d["results"], [tuple(g) for g in d["goals"]]) + "\n\n" + _provenance(["nef"])


def nef_headline() -> str:
    """README: the cpu target's speed against Nengo, in one sentence, from bench_nef.py's results."""
    p = RESULTS / "nef" / "bench_nef.json"
    if not (_record("nef", "bench_nef") and p.is_file()):
        return f"Against Nengo 4.1.0: {NOT_RUN} (`python bench/reproduce.py --only nef`)."
    res = json.loads(p.read_text())["results"]

    def pair(model: str, key: str, unit: str, fmt: str) -> str:
        ns, ng = (res.get(model, {}).get(peer, {}).get(key) for peer in ("nspec", "nengo"))
        if ns is None:
            return NOT_RUN
        return fmt.format(ns) + unit + ("" if ng is None else f" (Nengo: {fmt.format(ng)}{unit}, {ng / ns:.1f}x)")
    return ("Against Nengo 4.1.0 on the same machine, in one run of `python bench/bench_nef.py`: a `step()` of a "
            f"1000-neuron 13-D PES model takes {pair('c', 'step_median_us', ' µs', '{:.1f}')}, a step of a chain "
            f"of 50 × 1000 LIF ensembles {pair('e', 'us_per_step', ' µs', '{:.0f}')}, and two 4096-neuron "
            f"ensembles build in {pair('d', 'build_s', ' s', '{:.2f}')}. " + _provenance(["nef"]))


def loihi_table() -> str:
    """bench/README: bench_loihi.py's table."""
    p = RESULTS / "loihi" / "bench_loihi.json"
    if not (_record("loihi", "bench_loihi") and p.is_file()):
        return f"{NOT_RUN}: `python bench/reproduce.py --only loihi`"
    sys.path.insert(0, str(ROOT / "bench"))
    import bench_loihi

    d = json.loads(p.read_text())
    return bench_loihi.markdown(d) + "\n\n" + _provenance(["loihi"])


def _provenance(sections: list[str]) -> str:
    parts = []
    for s in sections:
        st = read_section(s)
        recs = [r for r in st["jobs"].values() if r.get("returncode") is not None]
        if not recs:
            parts.append(f"`{s}`: not run")
            continue
        commits = sorted({r["commit"][:7] + ("+dirty" if r.get("dirty") else "") for r in recs})
        loads = [x for r in recs for x in (r["load_average_start"][0], r["load_average_end"][0])]
        days = sorted({r["started"][:10] for r in recs})
        note = freshness.section_note(recs, SECTIONS[s].code)
        parts.append(f"`{s}` at {', '.join(commits)}, {', '.join(days)}, {recs[0]['cpu_count']} CPUs, "
                     f"load average {min(loads):.1f}-{max(loads):.1f}, {sum(r['wall_s'] for r in recs) / 60:.0f} min"
                     + (f", **{note}**" if note else ""))
    return ("Results: " + "; ".join(parts) + " (`python bench/reproduce.py --only " + ",".join(sections)
            + "`; results/).")


def _cost_result() -> dict | None:
    p = RESULTS / "cost" / "bench_cost.json"
    return json.loads(p.read_text()) if _record("cost", "bench_cost") and p.is_file() else None


def _cost_block(render: str) -> str:
    """docs/cost.md: a table of bench_cost.py, from results/cost/bench_cost.json."""
    d = _cost_result()
    if d is None:
        return f"{NOT_RUN}: `python bench/reproduce.py --only cost`"
    import bench_cost

    return getattr(bench_cost, render)(d) + "\n\n" + _provenance(["cost"])


BLOCKS = {"rover-targets": rover_targets, "rover-wall": rover_wall, "rover-seeds": rover_seeds,
          "rover-vision": rover_vision, "arm-summary": arm_summary, "arm-table": arm_table,
          "arm-latency": arm_latency, "arm-curve": arm_curve, "arm-control-step": arm_control_step,
          "nef-table": nef_table, "nef-headline": nef_headline, "loihi-table": loihi_table,
          **{f"cost-{name}": functools.partial(_cost_block, render) for name, render in (
              ("check", "markdown"), ("power", "power_markdown"), ("arm", "arm_markdown"),
              ("rover-cores", "rover_cores"), ("rover", "rover_markdown"), ("predicted", "predicted_markdown"))}}
DOCS = ["README.md", "specs/rover/README.md", "specs/arm/README.md", "bench/README.md", "docs/cost.md"]


def _seed_runs(spec: str, target: str) -> tuple[str, dict[int, dict], list[float]]:
    """(section, seed -> metrics, wall times) of one rover_seeds_* group."""
    section = next(n for n, runs in ROVER_SEED_RUNS.items() if any(r[:2] == (spec, target) for r in runs))
    got, walls = {}, []
    for seed in TASK_SEEDS:
        m = _metrics(f"{spec}_{target}_seed{seed}", section)
        if m is not None:
            got[seed] = m
            walls.append(_record(section, f"{spec}_{target}_seed{seed}")["wall_s"])
    return section, got, walls


def _longest(m: dict) -> float:
    """The longest time spent on one target, the last (unreached) one's time so far included."""
    placed = m["targets"][-1][0] if m.get("targets") else 0.0
    return max([*m["time_to_target"], m["simulated_s"] - placed])


def rover_task_seeds() -> str:
    """specs/rover/README: targets reached over task seeds 0-9, per spec and target, against rover_ideal."""
    _, ideal, _ = _seed_runs("rover_ideal", "cpu")
    rows = ["| spec | target | seeds | targets in 60 s: mean [min, max] | of rover_ideal's, same seeds | worst seed, "
            "of rover_ideal's there | longest on one target | vision RMSE, mean | wall a run, median [max] |",
            "|---|---|---|---|---|---|---|---|---|"]
    sections = []
    for runs in ROVER_SEED_RUNS.values():
        for spec, target, _, _ in runs:
            section, got, walls = _seed_runs(spec, target)
            sections.append(section)
            if not got:
                rows.append(f"| `{spec}` | {target} | 0 | {NOT_RUN} | | | | | |")
                continue
            n = [m["targets_reached"] for m in got.values()]
            both = [s for s in got if s in ideal]  # the share: against rover_ideal on the same seeds
            share = (f"{100 * sum(got[s]['targets_reached'] for s in both) / sum(ideal[s]['targets_reached'] for s in both):.0f}%"
                     if both and spec != "rover_ideal" else "")
            worst = [(m["targets_reached"] / ideal[s]["targets_reached"], s) for s, m in got.items() if s in ideal]
            worst_cell = f"{100 * min(worst)[0]:.0f}% (seed {min(worst)[1]})" if worst and share else ""
            rmse = [m["vision_rmse"] for m in got.values() if m.get("vision_rmse") is not None]
            walls.sort()
            mid = (walls[(len(walls) - 1) // 2] + walls[len(walls) // 2]) / 2
            rows.append(f"| `{spec}` | {target} | {len(n)} | {sum(n) / len(n):.1f} [{min(n)}, {max(n)}] | {share} | "
                        f"{worst_cell} | {max(_longest(m) for m in got.values()):.1f} s | "
                        f"{f'{sum(rmse) / len(rmse):.3f}' if rmse else ''} | "
                        f"{mid:.0f} s [{walls[-1]:.0f} s] |")
    return "\n".join(rows) + "\n\n" + _provenance(list(dict.fromkeys(sections)))


BLOCKS["rover-task-seeds"] = rover_task_seeds
MARKER = re.compile(r"(<!-- reproduce:([a-z-]+) -->\n)(.*?)(<!-- /reproduce -->)", re.S)


def render_docs() -> dict[str, tuple[str, str]]:
    """doc path -> (current text, text with every block regenerated from results/)."""
    cache: dict[str, str] = {}
    out = {}
    for doc in DOCS:
        text = (ROOT / doc).read_text()

        def fill(m: re.Match) -> str:
            name = m.group(2)
            if name not in BLOCKS:
                raise SystemExit(f"{doc}: unknown block {name!r}; known: {', '.join(BLOCKS)}")
            if name not in cache:
                cache[name] = BLOCKS[name]().rstrip("\n") + "\n"
            return m.group(1) + cache[name] + m.group(4)
        out[doc] = (text, MARKER.sub(fill, text))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help=f"comma-separated sections (default all): {','.join(SECTIONS)}")
    ap.add_argument("--list", action="store_true", help="list the sections, their estimated time and freshness")
    ap.add_argument("--force", action="store_true", help="rerun sections even if their results are fresh")
    ap.add_argument("--write-docs", action="store_true", help="write the doc tables from results/ (after running)")
    ap.add_argument("--check-docs", action="store_true", help="only check that the docs quote results/; run nothing")
    ap.add_argument("--no-run", action="store_true", help="run no section (with --write-docs: only write the tables)")
    args = ap.parse_args(argv)
    names = [s.strip() for s in (args.only or ",".join(SECTIONS)).split(",") if s.strip()]
    bad = [n for n in names if n not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; valid: {', '.join(SECTIONS)}")
    if args.list:
        for n in names:
            s = SECTIONS[n]
            st = read_section(n)
            fresh = all(job_fresh(j, n, st["jobs"].get(j.name)) for j in s.jobs)
            recs = [r for r in st["jobs"].values() if r.get("returncode") is not None]
            why = freshness.section_note(recs, s.code) if recs else "not run"
            walls = [r["wall_s"] for r in st["jobs"].values() if r.get("wall_s") is not None]
            last = f" (recorded: {_human(sum(walls))} for {len(walls)} of {len(s.jobs)})" if walls else ""
            print(f"{n:12s} about {_human(sum(j.estimate_s for j in s.jobs)):>7s}  "
                  f"{'fresh' if fresh else 'to run'}  {s.what}{last}" + ("" if fresh else f"\n{'':14s}{why}"))
        return 0
    if args.check_docs:
        stale = [doc for doc, (old, new) in render_docs().items() if old != new]
        for doc in stale:
            print(f"{doc}: its tables differ from results/ (python bench/reproduce.py --write-docs)")
        return 1 if stale else 0
    ok = True
    t0 = time.perf_counter()
    for n in [] if args.no_run else names:
        ok &= run_section(SECTIONS[n], args.force)
    if not args.no_run:
        print(f"sections {', '.join(names)}: {_human(time.perf_counter() - t0)}" + ("" if ok else "; some FAILED"))
    if args.write_docs:
        for doc, (old, new) in render_docs().items():
            if old != new:
                (ROOT / doc).write_text(new)
                print(f"wrote {doc}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
