"""The ``loihi`` target's emulator against NengoLoihi's emulator, on models (a) and (c) of REFERENCE section 4.

Run: python bench/bench_loihi.py [--nengo-loihi PYTHON]

For each model: nspec's emulator µs/step (``run``: 0.1 s warm-up, then >= 5 s
simulated and >= 2 s wall), for (c) also the median and mean of 3,000 single
``step()`` calls from a Python loop, (a)'s channel RMSE, and cores used.
NengoLoihi 1.1.0 needs numpy < 2, so it runs in its own interpreter (default
/tmp/nlvenv/bin/python, made with ``python3 -m venv /tmp/nlvenv &&
/tmp/nlvenv/bin/pip install nengo-loihi==1.1.0 nengo==3.2.0 "numpy<2"``) as a
subprocess in the same run, on the same Nengo networks as bench/models.py;
its cores are its blocks (it puts one block per core). When that interpreter
is missing, the peer numbers of REFERENCE section 4 are printed instead, and
the ratios say so.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import models  # noqa: E402

REFERENCE_PEER = {"a": {"run_us": 443.0}, "c": {"step_median_us": 1500.0, "step_mean_us": 6530.0}}

PEER_SCRIPT = r"""
import json, sys, time, warnings
import numpy as np
sys.path.insert(0, sys.argv[1])
warnings.simplefilter("ignore")
import models, nengo, nengo_loihi
out = {}
for m in ("a", "c"):
    net, probes = models.nengo_model(m)
    t0 = time.perf_counter()
    sim = nengo_loihi.Simulator(net, dt=models.DT, target="sim", progress_bar=False)
    build = time.perf_counter() - t0
    r = {"build_s": build, "cores": len(sim.model.blocks)}
    with sim:
        sim.run(0.1)
        steps, t0 = 0, time.perf_counter()
        while steps * models.DT < 5.0 or time.perf_counter() - t0 < 2.0:
            sim.run_steps(500)
            steps += 500
        r["run_us"] = (time.perf_counter() - t0) / steps * 1e6
        if m == "a":
            t = sim.trange()
            r["rmse"] = models.channel_rmse(t, sim.data[probes["b"]][:, 0])[0]
        else:
            lat = []
            for _ in range(3000):
                s = time.perf_counter(); sim.step(); lat.append(time.perf_counter() - s)
            r["step_median_us"] = float(np.median(lat) * 1e6)
            r["step_mean_us"] = float(np.mean(lat) * 1e6)
    out[m] = r
print(json.dumps(out))
"""


def nspec_numbers(model: str) -> dict:
    import nspec
    from nspec.targets.loihi import chip as chips

    spec = nspec.loads(models.spec_text(model), path=f"bench_{model}.yaml")
    t0 = time.perf_counter()
    art = nspec.compile(spec, "loihi", cache=False)
    build = time.perf_counter() - t0
    sim = art.simulator()
    place = chips.get(art.graph).placement
    r = {"build_s": build, "cores": place.n_cores, "lower_bound": place.lower_bound, "blocks": len(place.block_use)}
    sim.run(0.1)
    steps, t0 = 0, time.perf_counter()
    data = {}
    while steps * models.DT < 5.0 or time.perf_counter() - t0 < 2.0:
        d = sim.run(0.5)
        for k, v in d.items():
            data.setdefault(k, []).append(v)
        steps += 500
    r["run_us"] = (time.perf_counter() - t0) / steps * 1e6
    if model == "a":
        t = np.concatenate(data["t"])
        b = np.concatenate(data["b"])[:, 0]
        t = np.concatenate([np.arange(1, 101) * models.DT, t])  # the warm-up steps
        b = np.concatenate([np.zeros(100), b])
        r["rmse"] = models.channel_rmse(t, b)[0]
    else:
        lat = []
        for _ in range(3000):
            s = time.perf_counter()
            sim.step()
            lat.append(time.perf_counter() - s)
        r["step_median_us"] = float(np.median(lat) * 1e6)
        r["step_mean_us"] = float(np.mean(lat) * 1e6)
    return r


def peer_numbers(python: str) -> dict | None:
    if not Path(python).exists():
        return None
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    p = subprocess.run([python, "-c", PEER_SCRIPT, str(HERE)], capture_output=True, text=True, env=env,
                       timeout=1800)
    if p.returncode != 0:
        print("NengoLoihi run failed:\n" + p.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nengo-loihi", default="/tmp/nlvenv/bin/python", help="interpreter with nengo-loihi 1.1.0")
    args = ap.parse_args()
    ours = {m: nspec_numbers(m) for m in ("a", "c")}
    peer = peer_numbers(args.nengo_loihi)
    source = "NengoLoihi 1.1.0 emulator, measured in this run" if peer else \
        "NengoLoihi not installed: REFERENCE section 4 peer numbers"
    peer = peer or REFERENCE_PEER
    print(f"loihi emulator vs {source} (dt 1 ms)")
    for m in ("a", "c"):
        o, p = ours[m], peer[m]
        print(f"{models.TITLES[m]}")
        print(f"  nspec loihi: build {o['build_s']:.2f} s, {o['run_us']:.1f} µs/step (run), "
              f"cores {o['cores']} (lower bound {o['lower_bound']}, {o['blocks']} blocks)"
              + (f", RMSE {o['rmse']:.4f}" if "rmse" in o else ""))
        if "step_median_us" in o:
            print(f"  nspec loihi step(): median {o['step_median_us']:.1f} µs, mean {o['step_mean_us']:.1f} µs")
        extra = f", build {p['build_s']:.2f} s, cores {p['cores']}" if "cores" in p else ""
        print(f"  peer: {p.get('run_us', float('nan')):.1f} µs/step (run){extra}"
              + (f", RMSE {p['rmse']:.4f}" if "rmse" in p else ""))
        if "step_median_us" in p:
            print(f"  peer step(): median {p['step_median_us']:.1f} µs, mean {p['step_mean_us']:.1f} µs")
        if "run_us" in p:
            print(f"  ratio run: {p['run_us'] / o['run_us']:.1f}x faster")
        if "step_median_us" in p:
            print(f"  ratio step() median: {p['step_median_us'] / o['step_median_us']:.1f}x faster "
                  f"(goal >= 30x); mean {p['step_mean_us'] / o['step_mean_us']:.1f}x")


if __name__ == "__main__":
    main()
