"""Benchmark nspec's ``cpu`` target against Nengo 4.1.0 on the models (a)-(e) of REFERENCE.md section 4.

Run with ``python bench/bench_nef.py [--models a,b,c,d,e] [--quick] [--reps 3] [--json out.json]``.
Nengo (``pip install nengo==4.1.0``) is an optional oracle imported only here; without it
the script measures nspec alone and says so.

For each model and peer, ``reps`` times (default 3; the median is reported):

- build time: compile + simulator construction with no decoder cache (cold). nspec:
  ``nspec.compile(spec, "cpu", cache=False)`` then ``art.simulator()``; Nengo:
  ``nengo.Simulator(net, progress_bar=False)`` with ``nengo.rc`` decoder_cache disabled;
- run speed in us/step: 0.1 s of warm-up, then ``run()`` until at least 5 s are simulated
  and at least 2 s of wall time have passed;
- (c) only: ``step()`` latency, 3,000 single steps from a Python loop (median and p99).

For (d) also a warm nspec build: compile twice with ``cache=True`` (NSPEC_CACHE_DIR is a fresh
temporary directory for the run) and time the second compile + simulator construction.
For (a)/(b) the accuracy: RMSE over t = 0.1-5.1 s of B's probe against u through the same three
lowpass filters (5, 5 and 10 ms) at the best whole-step lag in 0-30.

Both peers first build and run a tiny throwaway network, so one-time process costs (imports,
loading numba's compiled kernels) are not counted in any model's build time.
Exits 1 if a goal that was measured is missed.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(HERE.parent))

from models import DT, MODELS, TITLES, channel_rmse, nengo_model, spec_text  # noqa: E402

WARMUP_S = 0.1
MIN_SIM_S = 5.0
MIN_WALL_S = 2.0
LATENCY_STEPS = 3000


# --------------------------------------------------------------------------- peers

class NspecPeer:
    name = "nspec"

    def __init__(self):
        import nspec

        self.nspec = nspec
        self.version = nspec.__version__

    def spec(self, model):
        return self.nspec.loads(spec_text(model), path=f"bench_{model}.yaml")

    def build(self, model, cache=False):
        """(simulator, build seconds): compile + simulator construction."""
        spec = self.spec(model)
        t0 = time.perf_counter()
        art = self.nspec.compile(spec, "cpu", cache=cache)
        sim = art.simulator()
        return sim, time.perf_counter() - t0

    def run(self, sim, seconds):
        """Run and return the probe data of this call: {name: (steps, size)} plus 't'."""
        return sim.run(seconds)

    def step(self, sim):
        sim.step()

    def close(self, sim):
        pass


class NengoPeer:
    name = "nengo"

    def __init__(self):
        import nengo

        self.nengo = nengo
        self.version = nengo.__version__
        # no decoder cache: every build solves its decoders (cold)
        nengo.rc["decoder_cache"]["enabled"] = "False"
        nengo.rc["progress"]["progress_bar"] = "False"

    def build(self, model, cache=False):
        net, probes = nengo_model(model)
        t0 = time.perf_counter()
        sim = self.nengo.Simulator(net, dt=DT, progress_bar=False)
        elapsed = time.perf_counter() - t0
        sim._bench_probes = probes
        sim._bench_seen = 0
        return sim, elapsed

    def run(self, sim, seconds):
        sim.run(seconds)
        n0 = sim._bench_seen
        out = {name: np.asarray(sim.data[p][n0:]) for name, p in sim._bench_probes.items()}
        out["t"] = np.asarray(sim.trange()[n0:])
        sim._bench_seen = len(out["t"]) + n0
        return out

    def step(self, sim):
        sim.step()

    def close(self, sim):
        sim.close()


def warm_up_process(peer):
    """Build and run a tiny network once, so later builds do not pay one-time process costs."""
    if peer.name == "nspec":
        text = spec_text("a").replace("n_neurons: 100", "n_neurons: 10")
        sim = peer.nspec.compile(peer.nspec.loads(text, path="warmup.yaml"), "cpu", cache=False).simulator()
        sim.run(0.01)
        sim.step()
        # also touch the PES, multi-D and function paths once
        for m in ("c",):
            t = spec_text(m).replace("n_neurons: 1000", "n_neurons: 20")
            s = peer.nspec.compile(peer.nspec.loads(t, path="warmup_c.yaml"), "cpu", cache=False).simulator()
            s.run(0.01)
            s.step()
    else:
        nengo = peer.nengo
        with nengo.Network(seed=0) as net:
            a = nengo.Ensemble(10, 1)
            nengo.Connection(nengo.Node(0.5), a)
            nengo.Probe(a, synapse=0.01)
        with nengo.Simulator(net, progress_bar=False) as sim:
            sim.run(0.01)
            sim.step()


# --------------------------------------------------------------------------- measuring

def timed_run(peer, sim, min_sim_s, min_wall_s, keep_s=0.0):
    """Run until >= min_sim_s simulated and >= min_wall_s wall; (us/step, steps, kept probe data)."""
    kept = [peer.run(sim, WARMUP_S)] if keep_s else []
    peer_run_steps = 0
    wall = 0.0
    chunk = min_sim_s
    while True:
        t0 = time.perf_counter()
        data = peer.run(sim, chunk)
        dt_wall = time.perf_counter() - t0
        if keep_s and sum(len(d["t"]) for d in kept) * DT < keep_s:
            kept.append(data)
        steps = int(round(chunk / DT))
        peer_run_steps += steps
        wall += dt_wall
        del data
        if peer_run_steps * DT >= min_sim_s - 1e-9 and wall >= min_wall_s:
            break
        # the wall time still missing, from the rate so far (+10%), at least 0.1 s simulated
        per_step = wall / peer_run_steps
        chunk = max(0.1, round((min_wall_s - wall) / per_step * 1.1) * DT)
    merged = None
    if kept:
        merged = {k: np.concatenate([d[k] for d in kept]) for k in kept[0]}
    return wall / peer_run_steps * 1e6, peer_run_steps, merged


def step_latency(peer, sim, n):
    """Median and p99 (us) of n single step() calls from a Python loop."""
    step = peer.step
    times = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        step(sim)
        times[i] = clock() - t0
    return float(np.median(times) / 1e3), float(np.percentile(times, 99) / 1e3)


def measure(peer, model, reps, quick):
    min_sim = 0.5 if quick else MIN_SIM_S
    min_wall = 0.0 if quick else MIN_WALL_S
    n_lat = 300 if quick else LATENCY_STEPS
    builds, speeds, lat_med, lat_p99, rmse = [], [], [], [], []
    for rep in range(reps):
        gc.collect()
        sim, build_s = peer.build(model)
        builds.append(build_s)
        keep = 5.2 if (model in ("a", "b") and rep == 0) else 0.0
        if keep:
            min_sim_rep = max(min_sim, 5.1)
            # warm-up is part of the kept record here: timed_run does it itself
            us, steps, data = timed_run(peer, sim, min_sim_rep, min_wall, keep_s=keep)
            rmse.append(channel_rmse(data["t"], data["b"]))
        else:
            peer.run(sim, WARMUP_S)
            us, steps, _ = timed_run(peer, sim, min_sim, min_wall)
        speeds.append(us)
        if model == "c":
            med, p99 = step_latency(peer, sim, n_lat)
            lat_med.append(med)
            lat_p99.append(p99)
        peer.close(sim)
        del sim
        gc.collect()
        print(f"    {peer.name} rep {rep + 1}: build {build_s:.3f} s, {us:.1f} us/step ({steps} steps)"
              + (f", step() median {lat_med[-1]:.1f} us p99 {lat_p99[-1]:.1f} us" if model == "c" else "")
              + (f", RMSE {rmse[-1][0]:.4f} at lag {rmse[-1][1]}" if keep else ""), flush=True)
    res = {"build_s": statistics.median(builds), "us_per_step": statistics.median(speeds),
           "builds": builds, "speeds": speeds}
    if lat_med:
        res["step_median_us"] = statistics.median(lat_med)
        res["step_p99_us"] = statistics.median(lat_p99)
    if rmse:
        res["rmse"], res["rmse_lag"] = rmse[0]
    return res


def warm_build(peer, model, reps):
    """nspec: compile with the decoder cache (filling it), then time cache=True builds."""
    sim, _ = peer.build(model, cache=True)
    del sim
    times = []
    for _ in range(reps):
        gc.collect()
        sim, t = peer.build(model, cache=True)
        times.append(t)
        del sim
    return statistics.median(times), times


# --------------------------------------------------------------------------- report

def ratio(nengo_value, nspec_value):
    if nengo_value is None or nspec_value is None or nspec_value <= 0:
        return None
    return nengo_value / nspec_value


def fmt(v, spec="{:.3f}"):
    return "-" if v is None else spec.format(v)


def print_model(model, res):
    ns, ng = res.get("nspec"), res.get("nengo")
    print(f"\n{TITLES[model]}")
    rows = [("build (s)", "build_s", "{:.3f}"), ("run (us/step)", "us_per_step", "{:.1f}")]
    if model == "c":
        rows += [("step() median (us)", "step_median_us", "{:.1f}"), ("step() p99 (us)", "step_p99_us", "{:.1f}")]
    if model in ("a", "b"):
        rows += [("RMSE", "rmse", "{:.4f}")]
    print(f"  {'':22s} {'nspec':>10s} {'nengo':>10s} {'nengo/nspec':>12s}")
    for label, key, spec in rows:
        a = ns.get(key) if ns else None
        b = ng.get(key) if ng else None
        r = None if key == "rmse" else ratio(b, a)
        print(f"  {label:22s} {fmt(a, spec):>10s} {fmt(b, spec):>10s} {fmt(r, '{:.2f}x'):>12s}")
    if ns and "warm_build_s" in ns:
        print(f"  {'warm build (s)':22s} {ns['warm_build_s']:>10.3f}")


def goals(results):
    """[(description, value text, PASS/FAIL or None when not measured)]."""
    out = []

    def get(model, peer, key):
        return results.get(model, {}).get(peer, {}).get(key)

    r = ratio(get("c", "nengo", "step_median_us"), get("c", "nspec", "step_median_us"))
    out.append(("(c) step() median >= 8x faster than Nengo", fmt(r, "{:.2f}x"), None if r is None else r >= 8))
    r = ratio(get("e", "nengo", "us_per_step"), get("e", "nspec", "us_per_step"))
    out.append(("(e) >= 8x faster per step than Nengo", fmt(r, "{:.2f}x"), None if r is None else r >= 8))
    r = ratio(get("d", "nengo", "build_s"), get("d", "nspec", "build_s"))
    out.append(("(d) cold build >= 4x faster than Nengo", fmt(r, "{:.2f}x"), None if r is None else r >= 4))
    w = get("d", "nspec", "warm_build_s")
    out.append(("(d) warm (cached) nspec build < 0.3 s", fmt(w, "{:.3f} s"), None if w is None else w < 0.3))
    return out


def markdown(results, goal_rows):
    lines = ["| model | nspec build (s) | nengo build (s) | build ratio | nspec µs/step | nengo µs/step "
             "| step ratio | other |", "|---|---|---|---|---|---|---|---|"]
    for m, res in results.items():
        ns, ng = res.get("nspec", {}), res.get("nengo", {})
        other = []
        if m == "c":
            other.append(f"step() median {fmt(ns.get('step_median_us'), '{:.1f}')} / "
                         f"{fmt(ng.get('step_median_us'), '{:.1f}')} µs "
                         f"({fmt(ratio(ng.get('step_median_us'), ns.get('step_median_us')), '{:.2f}x')}), "
                         f"p99 {fmt(ns.get('step_p99_us'), '{:.1f}')} / {fmt(ng.get('step_p99_us'), '{:.1f}')} µs "
                         f"({fmt(ratio(ng.get('step_p99_us'), ns.get('step_p99_us')), '{:.2f}x')})")
        if m in ("a", "b"):
            other.append(f"RMSE {fmt(ns.get('rmse'), '{:.4f}')} (lag {ns.get('rmse_lag', '-')}) / "
                         f"{fmt(ng.get('rmse'), '{:.4f}')} (lag {ng.get('rmse_lag', '-')})")
        if "warm_build_s" in ns:
            other.append(f"nspec warm build {ns['warm_build_s']:.3f} s")
        lines.append(f"| {TITLES[m]} | {fmt(ns.get('build_s'))} | {fmt(ng.get('build_s'))} | "
                     f"{fmt(ratio(ng.get('build_s'), ns.get('build_s')), '{:.2f}x')} | "
                     f"{fmt(ns.get('us_per_step'), '{:.1f}')} | {fmt(ng.get('us_per_step'), '{:.1f}')} | "
                     f"{fmt(ratio(ng.get('us_per_step'), ns.get('us_per_step')), '{:.2f}x')} | "
                     f"{'; '.join(other)} |")
    lines += ["", "| goal | measured | result |", "|---|---|---|"]
    for desc, val, ok in goal_rows:
        lines.append(f"| {desc} | {val} | {'not measured' if ok is None else ('PASS' if ok else 'FAIL')} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=",".join(MODELS), help="comma-separated subset of a,b,c,d,e")
    ap.add_argument("--quick", action="store_true", help="short runs, one repetition: a smoke test")
    ap.add_argument("--reps", type=int, default=None, help="repetitions per measurement (default 3; 1 with --quick)")
    ap.add_argument("--no-nengo", action="store_true", help="measure nspec alone")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    bad = [m for m in models if m not in MODELS]
    if bad:
        ap.error(f"unknown model(s) {', '.join(bad)}; valid: {', '.join(MODELS)}")
    reps = args.reps or (1 if args.quick else 3)

    # an empty decoder cache for this run (the warm build of (d) fills it)
    cache_dir = tempfile.TemporaryDirectory(prefix="nspec-bench-cache-")
    os.environ["NSPEC_CACHE_DIR"] = cache_dir.name

    peers = [NspecPeer()]
    if args.no_nengo:
        print("Nengo: skipped (--no-nengo); measuring nspec alone")
    else:
        try:
            peers.append(NengoPeer())
        except ImportError as e:
            print(f"Nengo is not installed ({e}); measuring nspec alone. "
                  "Install the oracle with: pip install nengo==4.1.0")
    load = os.getloadavg()
    print(f"nspec {peers[0].version}" + (f", nengo {peers[1].version}" if len(peers) > 1 else "")
          + f"; python {platform.python_version()}, numpy {np.__version__}; {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; reps {reps}"
          + (" (quick)" if args.quick else ""), flush=True)
    for p in peers:
        t0 = time.perf_counter()
        warm_up_process(p)
        print(f"  {p.name}: process warm-up {time.perf_counter() - t0:.2f} s (not counted)", flush=True)

    results: dict = {}
    for m in models:
        print(f"\n== {TITLES[m]}", flush=True)
        results[m] = {}
        for p in peers:
            results[m][p.name] = measure(p, m, reps, args.quick)
        if m == "d":
            w, ws = warm_build(peers[0], m, reps)
            results[m]["nspec"]["warm_build_s"] = w
            results[m]["nspec"]["warm_builds"] = ws
            print(f"    nspec warm builds: {', '.join(f'{x:.3f}' for x in ws)} s", flush=True)

    print("\n" + "=" * 72)
    for m in models:
        print_model(m, results[m])
    goal_rows = goals(results)
    print("\nGoals:")
    for desc, val, ok in goal_rows:
        print(f"  {'----' if ok is None else ('PASS' if ok else 'FAIL')}  {desc}: {val}"
              + (" (not measured)" if ok is None else ""))
    load = os.getloadavg()
    print(f"\nload average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print("\nMarkdown:\n")
    print(markdown(results, goal_rows))
    if args.json:
        meta = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "versions": {p.name: p.version for p in peers}, "reps": reps, "quick": args.quick,
                "cpus": os.cpu_count()}
        Path(args.json).write_text(json.dumps({"meta": meta, "results": results,
                                               "goals": [list(g) for g in goal_rows]}, indent=1) + "\n")
    cache_dir.cleanup()
    return 1 if any(ok is False for _, _, ok in goal_rows) else 0


if __name__ == "__main__":
    sys.exit(main())
