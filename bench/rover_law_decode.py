"""How well a rover spec's steer ensemble decodes its steering law, by distance of the target.

    python bench/rover_law_decode.py specs/rover/rover_nef.yaml specs/rover/rover_nef_paper.yaml

Compiles each spec for cpu, evaluates the steer ensemble's decoded steer function (rates x
decoders, no spike noise) on an 81 x 81 grid of targets (x, y) in [-2.5, 2.5] m with q = 0,
fed as the spec feeds them (its transform on target_pos into steer[1:3]), and compares the
motor command clip(k_p f) with the exact law's: mean |difference| (the command spans
[-1, 1]) in rings of target distance; targets within 0.14 rad of straight behind (arctan2's
jump) are left out.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
RINGS = ((0.2, 0.5), (0.5, 1.0), (1.0, 2.5))


def decode_errors(spec: str) -> list[float]:
    import nspec
    from nspec import expr, ir
    from nspec.nef import neurons

    art = nspec.compile(spec, "cpu")
    g = art.graph
    e = next(e for e in g.of_type(ir.Ensemble) if e.name == "steer")
    conn = next(c for c in g.of_type(ir.Connection) if c.pre == "steer" and c.decoders is not None)
    s = nspec.load(spec).spec
    params = {k: float(v) for k, v in s.params.items()}
    law = next(c for c in s.connections if c.to == "steer_motor")
    feed = next(c for c in s.connections if c.to == "steer[1:3]")
    scale = 1.0 if feed.transform is None else float(expr.constant(str(feed.transform), params))
    X, Y = np.meshgrid(np.linspace(-2.5, 2.5, 81), np.linspace(-2.5, 2.5, 81))
    x, y = X.ravel(), Y.ravel()
    pts = np.c_[np.zeros(x.size), scale * x, scale * y]
    A = neurons.activities(e.neuron.kind, e.gain, e.bias, e.encoders, pts, e.neuron.params(), g.dt, radius=e.radius)
    k_p = params["k_p"]
    got = np.clip(k_p * (A @ conn.decoders.T).ravel(), -1, 1)
    want = np.clip(k_p * expr.parse(law.function, {"x"} | set(params))({"x": pts, **params}).ravel(), -1, 1)
    r, keep = np.hypot(x, y), np.abs(np.arctan2(-x, y)) < np.pi - 0.14
    return [float(np.mean(np.abs(got - want)[(r >= lo) & (r < hi) & keep])) for lo, hi in RINGS]


def main(argv=None) -> int:
    specs = (argv if argv is not None else sys.argv[1:]) or ["specs/rover/rover_nef.yaml",
                                                              "specs/rover/rover_nef_paper.yaml"]
    print("| spec | " + " | ".join(f"{lo:g}-{hi:g} m" for lo, hi in RINGS) + " |")
    print("|---" * (len(RINGS) + 1) + "|")
    for spec in specs:
        print(f"| `{Path(spec).stem}` | " + " | ".join(f"{v:.3f}" for v in decode_errors(spec)) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
