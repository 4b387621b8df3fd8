"""Seeded noise inputs: the values of a ``white_noise`` or ``band_limited`` source at given steps.

One definition for every target (cpu, torch and the loihi host run it the same way, so
their inputs are bit-identical). Values are a pure function of the source's seed and
the step number (step s is the value at t = s dt, s >= 1), so a run split into blocks,
a reset, or another target gives the same numbers. Engines ask for a block of steps at
a time, never one step from Python.

- ``white_noise`` (Nengo's WhiteNoise): x[s] ~ N(0, std^2), independent per step and
  dimension; drawn CHUNK steps at a time, chunk c from stream (c,) of the seed (nspec.seeds).
- ``band_limited`` (Nengo's WhiteSignal): a signal of L = 2 ceil(period / (2 dt)) steps
  built in the frequency domain: Gaussian complex coefficients at the frequencies
  k / (L dt) for k = 1 .. L/2, those above ``high`` set to 0, the DC term 0, then the
  inverse real FFT, scaled so that each dimension's RMS over the period is exactly
  ``rms``. It repeats: x[s] = signal[s mod L].
"""

from __future__ import annotations

import math

import numpy as np

from . import seeds

CHUNK = 1024  # white-noise steps drawn from one seed
KINDS = ("white_noise", "band_limited")


def period_steps(period: float, dt: float) -> int:
    """Samples in one period of a band-limited signal (even, so the Nyquist term is real)."""
    return 2 * max(1, math.ceil(period / dt / 2.0 - 1e-9))


def band_limited_signal(seed: int, dt: float, size: int, rms: float, high: float, period: float) -> np.ndarray:
    """One period, (L, size); see the module docstring."""
    L = period_steps(period, dt)
    n = L // 2
    rng = seeds.rng(seed)
    coef = rng.normal(0.0, 1.0, size=(n + 1, size)) + 1j * rng.normal(0.0, 1.0, size=(n + 1, size))
    coef[0] = 0.0
    coef[-1] = coef[-1].real
    coef[np.fft.rfftfreq(L, d=dt) > high] = 0.0
    signal = np.fft.irfft(coef, n=L, axis=0)
    power = np.sqrt(np.mean(signal ** 2, axis=0))
    return signal * (rms / np.where(power > 0, power, 1.0))


class Noise:
    """``noise(steps) -> (len(steps), size)`` for one noise source (an ir.Source with ``noise`` set)."""

    def __init__(self, source, dt: float):
        self.kind = source.source
        self.size = source.size
        self.seed = int(source.seed if source.seed is not None else 0)
        p = dict(source.noise)
        if self.kind == "white_noise":
            self.std = float(p["std"])
            self._chunk = (-1, None)
        else:
            self.signal = band_limited_signal(self.seed, dt, self.size, float(p["rms"]), float(p["high"]),
                                              float(p["period"]))

    def _white(self, c: int) -> np.ndarray:
        if self._chunk[0] != c:
            rng = seeds.rng(self.seed, c)
            self._chunk = (c, rng.standard_normal((CHUNK, self.size)) * self.std)
        return self._chunk[1]

    def __call__(self, steps: np.ndarray) -> np.ndarray:
        steps = np.asarray(steps, dtype=np.int64)
        if self.kind == "band_limited":
            return self.signal[steps % len(self.signal)]
        out = np.empty((len(steps), self.size))
        k = steps - 1
        for c in np.unique(k // CHUNK):  # one or two chunks for a block of consecutive steps
            at = k // CHUNK == c
            out[at] = self._white(int(c))[k[at] % CHUNK]
        return out
