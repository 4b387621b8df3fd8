"""The rover's vision net on the ``loihi`` target against NengoLoihi's emulator, the same net in the same run.

Run: python bench/bench_loihi_vision.py [--nengo-loihi PYTHON] [--reps 3] [--threads 1] [--json FILE]

The net is rover_full's vision stack (specs/rover/rover_full.yaml, weights
specs/rover/vision.npz): conv0 1x1 (3 filters, "pixels to spikes", on the
host in both), conv1 10x10 stride 5 (16 filters), dense 200, dense 100 and
the linear readout of (x, y) / pi, loihi_spiking_relu neurons at
scale_firing_rates 400. Both emulators see one camera frame (recorded with
``nspec dataset`` from rover_ideal when MuJoCo is installed, else a uniform
random image, said so in the output), held for the whole run. Per peer and
repetition: build time (nspec: ``nspec.compile`` + ``simulator()``;
NengoLoihi: ``nengo_loihi.Simulator(target="sim")``), the chip's cores (nspec:
cores after allocation; NengoLoihi: its blocks, one a core), and µs/step of
running (0.1 s untimed, then >= 1,000 steps and >= 2 s of wall time; nspec:
``run`` with the frame as its held host input, and the median of 2,000
single ``step()`` calls; NengoLoihi: ``run_steps``, the frame a constant
Node), and each peer's readout (50 ms filter) after the timed run, as a check
that both compute the same net. The NengoLoihi network is written in
PEER_SCRIPT: Ensembles of LoihiSpikingRectifiedLinear neurons with gain 400
and bias 0, connected neuron to neuron with Convolution and dense transforms
(the kernels / 400, synapse None), conv0 ``on_chip = False``, conv1 split by
a BlockShape of (5, 12, 16) (its 1,920 neurons do not fit one core).
NengoLoihi 1.1.0 needs numpy < 2, so it runs in its own interpreter
(default /tmp/nlvenv/bin/python; bench/bench_loihi.py says how to make it).
Repetitions alternate between the peers; figures are medians.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":
    n = "1"
    for i, a in enumerate(sys.argv):
        if a == "--threads" and i + 1 < len(sys.argv):
            n = sys.argv[i + 1]
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = n  # before numpy loads

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

HERE = Path(__file__).resolve().parent
ROVER = HERE.parent / "specs" / "rover"
PEER = "NengoLoihi 1.1.0 emulator"
S = 400.0  # the stack's scale_firing_rates

PEER_SCRIPT = r"""
import json, sys, time, warnings
import numpy as np
warnings.simplefilter("ignore")
import nengo, nengo_loihi
w, frame, s = np.load(sys.argv[1]), np.load(sys.argv[2]), float(sys.argv[3])
with nengo.Network(seed=0) as net:
    nengo_loihi.add_params(net)
    inp = nengo.Node(frame.ravel())
    def layer(n):
        return nengo.Ensemble(n, 1, neuron_type=nengo_loihi.neurons.LoihiSpikingRectifiedLinear(),
                              gain=nengo.dists.Choice([s]), bias=nengo.dists.Choice([0.0]))
    e0 = layer(32 * 128 * 3)
    net.config[e0].on_chip = False
    nengo.Connection(inp, e0.neurons, synapse=None, transform=nengo.Convolution(
        3, (32, 128, 3), kernel_size=(1, 1), init=w["layer0.kernel"]))
    e1 = layer(5 * 24 * 16)
    nengo.Connection(e0.neurons, e1.neurons, synapse=None, transform=nengo.Convolution(
        16, (32, 128, 3), kernel_size=(10, 10), strides=(5, 5), init=w["layer1.kernel"] / s))
    net.config[e1].block_shape = nengo_loihi.BlockShape((5, 12, 16), (5, 24, 16))
    e3 = layer(200)
    nengo.Connection(e1.neurons, e3.neurons, synapse=None, transform=w["layer3.kernel"].T / s)
    e4 = layer(100)
    nengo.Connection(e3.neurons, e4.neurons, synapse=None, transform=w["layer4.kernel"].T / s)
    out = nengo.Node(size_in=2)
    nengo.Connection(e4.neurons, out, synapse=None, transform=w["layer5.kernel"].T / s)
    p = nengo.Probe(out, synapse=0.05)
t0 = time.perf_counter()
sim = nengo_loihi.Simulator(net, dt=0.001, target="sim", progress_bar=False)
r = {"build_s": time.perf_counter() - t0, "cores": len(sim.model.blocks),
     "block_sizes": [b.compartment.n_compartments for b in sim.model.blocks]}
with sim:
    sim.run(0.1)
    steps, t0 = 0, time.perf_counter()
    while steps < 1000 or time.perf_counter() - t0 < 2.0:
        sim.run_steps(200)
        steps += 200
    r["run_us"] = (time.perf_counter() - t0) / steps * 1e6
    r["readout"] = sim.data[p][-1].tolist()
print(json.dumps(r))
"""


def vision_spec(folder: Path) -> Path:
    """rover_full's vision stack alone, its input a host value of the tiled camera frame."""
    full = yaml.safe_load((ROVER / "rover_full.yaml").read_text())
    stack = copy.deepcopy(full["layers"]["vision"])
    shutil.copy(ROVER / stack["weights"], folder / "vision.npz")
    stack["weights"] = "vision.npz"
    spec = {"nspec": 1, "name": "rover_vision", "dt": full["dt"], "seed": full["seed"],
            "inputs": {"cams": {"host": [32, 128, 3]}}, "layers": {"vision": stack},
            "outputs": {"xy": {"dimensions": 2}}, "connections": [{"from": "vision", "to": "xy", "synapse": None}],
            "probes": {"xy": {"of": "vision", "synapse": 0.05}}}
    path = folder / "vision.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def frame(folder: Path) -> tuple[np.ndarray, str]:
    try:
        import mujoco  # noqa: F401

        from nspec.cli import main
    except ImportError:
        return np.random.default_rng(0).uniform(0, 1, (32, 128, 3)), "a uniform random image (no MuJoCo)"
    out = folder / "frame.npz"
    main(["dataset", str(ROVER / "rover_ideal.yaml"), "--frames", "1", "--every", "50", "--seed", "7", "-o", str(out),
          "--quiet"])
    with np.load(out) as d:
        return d["x"][0], "the first frame of rover_ideal's cameras, task seed 7 (nspec dataset)"


def nspec_numbers(spec: Path, img: np.ndarray) -> dict:
    import nspec
    from nspec.targets.loihi import chip as chips

    t0 = time.perf_counter()
    art = nspec.compile(spec, "loihi", cache=False)
    sim = art.simulator()
    r = {"build_s": time.perf_counter() - t0, "cores": chips.get(art.graph).placement.n_cores}
    flat = img.ravel().astype(float)
    sim.run(0.1, inputs={"cams": flat})
    steps, t0 = 0, time.perf_counter()
    while steps < 1000 or time.perf_counter() - t0 < 2.0:
        d = sim.run(0.2, inputs={"cams": flat})
        steps += 200
    r["run_us"] = (time.perf_counter() - t0) / steps * 1e6
    r["readout"] = np.asarray(d["xy"][-1]).tolist()
    lat = []
    for _ in range(2000):
        s = time.perf_counter()
        sim.step({"cams": flat})
        lat.append(time.perf_counter() - s)
    r["step_median_us"] = float(np.median(lat) * 1e6)
    return r


def peer_numbers(python: str, weights: Path, frame_file: Path) -> dict | None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    p = subprocess.run([python, "-c", PEER_SCRIPT, str(weights), str(frame_file), str(S)], capture_output=True,
                       text=True, env=env, timeout=1800)
    if p.returncode != 0:
        print(f"{PEER} run failed:\n" + p.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(p.stdout.strip().splitlines()[-1])


KEYS = ("build_s", "run_us", "step_median_us")


def median_of(reps: list[dict]) -> dict:
    out = dict(reps[-1])
    for k in KEYS:
        if k in reps[0]:
            out[k] = statistics.median(r[k] for r in reps)
            out[k + "_reps"] = [r[k] for r in reps]
    return out


def markdown(d: dict) -> str:
    o, p = d["results"]["nspec"], d["results"].get("peer")
    rows = [f"| | nspec loihi | {PEER} | ratio (peer / nspec) |", "|---|---|---|---|"]

    def row(what, a, b, fmt):
        ratio = f"{b / a:.1f}x" if (a and b) else ""
        rows.append(f"| {what} | {fmt.format(a)} | {fmt.format(b) if b is not None else 'not run'} | {ratio} |")

    row("chip cores", o["cores"], p and p["cores"], "{}")
    row("build incl. simulator (s)", o["build_s"], p and p["build_s"], "{:.2f}")
    row("µs/step (`run`, conv0 on the host included)", o["run_us"], p and p["run_us"], "{:.0f}")
    rows.append(f"| `step()` median, µs | {o['step_median_us']:.0f} | | |")
    ro = ", ".join(f"{v:.3f}" for v in o["readout"])
    rp = ", ".join(f"{v:.3f}" for v in p["readout"]) if p else ""
    rows.append(f"| readout (x, y)/pi, 50 ms filter, end of run | {ro} | {rp} | |")
    c = d["meta"]["conditions"]
    return "\n".join(rows) + "\n\nConditions: " + "; ".join(f"{k}: {v}" for k, v in c.items()) + "."


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nengo-loihi", default="/tmp/nlvenv/bin/python", help="interpreter with nengo-loihi 1.1.0")
    ap.add_argument("--reps", type=int, default=3, help="repetitions per peer (default 3)")
    ap.add_argument("--threads", default="1", help="numpy BLAS threads in both peers (default 1)")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    load0 = os.getloadavg()
    have_peer = Path(args.nengo_loihi).exists()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = vision_spec(folder)
        img, source = frame(folder)
        np.save(folder / "frame.npy", img)
        runs = {"nspec": [], "peer": []}
        for rep in range(args.reps):
            print(f"rep {rep + 1}/{args.reps}: nspec", flush=True)
            runs["nspec"].append(nspec_numbers(spec, img))
            if have_peer:
                print(f"rep {rep + 1}/{args.reps}: {PEER}", flush=True)
                p = peer_numbers(args.nengo_loihi, folder / "vision.npz", folder / "frame.npy")
                if p is not None:
                    runs["peer"].append(p)
    load1 = os.getloadavg()
    results = {"nspec": median_of(runs["nspec"]), **({"peer": median_of(runs["peer"])} if runs["peer"] else {})}
    conditions = {"cpu count": os.cpu_count(),
                  "load average": f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end",
                  "repetitions": f"{args.reps}" + (", alternating between the peers" if have_peer else "")
                  + "; medians", "threads": f"numpy BLAS {args.threads}", "input": source}
    d = {"meta": {"started": started, "cpu_count": os.cpu_count(), "load_average_start": list(load0),
                  "load_average_end": list(load1), "peer": PEER if have_peer else None, "conditions": conditions},
         "results": results}
    print()
    print(markdown(d))
    if args.json:
        Path(args.json).write_text(json.dumps(d, indent=1) + "\n")


if __name__ == "__main__":
    main()
