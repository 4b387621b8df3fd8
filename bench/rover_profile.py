"""Where a rover closed-loop step's wall time goes: rendering, the network, physics, the rest.

    python bench/rover_profile.py specs/rover/rover_full.yaml --target loihi --duration 3 [--json out.json]

Compiles the spec for the target, runs the closed loop (nspec.robots.loop.run) for
``--duration`` simulated seconds after a 0.2 s warm-up run (numba compiles, first renders),
and times each call of the world's camera render, the simulator's step() and the world's
physics step; "loop and task" is the rest of the loop's wall time (sensor reads, the task,
recording). Prints a markdown table in ms a step and the machine's load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")


def timed(fn, acc: dict, key: str):
    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[key] = acc.get(key, 0.0) + time.perf_counter() - t0
            acc[key + " calls"] = acc.get(key + " calls", 0) + 1
    return wrapper


def profile(spec: str, target: str, duration: float, seed: int) -> dict:
    import nspec
    from nspec.robots import loop

    art = nspec.compile(spec, target)
    s = loop.setup(art.robot.robot, art.robot.mjcf_path, art.graph.dt, seed=seed)
    sim = art.simulator()
    loop.run(s, sim, 0.2)  # warm-up: compiles, renderer start
    s.reset()
    sim = art.simulator()
    acc: dict = {}
    w = s.world
    w.render = timed(w.render, acc, "render")
    w.step = timed(w.step, acc, "physics")
    sim.step = timed(sim.step, acc, "network")
    res = loop.run(s, sim, duration)
    n = res.steps
    out = {k: acc.get(k, 0.0) * 1e3 / n for k in ("render", "network", "physics")}
    out["loop and task"] = res.wall_s * 1e3 / n - sum(out.values())
    out["total"] = res.wall_s * 1e3 / n
    return {"spec": spec, "target": target, "steps": n, "ms_a_step": out, "renders": acc.get("render calls", 0),
            "realtime_factor": res.metrics["realtime_factor"], "load_average": list(os.getloadavg())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec")
    ap.add_argument("--target", default="cpu")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    r = profile(args.spec, args.target, args.duration, args.seed)
    cols = list(r["ms_a_step"])
    print(f"| spec | target | {' | '.join(cols)} | renders |")
    print("|---" * (len(cols) + 3) + "|")
    print(f"| `{Path(r['spec']).stem}` | {r['target']} | " + " | ".join(f"{r['ms_a_step'][c]:.2f}" for c in cols)
          + f" | {r['renders']} in {r['steps']} steps |")
    print(f"ms a step over {r['steps']} steps; load average {', '.join(f'{x:.1f}' for x in r['load_average'])}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
