"""A 40-trial sweep on a 2-worker local Dask cluster against the same trials run one after another.

    python bench/bench_sweep.py [--workers 2] [--duration 40] [--repeat 2]

Both sides run the same Trial objects through the same function
(``nspec.experiments.trial.run_trial``) with the decoder cache off, so neither
profits from the other's solves. The sweep's time is everything `nspec sweep`
does: planning, starting the cluster (worker processes, their imports and
numba loads), running, writing rows and results.csv, and closing the cluster.
The sequential side runs in this process after a warm-up trial (so numba's
load is not charged to it). The rounds alternate (sequential, sweep) so that
load from other processes hits both sides; the best time of each side counts.
Goal: sweep <= 0.6x sequential on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nspec.experiments import load, run  # noqa: E402
from nspec.experiments.trial import run_trial  # noqa: E402

EXPERIMENT = """\
nspec_experiment: 1
name: bench_sweep
spec: {spec}
duration: {duration}
seeds: {{count: 10}}
decoder_cache: false
grid:
  ensembles.a.n_neurons: [200, 300]
  ensembles.b.n_neurons: [200, 300]
metrics:
  rmse_b: {{rmse: b_out, reference: "sin(2 * pi * t)", filter: [0.005, 0.005, 0.01], after: 0.2, max_lag: 5}}
  us_per_step: {{timing: us_per_step}}
"""
GOAL = 0.6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=40.0,
                    help="simulated seconds per trial (default 40: trials of ~1 s, so the cluster's start is amortised)")
    ap.add_argument("--repeat", type=int, default=2, help="rounds of (sequential, sweep); the best of each counts")
    args = ap.parse_args()
    seq_times, sweep_times = [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_sweep.yaml"
        path.write_text(EXPERIMENT.format(spec=ROOT / "specs" / "examples" / "channel.yaml", duration=args.duration))
        exp = load(path)
        trials = exp.trials()
        assert len(trials) == 40, len(trials)
        run_trial(trials[0])  # warm-up: imports and numba's cached kernels, for the sequential side only
        for i in range(args.repeat):
            t0 = time.perf_counter()
            seq = [run_trial(t) for t in trials]
            seq_times.append(time.perf_counter() - t0)
            assert all(r["status"] == "ok" for r in seq), [r["error"] for r in seq if r["status"] != "ok"][:1]

            t0 = time.perf_counter()
            stats = run(exp, Path(tmp) / f"results{i}", workers=args.workers, progress=False)
            sweep_times.append(time.perf_counter() - t0)
            assert (stats.ran, stats.ok) == (40, 40), stats
            print(f"round {i + 1}: sequential {seq_times[-1]:.2f} s, sweep {sweep_times[-1]:.2f} s, "
                  f"ratio {sweep_times[-1] / seq_times[-1]:.2f}", flush=True)

    sequential, swept = min(seq_times), min(sweep_times)
    ratio = swept / sequential
    print(f"cores available: {len(os.sched_getaffinity(0))}, load average before: {LOAD}; "
          f"local cluster: {args.workers} worker processes x 1 thread")
    print(f"40 trials (channel, 200-300 neurons per ensemble, {args.duration:g} s simulated, "
          f"{sequential / len(trials) * 1e3:.0f} ms each on average)")
    print(f"sequential (one after another, this process): {sequential:7.2f} s (best of {args.repeat})")
    print(f"nspec sweep (cluster start to results.csv):   {swept:7.2f} s (best of {args.repeat})")
    print(f"ratio sweep / sequential: {ratio:.2f} (goal <= {GOAL})  {'PASS' if ratio <= GOAL else 'FAIL'}")
    return 0 if ratio <= GOAL else 1


LOAD = ", ".join(f"{x:.1f}" for x in os.getloadavg())


if __name__ == "__main__":
    sys.exit(main())
