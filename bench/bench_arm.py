"""What the adaptive arm's network costs per control step (issue 7's goal: <= 30 us median on cpu, <= 200 us on loihi).

Run: python bench/bench_arm.py [--steps N] [--targets cpu,loihi,torch]

The states and errors are a real reach: the PD controller drives specs/arm/arm6.xml
with its 0.9 kg payload for one reach (1,500 control steps) and the joint
positions, velocities and -u_pd of every step are recorded. Each target's
simulator then takes those inputs, one ``step()`` a control step, from a Python
loop exactly as the reach loop calls it, learning all the time; the times are
of ``step()`` alone (for loihi, the host's hypersphere projection
``to_sphere`` is counted too, as the reach loop counts it). The first 200
steps are a warm-up. Printed: median, p99, mean (us).

When Nengo is installed, the same network (1000 LIF neurons, 13-D, encoders
on the sphere surface, triangular(0.3, 0.5, 0.7) intercepts, 200-400 Hz,
PES with learning rate 1e-3 from a zero function) is stepped the same way in
the same run, with the projection done on the host in a Node, and the ratio
is printed. Nengo's ``Simulator.step()`` is what a host loop calls.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "specs" / "arm"
GOALS = {"cpu": 30.0, "loihi": 200.0}


def record_reach():
    """(q, dq, error) of each control step of one PD reach with the payload."""
    import nspec
    from nspec.robots import arm

    ls = nspec.load(ARM / "arm_adaptive.yaml")
    s = arm.setup_from_spec(ls, {"reaches": 1})
    rec = []

    class Recorder:
        def step(self, feed):
            rec.append((feed["q"].copy(), feed["dq"].copy(), feed["ctrl_error"].copy()))
            return {"u_adapt": np.zeros(6)}

    arm.reach_loop(s, Recorder(), timings=False)
    return [np.array(x) for x in zip(*rec)]


def time_steps(step, feeds, warmup: int = 200) -> np.ndarray:
    clock = time.perf_counter
    out = np.empty(len(feeds))
    for i, f in enumerate(feeds):
        a = clock()
        step(f)
        out[i] = clock() - a
    return out[warmup:] * 1e6


def nspec_steps(target: str, q, dq, err, n: int) -> np.ndarray:
    import nspec
    from nspec.robots import arm

    if target == "loihi":
        from nspec.nef.projection import to_sphere

        ls = nspec.load(ARM / "arm_adaptive_host_projection.yaml")
        sim = nspec.compile(ls, "loihi").simulator()
        means, scales = (np.asarray(v) for v in arm.projection_from_limits(arm.setup_from_spec(ls).model))

        def step(f):
            return sim.step({"state": to_sphere(np.concatenate(f[:2]), means, scales), "ctrl_error": f[2]})
    else:
        sim = nspec.compile(nspec.load(ARM / "arm_adaptive.yaml"), target).simulator()

        def step(f):
            return sim.step({"q": f[0], "dq": f[1], "ctrl_error": f[2]})
    feeds = [(q[i % len(q)], dq[i % len(q)], err[i % len(q)]) for i in range(n)]
    return time_steps(step, feeds)


def nengo_steps(q, dq, err, n: int) -> np.ndarray:
    import nengo
    from nengo.dists import ScatteredHypersphere

    from nspec.nef.projection import to_sphere
    from nspec.robots import arm

    ls_means, ls_scales = (np.asarray(v) for v in arm.projection_from_limits(
        arm.setup_from_spec(__import__("nspec").load(ARM / "arm_adaptive.yaml")).model))
    state = {"x": np.zeros(12), "e": np.zeros(6)}
    with nengo.Network(seed=0) as net:
        inp = nengo.Node(lambda t: to_sphere(state["x"], ls_means, ls_scales))
        error = nengo.Node(lambda t: state["e"])
        ens = nengo.Ensemble(1000, 13, encoders=ScatteredHypersphere(surface=True),
                             intercepts=nengo.dists.Samples(np.random.default_rng(0).triangular(0.3, 0.5, 0.7, 1000)),
                             max_rates=nengo.dists.Uniform(200, 400),
                             eval_points=ScatteredHypersphere(surface=True))
        out = nengo.Node(size_in=6)
        nengo.Connection(inp, ens, synapse=None)
        c = nengo.Connection(ens, out, function=lambda x: np.zeros(6), synapse=None,
                             learning_rule_type=nengo.PES(learning_rate=1e-3))
        nengo.Connection(error, c.learning_rule, synapse=None)
    sim = nengo.Simulator(net, dt=0.001, progress_bar=False)

    def step(f):
        state["x"] = np.concatenate(f[:2])
        state["e"] = f[2]
        sim.step()

    feeds = [(q[i % len(q)], dq[i % len(q)], err[i % len(q)]) for i in range(n)]
    with sim:
        return time_steps(step, feeds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6000, help="control steps per target (default 6000)")
    ap.add_argument("--targets", default="cpu,loihi,torch", help="comma-separated (default cpu,loihi,torch)")
    args = ap.parse_args(argv)
    q, dq, err = record_reach()
    rows = {}
    for t in args.targets.split(","):
        rows[t] = nspec_steps(t, q, dq, err, args.steps)
    try:
        rows["nengo"] = nengo_steps(q, dq, err, args.steps)
    except ImportError:
        print("(Nengo not installed: no peer row)")
    ok = True
    print(f"{'':8s} {'median us':>10s} {'p99 us':>9s} {'mean us':>9s} {'vs Nengo':>9s}  goal")
    for t, us in rows.items():
        med = float(np.median(us))
        ratio = f"{np.median(rows['nengo']) / med:.1f}x" if "nengo" in rows and t != "nengo" else ""
        goal = GOALS.get(t)
        status = "" if goal is None else f"<= {goal:g} us median: {'PASS' if med <= goal else 'FAIL'}"
        ok &= goal is None or med <= goal
        print(f"{t:8s} {med:10.1f} {np.percentile(us, 99):9.1f} {us.mean():9.1f} {ratio:>9s}  {status}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
