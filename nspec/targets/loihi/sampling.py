"""Where a chip ensemble's activity is sampled to size its fixed-point tables (passes loihi_groups, loihi_quantise).

Points, in units of the radius: half are the ensemble's eval points; without an
input projection, the other half are uniform in the cube [-1, 1]^d, since the
chip's on/off inputs clip each dimension at the radius, not the norm: the cube
is where the chip ensemble can be driven. Activity: the rates (m, n) of its
neurons at those points, with its own rate curve.
"""

from __future__ import annotations

import numpy as np

from ... import seeds
from ...ir import Ensemble
from ...nef import neurons
from ...passes.nef_build import build_ensemble

EVAL_POINTS = 2048  # points of an ensemble where its decoded values are estimated


def points(e: Ensemble, dt: float) -> np.ndarray:
    _, built = build_ensemble(e, dt)
    m = EVAL_POINTS if e.projection is not None else EVAL_POINTS // 2
    pts = built.eval_points[:: max(1, len(built.eval_points) // m)][:m]
    if e.projection is None:
        rng = seeds.rng(e.seed, seeds.CHIP_SAMPLE_POINTS)
        pts = np.concatenate([pts, rng.uniform(-1, 1, size=(EVAL_POINTS - len(pts), e.represented))])
    return pts


class Activity:
    """Rates of chip ensembles at their sample points, computed once per ensemble."""

    def __init__(self, ops: dict, dt: float):
        self.ops, self.dt, self._rates = ops, dt, {}

    def __call__(self, name: str) -> np.ndarray:
        if name not in self._rates:
            e: Ensemble = self.ops[name]
            self._rates[name] = neurons.activities(e.neuron.kind, e.gain, e.bias, e.encoders, points(e, self.dt),
                                                   e.neuron.params(), self.dt)
        return self._rates[name]

    def sparse_rate(self, name: str) -> float:
        """10th percentile over the ensemble's sample points of its summed rate (Hz)."""
        return max(float(np.percentile(self(name).sum(axis=1), 10)), 1.0)
