"""Built-in host-loop tasks (no robot needed).

``host_adapt``: an adaptive-control stand-in for specs shaped like
``specs/examples/arm_adapt.yaml`` until the MuJoCo arm task exists. The host
drives the ``state`` input along a smooth quasi-periodic trajectory, an unknown
force f(state) acts, and the host feeds ``error = output - f`` back, so PES
should make the output learn f. Reported metrics: ``rmse_start`` (output vs f
over the first ``window`` seconds), ``rmse_end`` (over the last ``window``
seconds), ``improvement`` (start / end) and ``f_rms`` (the force's own RMS,
the error of an output stuck at zero).

With z = (state - means) / scales (means and scales from the receiving
ensemble's hypersphere projection, else 0 and 1), z_i(t) = 0.7 sin(2 pi t r_i /
period + phi_i) with fixed r_i in {1, 2} (so the motion repeats every period, like a
repeated reach), and f_j = amplitude * sin(pi z_j / 2) * cos(pi z_(j + d_out) / 4)
(indices mod the state size).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class HostAdapt:
    METRICS = ("rmse_start", "rmse_end", "improvement", "f_rms")

    def __init__(self, params: dict[str, Any]):
        known = {"state", "error", "output", "amplitude", "period", "window"}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"host_adapt has no parameter '{unknown[0]}' (parameters: {', '.join(sorted(known))})")
        self.state = str(params.get("state", "state"))
        self.error = str(params.get("error", "ctrl_error"))
        self.output = str(params.get("output", "u_adapt"))
        self.amplitude = float(params.get("amplitude", 0.5))
        self.period = float(params.get("period", 2.0))
        self.window = float(params.get("window", 1.0))

    def _projection(self, spec, n: int) -> tuple[np.ndarray, np.ndarray]:
        for c in spec.connections:
            ens = spec.ensembles.get(c.to)
            if c.from_ == self.state and ens is not None and ens.input_projection is not None:
                p = ens.input_projection
                return np.broadcast_to(np.asarray(p.means, float), (n,)), np.broadcast_to(np.asarray(p.scales, float), (n,))
        return np.zeros(n), np.ones(n)

    def run(self, sim, duration: float, loaded) -> tuple[dict, dict[str, float]]:
        spec = loaded.spec
        if self.state not in spec.inputs or self.error not in spec.inputs or self.output not in spec.outputs:
            raise ValueError(f"host_adapt needs host inputs '{self.state}' and '{self.error}' and an output "
                             f"'{self.output}' in the spec")
        n_state = int(spec.inputs[self.state].host)
        n_out = spec.outputs[self.output].dimensions
        means, scales = self._projection(spec, n_state)
        rng = np.random.default_rng(12345)  # the trajectory is part of the task, not of the trial's seed
        rates = rng.integers(1, 3, n_state).astype(float)  # 1 or 2 cycles per period: the motion repeats
        phases = rng.uniform(0, 2 * math.pi, n_state)
        steps = int(round(duration / sim.dt))
        t = np.arange(1, steps + 1) * sim.dt
        z = 0.7 * np.sin(2 * math.pi * t[:, None] * rates / self.period + phases)
        state = means + scales * z
        idx = (np.arange(n_out) + n_out) % n_state
        force = self.amplitude * np.sin(math.pi * z[:, :n_out] / 2) * np.cos(math.pi * z[:, idx] / 4)
        out = np.zeros((steps, n_out))
        u = np.zeros(n_out)
        for i in range(steps):
            u = sim.step({self.state: state[i], self.error: u - force[i]})[self.output]
            out[i] = u
        w = max(1, min(steps, int(round(self.window / sim.dt))))
        start = float(np.sqrt(np.mean((out[:w] - force[:w]) ** 2)))
        end = float(np.sqrt(np.mean((out[-w:] - force[-w:]) ** 2)))
        metrics = {"rmse_start": start, "rmse_end": end, "improvement": start / end if end > 0 else math.inf,
                   "f_rms": float(np.sqrt(np.mean(force ** 2)))}
        return {"t": t, self.output: out, "force": force}, metrics
