"""torch target vs cpu target: trials x steps per second for B = 1, 64, 256 copies.

Models: (a) of REFERENCE section 4 (100 -> 100 LIF channel, bench/models.py) and the
rover's vision net of REFERENCE section 3 (32x128x3 input; conv 1x1 3 -> conv 10x10
stride 5 16 -> flatten -> dense 200 -> dense 100 -> dense 2; loihi_spiking_relu, scale
400, no biases; Glorot weights), fed a constant random image.

torch runs B copies in one simulator; cpu runs separate simulators one after the other
(their throughput does not depend on B, so min(B, CPU_RUNS) runs are timed and the rate
is trials x steps / s over them). Both are float32 (torch's default; cpu's float32 option),
timed in the same process after a warm-up, in ``--repeat`` alternating rounds (medians).
With ``--compile`` the torch step also runs compiled (the target's ``compile`` option:
AOTInductor packages, built once and cached; building is not timed). ``--json PATH`` writes
every row (and the conditions: load average, threads, cores). Usage:

    python bench/bench_torch.py [--steps 300] [--device cpu|cuda] [--threads N] [--compile]
                                [--repeat 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import models  # noqa: E402

import nspec  # noqa: E402
from nspec import ir  # noqa: E402

CPU_RUNS = 4
VISION = """
nspec: 1
name: vision
dt: 0.001
seed: 0
inputs:
  cams: {host: [32, 128, 3]}
layers:
  vision:
    input: cams
    neuron: {type: loihi_spiking_relu}
    scale_firing_rates: 400
    bias: false
    stack:
      - {type: conv2d, filters: 3, kernel: 1}
      - {type: conv2d, filters: 16, kernel: 10, strides: 5}
      - {type: flatten}
      - {type: dense, units: 200}
      - {type: dense, units: 100}
      - {type: dense, units: 2, neuron: null}
probes:
  xy: {of: vision, synapse: 0.05}
"""


def rates(makers: dict, batch: dict, steps: int, inputs: dict, repeat: int) -> tuple[dict, dict]:
    """Median trials x steps / s of each simulator set, timed in alternating rounds after a warm-up:
    per second of wall time, and per second of this process's CPU time (steadier on a loaded machine)."""
    sims = {name: make() for name, make in makers.items()}
    for name, group in sims.items():
        group[0].run(0.02, inputs=inputs[name])  # warm-up (numba, torch kernels)
    wall: dict[str, list[float]] = {name: [] for name in sims}
    cpu: dict[str, list[float]] = {name: [] for name in sims}
    for _ in range(repeat):
        for name, group in sims.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for sim in group:
                sim.run(steps * 0.001, inputs=inputs[name])
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    work = {name: batch[name] * len(sims[name]) * steps for name in sims}
    return ({name: work[name] / float(np.median(t)) for name, t in wall.items()},
            {name: work[name] / float(np.median(t)) for name, t in cpu.items()})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--compile", action="store_true", help="also time the compiled torch step")
    p.add_argument("--repeat", type=int, default=3, help="alternating timed rounds (medians)")
    p.add_argument("--batches", default="1,64,256", help="batch sizes B, comma-separated")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the rows as JSON")
    args = p.parse_args()
    import torch

    from nspec.targets.cpu.engine import Simulator as CpuSimulator
    from nspec.targets.torch.engine import Simulator as TorchSimulator

    threads = args.threads or torch.get_num_threads()
    device = torch.cuda.get_device_name() if args.device.startswith("cuda") else f"CPU, {threads} threads"
    load0 = os.getloadavg()[0]
    print(f"torch {torch.__version__} on {args.device} ({device}); {args.steps} steps; float32; "
          "the cpu side runs its compiled step on 1 thread; both sides warm up 20 steps per model and B, "
          f"and read the same host input arrays; median of {args.repeat} rounds; load average {load0:.1f}")
    specs = {"(a) channel 100->100 LIF": nspec.loads(models.spec_text("a"), path="a.yaml"),
             "rover vision net (32x128x3)": nspec.loads(VISION, path="vision.yaml")}
    head = f"{'model':30s} {'B':>4s} {'torch trials*steps/s':>21s} {'cpu trials*steps/s':>19s} {'ratio':>7s}"
    if args.compile:
        head += f" {'compiled':>12s} {'ratio':>7s} {'us/step':>8s}"
    head += "   (ratios and compiled us/step per second of CPU time)"
    print(head)
    rows = []
    for title, ls in specs.items():
        g = nspec.compile(ls, "torch").graph
        rng = np.random.default_rng(0)
        host = {o.name: o.size for o in g.of_type(ir.Source) if o.source == "host"}
        cpu_in = {k: rng.uniform(0, 1, n) for k, n in host.items()}
        for B in (int(b) for b in args.batches.split(",")):
            batched = {k: np.broadcast_to(v, (B, v.size)) for k, v in cpu_in.items()}
            makers = {"torch": lambda: [TorchSimulator(g, batch=B, device=args.device, threads=threads)],
                      "cpu": lambda: [CpuSimulator(g, dtype=np.float32) for _ in range(min(B, CPU_RUNS))]}
            if args.compile:
                makers["compiled"] = lambda: [TorchSimulator(g, batch=B, device=args.device, threads=threads,
                                                             compile=True)]
            r, rc = rates(makers, {"torch": B, "cpu": 1, "compiled": B}, args.steps,
                          {"torch": batched, "cpu": cpu_in, "compiled": batched}, args.repeat)
            row = {"model": title, "B": B, "torch": r["torch"], "cpu": r["cpu"], "ratio": r["torch"] / r["cpu"],
                   "process_time": {name: v for name, v in rc.items()},
                   "process_time_ratio": {name: v / rc["cpu"] for name, v in rc.items() if name != "cpu"}}
            line = f"{title:30s} {B:4d} {r['torch']:21,.0f} {r['cpu']:19,.0f} {row['ratio']:7.2f}"
            if args.compile:
                row.update(compiled=r["compiled"], compiled_ratio=r["compiled"] / r["cpu"],
                           compiled_step_us=1e6 * B / r["compiled"], compiled_step_cpu_us=1e6 * B / rc["compiled"])
                line += f" {r['compiled']:12,.0f} {row['compiled_ratio']:7.2f} {row['compiled_step_us']:8.1f}"
            line += "   (CPU time: " + ", ".join(f"{k} {v:.2f}x" for k, v in row["process_time_ratio"].items()) + \
                (f", compiled {row['compiled_step_cpu_us']:.1f} us/step)" if args.compile else ")")
            rows.append(row)
            print(line, flush=True)
    load1 = os.getloadavg()[0]
    print(f"load average {load0:.1f} at the start, {load1:.1f} at the end; {os.cpu_count()} cores")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "torch": torch.__version__, "device": device, "threads": threads,
                       "steps": args.steps, "repeat": args.repeat, "load": [load0, load1],
                       "cores": os.cpu_count()}, f, indent=1)


if __name__ == "__main__":
    main()
