"""The digits CNN of tests/data (a plain-ReLU PyTorch net, ONNX) at uniform scales and calibrated, on Loihi's
spiking ReLU: why accuracy drops, and what calibration gives (the numbers of docs/calibration.md).

    PYTHONPATH=. python bench/bench_calibration.py            # about 8 minutes on 2 shared cores
    PYTHONPATH=. python bench/bench_calibration.py --quick    # torch target only

Per setting: the share of each neuron layer's active units (the model's activations on the test images)
that saturate at 1/dt; the accuracy through the chip's rate curve (no spikes: the long-presentation
limit, W115's prediction); spiking on the torch target (float64, the host's kernels) for 50, 100 and 200
steps a sample; and on the loihi target for 100 steps. PyTorch's own accuracy is the first row.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "interchange"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the loihi runs")
    args = ap.parse_args()
    import test_calibration as t  # the test's helpers: import, run and score the same way
    from nspec import compile as compile_spec
    from nspec.calibration import stack_ops
    from nspec.ir import layers as L
    from nspec.lint.layer_rules import prediction

    d = dict(np.load(t.DATA / "digits.npz"))
    x, y = d["test_x"], d["test_y"]
    flat = x.reshape(len(x), -1).astype(float)
    print(f"PyTorch: {d['torch_accuracy']:.3f} on {len(x)} test images")
    print(f"{'setting':<22} {'saturated at 1/dt':<22} curve  torch50 torch100 torch200 loihi100")
    settings = [(f"uniform {s}", ["--scale-firing-rates", str(s)]) for s in (100, 200, 400, 1000)]
    settings += [(f"calibrated {r}", ["--calibrate", "CAL", "--calibrate-rate", str(r)]) for r in (100, 200, 400, 600)]
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in settings:
            folder = Path(tmp) / label.replace(" ", "_")
            folder.mkdir()
            extra = [str(folder / "digits.npz") if a == "CAL" else a for a in extra]
            with contextlib.redirect_stdout(io.StringIO()):  # the import's "wrote ..." line
                spec = t.imported(folder, "--neuron", "loihi_spiking_relu", *extra)
            g = compile_spec(str(spec), "ref").graph
            ops = stack_ops(g.ops, "net")
            kinds = {o.name: o.neuron.kind for o in ops if isinstance(o, L.LayerNeuron)}
            p = prediction(ops, flat, g.dt, kinds, y)
            sat = " ".join(f"{s:.1%}" for s, _ in p["layers"].values())
            row = [t.accuracy(spec, x, y, "torch", steps) for steps in (50, 100, 200)]
            row.append(float("nan") if args.quick else t.accuracy(spec, x, y, "loihi", 100))
            print(f"{label:<22} {sat:<22} {p['accuracy'][1]:.3f}  " + "  ".join(f"{a:.3f}  " for a in row))
        print("the scale that minimises each layer's mean squared error (curve + spike count) on the "
              "calibration samples, as the rate it gives the layer's 99.9th percentile:")
        for T in (0.05, 0.1, 0.2):
            rates = best_rates(ops, d["x"].reshape(len(d["x"]), -1).astype(float), T, g.dt)
            print(f"  presentation {T:g} s: " + ", ".join(f"layer{i} {r:.0f} Hz" for i, r in rates.items()))
    return 0


def best_rates(ops, samples, T: float, dt: float) -> dict[int, float]:
    """Layer -> s* a_99.9, s* = argmin_s mean over active units of (a - G(s a)/s)^2 + f(1 - f)/(s T)^2, where
    G is the chip's curve and f the fractional part of the unit's spike count G(s a) T (a count with a random
    phase has variance f(1 - f))."""
    from nspec.calibration import ideal, run_stack
    from nspec.ir import layers as L
    from nspec.kinds.neurons import NEURONS

    _, cur = run_stack(ops, samples, ideal)
    G = NEURONS["loihi_spiking_relu"].rates
    out = {}
    for o in ops:
        if not isinstance(o, L.LayerNeuron):
            continue
        a = np.maximum(cur[o.name], 0.0)
        a = a[a > 0]
        grid = np.geomspace(0.5, 500.0, 400)
        err = []
        for s in grid:
            r = G(s * a, {}, dt)
            f = (r * T) % 1.0
            err.append(np.mean((a - r / s) ** 2 + f * (1 - f) / (s * T) ** 2))
        out[o.layer] = float(grid[int(np.argmin(err))] * np.percentile(a, 99.9))
    return out


if __name__ == "__main__":
    sys.exit(main())
