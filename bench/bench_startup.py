"""Start-up: how long a fresh process takes to its first result, measured as whole processes.

    python bench/bench_startup.py [--reps 5] [--json out.json]

Two cases, each run ``--reps`` times in a new Python process (the median counts):
- **validate**: ``nspec validate specs/examples/channel.yaml``, the installed command line.
  Goal: within 0.3 s of wall time.
- **first step**: ``import nspec``, compile model (a) of the NEF benchmarks (bench/models.py) for
  ``cpu``, make its simulator and take one step. Goal: the step done within 1.0 s of the process's
  spawn (the child prints time.time() after it); the whole process's wall time, its exit included,
  is printed beside it. Run with a warm
  decoder cache (the case of a user who runs a spec again; the cache lives in a temporary
  NSPEC_CACHE_DIR filled by one run before the timed ones) and with ``cache=False`` (a cold
  solve). numba's on-disk kernel cache is warm in both: one untimed run fills it, and with it
Python's bytecode cache (the children run without PYTHONDONTWRITEBYTECODE, as a user's shell).

Each figure is wall time (what a user waits) and CPU time (user + system of the child, which
other processes on a loaded machine inflate less than the wall time); the load average is
printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

FIRST_STEP = """
import sys, time
import nspec
sys.path.insert(0, {bench!r})
from models import spec_text
art = nspec.compile(nspec.loads(spec_text("a"), path="bench_a.yaml"), "cpu", cache={cache})
sim = art.simulator()
sim.step()
print(time.time())  # the first step is done: the parent takes its time from the spawn to here
"""


def _child(cmd: list[str], env: dict) -> tuple[float, float, float | None]:
    """Wall and CPU (user + system) seconds of one child process, and the seconds from its spawn to the
    time.time() it printed last (None if it printed none)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    spawn, t0 = time.time(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd[:3])} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    try:
        first = float(proc.stdout.split()[-1]) - spawn
    except (IndexError, ValueError):
        first = None
    return wall, cpu, first


def measure(name: str, cmd: list[str], env: dict, reps: int, goal: float, to_result: bool = False) -> dict:
    """``to_result``: the goal is on the time from the spawn to the result the child prints (its
    first step), not on the whole process, whose exit follows."""
    _child(cmd, env)  # fills numba's and (where used) the decoder cache; untimed
    runs = [_child(cmd, env) for _ in range(reps)]
    wall = statistics.median(r[0] for r in runs)
    cpu = statistics.median(r[1] for r in runs)
    first = statistics.median(r[2] for r in runs) if to_result else None
    judged = first if to_result else wall
    load = os.getloadavg()[0]
    verdict = "PASS" if judged <= goal else "FAIL"
    head = f"to the step {first:6.3f} s  " if to_result else ""
    print(f"{name:<28} {head}wall {wall:6.3f} s  cpu {cpu:6.3f} s  (median of {reps}; load {load:.1f})"
          f"  goal <= {goal} s {'to the step' if to_result else 'wall'}: {verdict}")
    return {"case": name, "wall_s": wall, "cpu_s": cpu, "to_first_step_s": first, "walls_s": [r[0] for r in runs],
            "cpus_s": [r[1] for r in runs], "load_avg": load, "goal_s": goal, "pass": judged <= goal}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=5, help="timed processes per case (default 5)")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args()

    cache_dir = tempfile.mkdtemp(prefix="nspec-startup-")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NSPEC_CACHE_DIR": cache_dir}
    # Python's default: compiled modules are cached. A shell with PYTHONDONTWRITEBYTECODE set (this
    # project's development machines) recompiles nspec's ~50 modules in every process (0.15 s).
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    nspec_cmd = shutil.which("nspec")
    validate = ([nspec_cmd] if nspec_cmd else [sys.executable, "-m", "nspec.cli"]) + [
        "validate", "specs/examples/channel.yaml"]
    bench = str(ROOT / "bench")
    try:
        results = [
            measure("validate channel.yaml", validate, env, args.reps, 0.3),
            measure("first step (a), warm cache", [sys.executable, "-c", FIRST_STEP.format(bench=bench, cache=True)],
                    env, args.reps, 1.0, to_result=True),
            measure("first step (a), cold solve", [sys.executable, "-c", FIRST_STEP.format(bench=bench, cache=False)],
                    env, args.reps, 1.0, to_result=True),
            measure("python -c pass (floor)", [sys.executable, "-c", "pass"], env, args.reps, 0.3),
        ]
    finally:
        shutil.rmtree(cache_dir, ignore_errors=True)
    if args.json:
        meta = {"cpu_count": os.cpu_count(), "python": sys.version.split()[0]}
        Path(args.json).write_text(json.dumps({"meta": meta, "results": results}, indent=2))


if __name__ == "__main__":
    main()
