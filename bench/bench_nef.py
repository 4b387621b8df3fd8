"""Benchmark nspec's ``cpu`` target against Nengo 4.1.0 on the models (a)-(e) of REFERENCE.md section 4.

Run with ``python bench/bench_nef.py [--models a,b,c,d,e] [--quick] [--reps 3] [--json out.json]
[--blas-threads N] [--no-nengo] [--stability]``.
Nengo (``pip install nengo==4.1.0``) is an optional oracle imported only here; without it
the script measures nspec alone and says so.

For each model and peer, ``reps`` times (default 3; the median is reported; the repetitions
alternate between the peers, so that both see similar machine load):

- build time: compile + simulator construction with no decoder cache (cold). nspec:
  ``nspec.compile(spec, "cpu", cache=False)`` then ``art.simulator()``; Nengo:
  ``nengo.Simulator(net, progress_bar=False)`` with ``nengo.rc`` decoder_cache disabled;
- run speed in us/step: 0.1 s of warm-up, then ``run()`` until at least 5 s are simulated
  and at least 2 s of wall time have passed;
- (c) only: ``step()`` latency, 3,000 single steps from a Python loop (median and p99).

The same build is also timed as each peer's first build in a fresh process (this script with
``--fresh-build``; the peer's package and target imported untimed), ``reps`` times alternating.
For (d) also a warm nspec build: compile twice with ``cache=True`` (NSPEC_CACHE_DIR is a fresh
temporary directory for the run) and time the second compile + simulator construction.
Medians are the headline figures, means over the repetitions beside them. Each peer's accuracy,
over t = 0.1-5.1 s of its first repetition, at the best whole-step lag: (a)/(b) B's probe against
u through the same three lowpass filters (5, 5 and 10 ms); (d) the speed output against
min(|s[0:2]|, 1) through the model's filters; (e) the last ensemble against u through the
chain's 50 filters and the probe's; (c) the learned output's RMS, and the RMS of the two peers'
difference.

Inputs: both peers read precomputed input arrays (nspec its function inputs evaluated ahead
in blocks; Nengo ``PresentInput`` arrays made before its build, see bench/models.py).
Warm-up: both peers first build and run the same networks (copies of (a) with 10 neurons per
ensemble, (c) with 20 and with 600, (b) with 1200: every solver path the models take, the
large solves' included), so one-time process costs (imports, loading numba's compiled kernels,
first calls) are not counted in the in-process build times; the fresh-process builds count them.
Threads: ``--blas-threads N`` sets OPENBLAS/OMP/MKL_NUM_THREADS before numpy loads; nspec's
build takes its thread count from the same setting (nspec/nef/threads.py), so N = 1 makes both
peers single-threaded. The threads of each side are printed beside the ratios.
``--stability``: nspec's cold builds alone, alternately on the machine as it is and with a
second process keeping one core busy (a Python spin loop); goal: the busy median within 1.5x.
Exits 1 if a goal that was measured is missed.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path


def _early_blas_threads(argv):
    """--blas-threads N must take effect before numpy (and its BLAS) is imported."""
    for i, a in enumerate(argv):
        n = a.split("=", 1)[1] if a.startswith("--blas-threads=") else (
            argv[i + 1] if a == "--blas-threads" and i + 1 < len(argv) else None)
        if n is not None:
            for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ[var] = n


if __name__ == "__main__":
    _early_blas_threads(sys.argv[1:])

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(HERE.parent))

from models import DT, MODELS, TITLES, chain_rmse, channel_rmse, nengo_model, spec_text, speed_rmse  # noqa: E402
from nef_report import fmt, goals, markdown, print_model, ratio  # noqa: E402, F401  (reproduce.py reads markdown here)

WARMUP_S = 0.1
MIN_SIM_S = 5.0
MIN_WALL_S = 2.0
LATENCY_STEPS = 3000


# --------------------------------------------------------------------------- peers

class NspecPeer:
    name = "nspec"

    def __init__(self):
        import nspec
        from nspec.nef import threads

        self.nspec = nspec
        self.version = nspec.__version__
        self.threads = threads.available()  # decoder solves side by side, one BLAS thread each

    def spec(self, model):
        return self.nspec.loads(spec_text(model), path=f"bench_{model}.yaml")

    def build(self, model, cache=False):
        """(simulator, build seconds): compile + simulator construction."""
        spec = self.spec(model)
        t0 = time.perf_counter()
        art = self.nspec.compile(spec, "cpu", cache=cache)
        sim = art.simulator()
        return sim, time.perf_counter() - t0

    def run(self, sim, seconds, collect=True):
        """Run; the probe data of this call, {name: (steps, size)} plus 't' (nspec always returns it)."""
        return sim.run(seconds)

    def step(self, sim):
        sim.step()

    def close(self, sim):
        pass


class NengoPeer:
    name = "nengo"

    def __init__(self):
        import nengo

        from threadpoolctl import threadpool_info

        self.nengo = nengo
        self.version = nengo.__version__
        self.threads = max([i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"] or [1])
        # no decoder cache: every build solves its decoders (cold)
        nengo.rc["decoder_cache"]["enabled"] = "False"
        nengo.rc["progress"]["progress_bar"] = "False"

    def build(self, model, cache=False):
        net, probes = nengo_model(model)  # its input arrays are computed here, outside the build time
        t0 = time.perf_counter()
        sim = self.nengo.Simulator(net, dt=DT, progress_bar=False)
        elapsed = time.perf_counter() - t0
        sim._bench_probes = probes
        return sim, elapsed

    def run(self, sim, seconds, collect=True):
        n0 = sim.n_steps  # probes record every step
        sim.run(seconds)
        if not collect:  # reading sim.data copies every recorded step: keep it out of timed runs
            return None
        out = {name: np.asarray(sim.data[p][n0:]) for name, p in sim._bench_probes.items()}
        out["t"] = np.asarray(sim.trange()[n0:])
        return out

    def step(self, sim):
        sim.step()

    def close(self, sim):
        sim.close()


def source_fingerprint():
    """git HEAD and the sha256 (12 hex digits) of the cpu engine's sources, to tie numbers to code."""
    import hashlib
    import subprocess

    root = HERE.parent
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # read-only: never refresh the index
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, env=env).stdout.strip() or "?"
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "nspec"], cwd=root, capture_output=True,
                               text=True, timeout=10, env=env).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        head, dirty = "?", ""
    files = ["nspec/targets/cpu/engine.py", "nspec/targets/cpu/kernels.py", "nspec/nef/solvers.py",
             "nspec/nef/neurons.py", "nspec/passes/nef_build.py"]
    sums = []
    for f in files:
        try:
            sums.append(f"{Path(f).name} {hashlib.sha256((root / f).read_bytes()).hexdigest()[:12]}")
        except OSError:
            pass
    return f"git {head}" + (" + uncommitted changes under nspec/" if dirty else "") + "; " + ", ".join(sums)


# (model, its ensembles' size, the warm-up copy's size): small solves, a 600-neuron 13-D one (nspec: the
# float32 Gram matrix, from 512 unknowns) and a 1200-neuron 1-D one (nspec: conjugate gradients, from 1000), so
# the warm-up reaches every solver path the models take
WARM_UP = (("a", 100, 10), ("c", 1000, 20), ("c", 1000, 600), ("b", 1000, 1200))


def warm_up_process(peer):
    """Build and run the same networks in both peers, so later builds do not pay one-time process costs:
    copies of (a), (c) and (b) with the sizes of WARM_UP, which take each solver path of the models."""
    for model, n, small in WARM_UP:
        if peer.name == "nspec":
            text = spec_text(model).replace(f"n_neurons: {n}", f"n_neurons: {small}")
            art = peer.nspec.compile(peer.nspec.loads(text, path=f"warmup_{model}.yaml"), "cpu", cache=False)
            sim = art.simulator()
        else:
            net, _ = nengo_model(model, n_neurons=small, input_s=1.0)
            sim = peer.nengo.Simulator(net, dt=DT, progress_bar=False)
        peer.run(sim, 0.01, collect=False)
        peer.step(sim)
        peer.close(sim)


# --------------------------------------------------------------------------- measuring

def timed_run(peer, sim, min_sim_s, min_wall_s, keep_s=0.0):
    """Run until >= min_sim_s simulated and >= min_wall_s wall; (us/step, steps, kept probe data)."""
    kept = [peer.run(sim, WARMUP_S)] if keep_s else []
    peer_run_steps = 0
    wall = 0.0
    chunk = min_sim_s
    while True:
        collect = bool(keep_s) and sum(len(d["t"]) for d in kept) * DT < keep_s
        t0 = time.perf_counter()
        data = peer.run(sim, chunk, collect)
        dt_wall = time.perf_counter() - t0
        if collect:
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
    """Median, p99 and mean (us) of n single step() calls from a Python loop."""
    step = peer.step
    times = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        step(sim)
        times[i] = clock() - t0
    return float(np.median(times) / 1e3), float(np.percentile(times, 99) / 1e3), float(np.mean(times) / 1e3)


def measure_rep(peer, model, rep, quick):
    """One repetition for one peer: build, warm-up, timed run, (c) step() latency, (a)/(b) RMSE."""
    min_sim = 0.5 if quick else MIN_SIM_S
    min_wall = 0.0 if quick else MIN_WALL_S
    n_lat = 300 if quick else LATENCY_STEPS
    gc.collect()
    sim, build_s = peer.build(model)
    out = {"build_s": build_s}
    keep = 5.2 if rep == 0 else 0.0
    if keep:
        # the warm-up (0.1 s) and the first 5.1 s are kept for the accuracy window 0.1-5.1 s
        us, steps, data = timed_run(peer, sim, max(min_sim, 5.1), min_wall, keep_s=keep)
        out.update(accuracy(model, data))
        del data
    else:
        peer.run(sim, WARMUP_S, collect=False)
        us, steps, _ = timed_run(peer, sim, min_sim, min_wall)
    out["us_per_step"] = us
    if model == "c":
        out["step_median_us"], out["step_p99_us"], out["step_mean_us"] = step_latency(peer, sim, n_lat)
    peer.close(sim)
    del sim
    gc.collect()
    print(f"    {peer.name} rep {rep + 1}: build {build_s:.3f} s, {us:.1f} us/step ({steps} steps)"
          + (f", step() median {out['step_median_us']:.1f} us p99 {out['step_p99_us']:.1f} us"
             if model == "c" else "")
          + (f", RMSE {out['rmse'][0]:.4f} at lag {out['rmse'][1]}" if "rmse" in out else "")
          + f"  [load {os.getloadavg()[0]:.1f}]", flush=True)
    return out


def accuracy(model, data):
    """Each peer's accuracy on its own run: (a), (b) the channel's RMSE, (d) the speed output's, (e) the chain's
    last ensemble's (each with its best lag); (c) its learned output, kept for the comparison between peers."""
    t = data["t"]
    if model in ("a", "b"):
        return {"rmse": channel_rmse(t, data["b"])}
    if model == "d":
        return {"rmse": speed_rmse(t, data["speed"][:, 0])}
    if model == "e":
        return {"rmse": chain_rmse(t, data["last"][:, 0])}
    keep = (t >= 0.1 - 1e-9) & (t <= 5.1 + 1e-9)
    out = np.asarray(data["out"])[keep]
    return {"out_rms": float(np.sqrt(np.mean(out ** 2))), "out_trace": out[::10]}


def _mean_beside(res, rs, key, name):
    res[name] = statistics.fmean(r[key] for r in rs)


def measure(peers, model, reps, quick):
    """Repetitions interleaved across peers (nspec, nengo, nspec, ...), so both see similar load."""
    runs = {p.name: [] for p in peers}
    for rep in range(reps):
        for p in peers:
            runs[p.name].append(measure_rep(p, model, rep, quick))
    results = {}
    for name, rs in runs.items():
        res = {"build_s": statistics.median(r["build_s"] for r in rs),
               "us_per_step": statistics.median(r["us_per_step"] for r in rs),
               "builds": [r["build_s"] for r in rs], "speeds": [r["us_per_step"] for r in rs]}
        _mean_beside(res, rs, "build_s", "build_mean_s")
        _mean_beside(res, rs, "us_per_step", "us_per_step_mean")
        if model == "c":
            res["step_median_us"] = statistics.median(r["step_median_us"] for r in rs)
            res["step_p99_us"] = statistics.median(r["step_p99_us"] for r in rs)
            res["step_mean_us"] = statistics.median(r["step_mean_us"] for r in rs)
            res["step_medians"] = [r["step_median_us"] for r in rs]
            res["step_p99s"] = [r["step_p99_us"] for r in rs]
        if "rmse" in rs[0]:
            res["rmse"], res["rmse_lag"] = rs[0]["rmse"]
        if "out_rms" in rs[0]:
            res["out_rms"] = rs[0]["out_rms"]
        results[name] = res
    if model == "c" and "nspec" in runs and "nengo" in runs:
        a, b = runs["nspec"][0]["out_trace"], runs["nengo"][0]["out_trace"]
        results["out_difference_rms"] = float(np.sqrt(np.mean((a - b) ** 2))) if a.shape == b.shape else None
    if "nspec" in runs and "nengo" in runs:
        paired = {}
        for key in ("build_s", "us_per_step", "step_median_us", "step_p99_us"):
            if key in runs["nspec"][0]:
                paired[key] = statistics.median(g[key] / n[key] for n, g in zip(runs["nspec"], runs["nengo"]))
        results["paired"] = paired
    return results


def fresh_build(name, model):
    """The first build in this process, after importing the peer's package and target (untimed)."""
    if name == "nspec":
        peer = NspecPeer()
        import nspec.targets.cpu.engine  # noqa: F401
    else:
        peer = NengoPeer()
        import nengo.builder  # noqa: F401
    return peer.build(model)[1]


def fresh_builds(peers, model, reps, blas_threads):
    """Each peer's first build in a fresh process, ``reps`` times, alternating: {peer: [seconds]}."""
    argv = [sys.executable, str(Path(__file__).resolve()), "--fresh-build"]
    extra = ["--blas-threads", str(blas_threads)] if blas_threads else []
    out = {p.name: [] for p in peers}
    for _ in range(reps):
        for p in peers:
            r = subprocess.run([*argv, p.name, model, *extra], capture_output=True, text=True, timeout=1800,
                               env={**os.environ, "PYTHONPATH": os.pathsep.join(
                                   x for x in (str(HERE.parent), os.environ.get("PYTHONPATH")) if x)})
            if r.returncode != 0:
                raise SystemExit(f"{p.name}'s fresh build of ({model}) failed:\n{r.stderr[-2000:]}")
            out[p.name].append(float(r.stdout.split()[-1]))
    print("    first builds in fresh processes: " + "; ".join(
        f"{k} {', '.join(f'{v:.3f}' for v in vs)} s" for k, vs in out.items()), flush=True)
    return out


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


def busy_core():
    """A second process that keeps one core busy (a Python spin loop) until it is stopped."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)


def stability(peer, models, reps):
    """nspec cold builds, alternately on the machine as it is and beside a busy core: {model: {...}}."""
    out = {}
    for m in models:
        quiet, busy = [], []
        for _ in range(reps):
            gc.collect()
            quiet.append(peer.build(m)[1])
            spinner = busy_core()
            try:
                time.sleep(0.2)  # let it reach the core
                gc.collect()
                busy.append(peer.build(m)[1])
            finally:
                spinner.kill()
                spinner.wait()
        q, b = statistics.median(quiet), statistics.median(busy)
        out[m] = {"build_s": q, "busy_build_s": b, "ratio": b / q, "builds": quiet, "busy_builds": busy,
                  "load_avg": os.getloadavg()[0]}
        print(f"    {TITLES[m]}: build {q:.3f} s as is, {b:.3f} s beside a busy core: {b / q:.2f}x "
              f"({'PASS' if b / q <= 1.5 else 'FAIL'}, goal <= 1.5x)  [load {os.getloadavg()[0]:.1f}]", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=",".join(MODELS), help="comma-separated subset of a,b,c,d,e")
    ap.add_argument("--quick", action="store_true", help="short runs, one repetition: a smoke test")
    ap.add_argument("--reps", type=int, default=None, help="repetitions per measurement (default 3; 1 with --quick)")
    ap.add_argument("--no-nengo", action="store_true", help="measure nspec alone")
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--blas-threads", type=int, default=None,
                    help="set OPENBLAS/OMP/MKL_NUM_THREADS for both peers; nspec's build threads follow it "
                         "(default: the libraries' own, the core count)")
    ap.add_argument("--fresh-build", nargs=2, metavar=("PEER", "MODEL"), help=argparse.SUPPRESS)
    ap.add_argument("--stability", action="store_true",
                    help="only nspec's cold builds, as is and beside a second process busy on one core")
    args = ap.parse_args(argv)
    if args.fresh_build:
        print(f"{fresh_build(*args.fresh_build):.6f}")
        return 0
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    bad = [m for m in models if m not in MODELS]
    if bad:
        ap.error(f"unknown model(s) {', '.join(bad)}; valid: {', '.join(MODELS)}")
    reps = args.reps or (1 if args.quick else 3)

    # an empty decoder cache for this run (the warm build of (d) fills it)
    cache_dir = tempfile.TemporaryDirectory(prefix="nspec-bench-cache-")
    os.environ["NSPEC_CACHE_DIR"] = cache_dir.name

    peers = [NspecPeer()]
    if args.stability:
        print(f"nspec {peers[0].version}: build stability, {reps} builds each way, nspec threads "
              f"{peers[0].threads}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}", flush=True)
        warm_up_process(peers[0])
        res = stability(peers[0], models, reps)
        if args.json:
            Path(args.json).write_text(json.dumps({"meta": {"cpus": os.cpu_count(), "threads": peers[0].threads,
                                                            "sources": source_fingerprint()},
                                                   "stability": res}, indent=1) + "\n")
        cache_dir.cleanup()
        return 1 if any(r["ratio"] > 1.5 for r in res.values()) else 0
    if args.no_nengo:
        print("Nengo: skipped (--no-nengo); measuring nspec alone")
    else:
        try:
            peers.append(NengoPeer())
        except ImportError as e:
            print(f"Nengo is not installed ({e}); measuring nspec alone. "
                  "Install the oracle with: pip install nengo==4.1.0")
    load = load_start = os.getloadavg()
    print(f"nspec {peers[0].version}" + (f", nengo {peers[1].version}" if len(peers) > 1 else "")
          + f"; python {platform.python_version()}, numpy {np.__version__}; {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; reps {reps}"
          + (f"; BLAS threads {args.blas_threads}" if args.blas_threads else "; BLAS threads: library default")
          + (" (quick)" if args.quick else ""), flush=True)
    threads = f"nspec {peers[0].threads} (decoder solves side by side, 1 BLAS thread each)" + (
        f", Nengo {peers[1].threads} (BLAS)" if len(peers) > 1 else "")
    print(f"threads: {threads}; inputs: precomputed arrays on both sides; warm-up: the same networks in both "
          "peers (" + ", ".join(f"({m}) with {k} neurons per ensemble" for m, _, k in WARM_UP) + ")", flush=True)
    fingerprint = source_fingerprint()
    print(f"nspec sources: {fingerprint}")
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    print(f"started {started}")
    for p in peers:
        t0 = time.perf_counter()
        warm_up_process(p)
        print(f"  {p.name}: process warm-up {time.perf_counter() - t0:.2f} s (not counted)", flush=True)

    results: dict = {}
    for m in models:
        print(f"\n== {TITLES[m]}", flush=True)
        results[m] = measure(peers, m, reps, args.quick)
        for name, bs in fresh_builds(peers, m, reps, args.blas_threads).items():
            results[m][name].update(fresh_build_s=statistics.median(bs), fresh_build_mean_s=statistics.fmean(bs),
                                    fresh_builds=bs)
        if m == "d":
            w, ws = warm_build(peers[0], m, reps)
            results[m]["nspec"]["warm_build_s"] = w
            results[m]["nspec"]["warm_builds"] = ws
            print(f"    nspec warm builds: {', '.join(f'{x:.3f}' for x in ws)} s", flush=True)

    print("\n" + "=" * 72)
    for m in models:
        print_model(m, results[m], threads)
    goal_rows = goals(results)
    print("\nGoals:")
    for desc, val, ok in goal_rows:
        print(f"  {'----' if ok is None else ('PASS' if ok else 'FAIL')}  {desc}: {val}"
              + (" (not measured)" if ok is None else ""))
    load = os.getloadavg()
    print(f"\nload average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print("\nMarkdown:\n")
    print(markdown(results, goal_rows, threads))
    if args.json:
        meta = {"started": started, "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "sources": fingerprint, "load_average_end": list(load),
                "versions": {p.name: p.version for p in peers}, "reps": reps, "quick": args.quick,
                "cpus": os.cpu_count(), "threads": {p.name: p.threads for p in peers},
                "inputs": "precomputed arrays (nspec function inputs; Nengo PresentInput)",
                "warm_up": [f"({m}) with {small} neurons per ensemble" for m, _, small in WARM_UP],
                "load_average_start": list(load_start)}
        Path(args.json).write_text(json.dumps({"meta": meta, "results": results,
                                               "goals": [list(g) for g in goal_rows]}, indent=1) + "\n")
    cache_dir.cleanup()
    return 1 if any(ok is False for _, _, ok in goal_rows) else 0


if __name__ == "__main__":
    sys.exit(main())
