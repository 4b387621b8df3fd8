"""The ``loihi`` target's emulator against NengoLoihi's emulator, on models (a) and (c) of bench/models.py.

Run: python bench/bench_loihi.py [--nengo-loihi PYTHON] [--reps 3] [--threads 1] [--json FILE]

Both sides run under the same process conditions: every measurement is a fresh
process of its own (nspec: this script with ``--worker``; NengoLoihi 1.1.0, which
needs numpy < 2, in its interpreter, default /tmp/nlvenv/bin/python, made with
``python3 -m venv /tmp/nlvenv && /tmp/nlvenv/bin/pip install nengo-loihi==1.1.0
nengo==3.2.0 "numpy<2"``), in two modes, each reported:

- **fresh**: the package imported (nspec with its loihi emulator modules; nengo and
  nengo_loihi), then the model's build timed: the first build in the process, so it
  pays what a first build pays (loading compiled kernels, first calls);
- **warm**: the process first builds and runs model (a) for 0.1 s untimed, then the
  model's build is timed.

In each: build time (nspec: ``nspec.compile(spec, "loihi", cache=False)`` and
``art.simulator()``; NengoLoihi: ``nengo_loihi.Simulator``), the µs/step of ``run``
(0.1 s untimed, then >= 5 s simulated and >= 2 s wall: a mean over steps, learning
epochs included), 3,000 single ``step()`` calls from a Python loop (median and
mean), the chip cores used, and the accuracy: (a)'s channel RMSE; (c)'s learned
output, whose RMS each side reports and whose difference between the sides (RMS
over 0.1-5.1 s) says whether both ran the same model. The repetitions alternate
between the sides (nspec, peer, for each model and mode, then again); the headline
figures are medians over them, with means beside. Threads: numpy's BLAS runs
``--threads`` threads in both (default 1, set before numpy loads); both emulators
are otherwise single-threaded. Without the peer's interpreter, nspec's numbers are
printed alone, saying so.
"""

from __future__ import annotations

import os
import sys


def _early_threads(argv) -> str:
    """--threads N must take effect before numpy (and its BLAS) is imported."""
    n = "1"
    for i, a in enumerate(argv):
        if a.startswith("--threads="):
            n = a.split("=", 1)[1]
        elif a == "--threads" and i + 1 < len(argv):
            n = argv[i + 1]
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = n
    return n


if __name__ == "__main__":
    _early_threads(sys.argv[1:])

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import models  # noqa: E402

MODELS = ("a", "c")
MODES = ("fresh", "warm")
PEER = "NengoLoihi 1.1.0 emulator"
LATENCY_STEPS = 3000
TRACE = (100, 5100, 10)  # (c)'s output kept for the comparison: steps 100..5100, every 10th

# the peer's side of one measurement, in its own interpreter; the same steps as measure() below
PEER_SCRIPT = r"""
import json, sys, time, warnings
import numpy as np
sys.path.insert(0, sys.argv[1])
warnings.simplefilter("ignore")
import models, nengo, nengo_loihi
TRACE = (100, 5100, 10)

def build(m):
    net, probes = models.nengo_model(m)
    t0 = time.perf_counter()
    sim = nengo_loihi.Simulator(net, dt=models.DT, target="sim", progress_bar=False)
    return sim, probes, time.perf_counter() - t0, net

def measure(m):
    sim, probes, build_s, net = build(m)
    r = {"build_s": build_s, "cores": len(sim.model.blocks),
         "inputs": sorted({type(n.output).__name__ for n in net.all_nodes if n.size_in == 0})}
    with sim:
        sim.run(0.1)
        steps, t0 = 0, time.perf_counter()
        while steps * models.DT < 5.0 or time.perf_counter() - t0 < 2.0:
            sim.run_steps(500)
            steps += 500
        r["run_us"] = (time.perf_counter() - t0) / steps * 1e6
        if m == "a":
            r["rmse"] = models.channel_rmse(sim.trange(), sim.data[probes["b"]][:, 0])[0]
        else:
            out = sim.data[probes["out"]][TRACE[0] - 1:TRACE[1] - 1:TRACE[2]]
            r["out_trace"] = out.tolist()
            r["out_rms"] = float(np.sqrt(np.mean(out ** 2)))
        lat = []
        for _ in range(3000):
            s = time.perf_counter(); sim.step(); lat.append(time.perf_counter() - s)
        r["step_median_us"] = float(np.median(lat) * 1e6)
        r["step_mean_us"] = float(np.mean(lat) * 1e6)
    return r

if sys.argv[3] == "warm":
    with build("a")[0] as sim:
        sim.run(0.1)
print(json.dumps(measure(sys.argv[2])))
"""


def _nspec_build(model: str):
    import nspec

    spec = nspec.loads(models.spec_text(model), path=f"bench_{model}.yaml")
    t0 = time.perf_counter()
    art = nspec.compile(spec, "loihi", cache=False)
    sim = art.simulator()
    return art, sim, time.perf_counter() - t0


def _timed_run(sim) -> tuple[float, dict]:
    steps, t0, data = 0, time.perf_counter(), {}
    while steps * models.DT < 5.0 or time.perf_counter() - t0 < 2.0:
        for k, v in sim.run(0.5).items():
            data.setdefault(k, []).append(v)
        steps += 500
    return (time.perf_counter() - t0) / steps * 1e6, {k: np.concatenate(v) for k, v in data.items()}


def measure(model: str, mode: str) -> dict:
    """nspec's side of one measurement, in this (fresh) process."""
    import nspec  # noqa: F401  (imported untimed, as the peer imports nengo_loihi)
    import nspec.targets.loihi.emulator  # noqa: F401
    from nspec.targets.loihi import chip as chips

    if mode == "warm":
        _nspec_build("a")[1].run(0.1)
    art, sim, build = _nspec_build(model)
    place = chips.get(art.graph).placement
    r = {"build_s": build, "cores": place.n_cores, "lower_bound": place.lower_bound, "blocks": len(place.block_use)}
    first = sim.run(0.1)
    r["run_us"], data = _timed_run(sim)
    if model == "a":
        t = np.concatenate([first["t"], data["t"]])
        r["rmse"] = models.channel_rmse(t, np.concatenate([first["b"], data["b"]])[:, 0])[0]
    else:
        out = np.concatenate([first["out"], data["out"]])[TRACE[0] - 1:TRACE[1] - 1:TRACE[2]]
        r["out_trace"] = out.tolist()
        r["out_rms"] = float(np.sqrt(np.mean(out ** 2)))
    lat = []
    for _ in range(LATENCY_STEPS):
        s = time.perf_counter()
        sim.step()
        lat.append(time.perf_counter() - s)
    r["step_median_us"] = float(np.median(lat) * 1e6)
    r["step_mean_us"] = float(np.mean(lat) * 1e6)
    return r


def _subprocess_json(argv: list[str], env: dict, what: str) -> dict | None:
    p = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=1800)
    if p.returncode != 0:
        print(f"{what} failed:\n" + p.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(p.stdout.strip().splitlines()[-1])


def nspec_numbers(model: str, mode: str, threads: str) -> dict | None:
    path = os.pathsep.join(x for x in (str(HERE.parent), os.environ.get("PYTHONPATH")) if x)
    env = {**os.environ, "PYTHONPATH": path}
    return _subprocess_json([sys.executable, str(Path(__file__).resolve()), "--worker", model, mode, "--threads",
                             threads], env, f"nspec ({model}, {mode})")


def peer_numbers(python: str, model: str, mode: str) -> dict | None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return _subprocess_json([python, "-c", PEER_SCRIPT, str(HERE), model, mode], env, f"{PEER} ({model}, {mode})")


KEYS = ("build_s", "run_us", "step_median_us", "step_mean_us", "rmse", "out_rms")


def summary(reps: list[dict]) -> dict:
    """Medians over the repetitions (the headline), means beside them, and each repetition's value."""
    out = {k: v for k, v in reps[0].items() if k not in KEYS and k != "out_trace"}
    for k in KEYS:
        if k in reps[0]:
            vals = [r[k] for r in reps]
            out[k] = statistics.median(vals)
            out[k + "_mean"] = statistics.fmean(vals)
            out[k + "_reps"] = vals
    return out


def _ratio(p: float, o: float) -> str:
    r = p / o
    return f"{r:.1f}x" if r >= 1 else f"{r:.2g}x"


MEASURES = (("build incl. simulator (s)", "build_s", "{:.2f}"),
            ("`run`, µs/step (a mean over steps)", "run_us", "{:.1f}"),
            ("`step()`, µs", "step_median_us", "{:.1f}"))


def _cells(o: dict, p: dict | None, key: str, fmt: str, peer: bool) -> list[str]:
    """nspec and peer as 'median (mean)', and the ratio of the medians (of the means); the step() row's mean
    is its own measurement (the mean of the same 3,000 steps)."""
    mean = "step_mean_us" if key == "step_median_us" else key + "_mean"
    mine = f"{fmt.format(o[key])} ({fmt.format(o[mean])})"
    if not peer:
        return [mine]
    if not p:
        return [mine, "failed", ""]
    return [mine, f"{fmt.format(p[key])} ({fmt.format(p[mean])})",
            f"{_ratio(p[key], o[key])} ({_ratio(p[mean], o[mean])})"]


def _accuracy(m: str, res: dict) -> str:
    cells = []
    for mode in MODES:
        o, p = res[m][mode]["nspec"], res[m][mode].get("peer")
        if m == "a":
            cells.append(f"{mode}: channel RMSE nspec {o['rmse']:.4f}" + (f", peer {p['rmse']:.4f}" if p else ""))
        else:
            diff = res[m][mode].get("out_difference_rms")
            cells.append(f"{mode}: learned output RMS nspec {o['out_rms']:.4f}" + (
                f", peer {p['out_rms']:.4f}, between them {diff:.4f}" if p and diff is not None else ""))
    return "; ".join(cells)


FORMAT = 2  # results with both sides in fresh processes, fresh and warm


def markdown(d: dict) -> str:
    """The table bench/README.md quotes, from this script's JSON."""
    if d["meta"].get("format") != FORMAT:
        return ("Not shown: this result was written by an earlier bench_loihi.py, which ran nspec's repetitions in "
                "one warm process and the peer's in fresh ones (not the same conditions); "
                "`python bench/reproduce.py --only loihi` measures both sides alike.")
    res, peer = d["results"], bool(d["meta"].get("peer"))
    head = "| model | measure | " + " | ".join(
        f"nspec {mode} | {'peer ' + mode + ' | ratio ' + mode + ' (peer / nspec)' if peer else ''}".rstrip(" |")
        for mode in MODES) + " |"
    n_cols = 2 + len(MODES) * (3 if peer else 1)
    rows = [head, "|" + "---|" * n_cols]
    for m in MODELS:
        for label, key, fmt in MEASURES:
            cells = []
            for mode in MODES:
                cells += _cells(res[m][mode]["nspec"], res[m][mode].get("peer"), key, fmt, peer)
            rows.append(f"| ({m}) | {label} | " + " | ".join(cells) + " |")
        rows.append(f"| ({m}) | accuracy | {_accuracy(m, res)} |" + " |" * (n_cols - 3))
    cores = "; ".join(f"({m}) nspec {res[m]['fresh']['nspec']['cores']}" + (
        f", peer {res[m]['fresh']['peer']['cores']} (= its blocks)" if res[m]["fresh"].get("peer") else "")
        for m in MODELS)
    c = d["meta"]["conditions"]
    return ("\n".join(rows) + "\n\nEach cell: the median over the repetitions (the mean beside it, in brackets; for "
            "`step()` the median and the mean of the 3,000 steps, each a median over the repetitions). Chip cores: "
            + cores + ".\n\nConditions: " + "; ".join(f"{k}: {v}" for k, v in c.items()) + ".")


def _commit() -> str:
    p = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE.parent, capture_output=True, text=True,
                       env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"})
    return p.stdout.strip() or "?"


def _difference(o: dict, p: dict | None) -> float | None:
    if not p or "out_trace" not in o or "out_trace" not in p:
        return None
    return float(np.sqrt(np.mean((np.asarray(o["out_trace"]) - np.asarray(p["out_trace"])) ** 2)))


def run_all(args, have_peer: bool) -> dict:
    runs = {m: {mode: {"nspec": [], "peer": []} for mode in MODES} for m in MODELS}
    for rep in range(args.reps):
        for m in MODELS:
            for mode in MODES:
                print(f"rep {rep + 1}/{args.reps}, model ({m}), {mode} process: nspec", flush=True)
                r = nspec_numbers(m, mode, args.threads)
                if r is None:
                    raise SystemExit(f"nspec's ({m}, {mode}) measurement failed")
                runs[m][mode]["nspec"].append(r)
                if have_peer:
                    print(f"rep {rep + 1}/{args.reps}, model ({m}), {mode} process: {PEER}", flush=True)
                    p = peer_numbers(args.nengo_loihi, m, mode)
                    if p is not None:
                        runs[m][mode]["peer"].append(p)
    results = {}
    for m in MODELS:
        results[m] = {}
        for mode in MODES:
            r = runs[m][mode]
            res = {"nspec": summary(r["nspec"]), **({"peer": summary(r["peer"])} if r["peer"] else {})}
            if m == "c" and r["peer"]:
                res["out_difference_rms"] = _difference(r["nspec"][0], r["peer"][0])
            results[m][mode] = res
    return results


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nengo-loihi", default="/tmp/nlvenv/bin/python", help="interpreter with nengo-loihi 1.1.0")
    ap.add_argument("--reps", type=int, default=3, help="repetitions per model, mode and side (default 3)")
    ap.add_argument("--threads", default="1", help="numpy BLAS threads in both sides (default 1)")
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--worker", nargs=2, metavar=("MODEL", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(measure(*args.worker)))
        return
    started, load0 = datetime.now(timezone.utc).isoformat(timespec="seconds"), os.getloadavg()
    have_peer = Path(args.nengo_loihi).exists()
    if not have_peer:
        print(f"{PEER}: not installed ({args.nengo_loihi} does not exist); nspec's numbers alone, no ratios")
    results = run_all(args, have_peer)
    load1 = os.getloadavg()
    peer_inputs = ", ".join(results["a"]["fresh"].get("peer", {}).get("inputs", []))
    conditions = {
        "cpu count": os.cpu_count(), "load average": f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end",
        "repetitions": f"{args.reps}" + (", alternating between the sides" if have_peer else "") + "; medians",
        "processes": "each measurement a fresh process" + (" on both sides" if have_peer else "")
        + "; fresh: its first build; warm: after building and running (a) for 0.1 s untimed",
        "threads": f"numpy BLAS {args.threads}" + (" in both; both emulators" if have_peer else "; the emulator")
        + " single-threaded",
        "inputs": "nspec: the models' functions of t, evaluated by nspec in blocks of steps"
        + (f"; {PEER}: {peer_inputs} nodes of bench/models.py's Nengo networks, run on the host each step"
           if peer_inputs else "")}
    if not have_peer:
        conditions["peer"] = f"{PEER} not installed: nspec alone"
    d = {"meta": {"format": FORMAT, "started": started, "commit": _commit(), "cpu_count": os.cpu_count(),
                  "load_average_start": list(load0), "load_average_end": list(load1),
                  "peer": PEER if have_peer else None, "conditions": conditions},
         "results": results}
    print()
    print(markdown(d))
    if args.json:
        Path(args.json).write_text(json.dumps(d, indent=1) + "\n")


if __name__ == "__main__":
    main()
