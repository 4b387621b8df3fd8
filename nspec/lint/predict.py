"""Predicted decoding error of a decoded connection, before anything runs.

RMSE^2 = static^2 + noise^2, both averaged over the ensemble's eval points x:

static  the least-squares residual of the solve, rms(A(x) D - f(x));
noise   the spike noise left after the connection's lowpass synapse tau. A
        neuron firing regularly at rate r (period T = 1/r) with a random
        phase, through a filter of unit area h(t) = exp(-t/tau)/tau, gives a
        periodic signal of mean r and variance
            var(r) = (1 + q) / (2 T tau (1 - q)) - r^2,   q = exp(-T / tau);
        neurons fire independently, so noise^2(x) = sum_i d_i^2 var(r_i(x)).
        Rate neurons (lif_rate, relu) have no spike noise. In discrete time a
        spike is one step of height 1/dt and the filter is the zero-order-hold
        lowpass, which the same formula matches to O(dt / tau).
"""

from __future__ import annotations

import numpy as np


def filtered_spike_variance(rates: np.ndarray, tau: float) -> np.ndarray:
    """Variance of a regular spike train of each rate (Hz) through a unit-area lowpass of tau."""
    r = np.asarray(rates, dtype=float)
    out = np.zeros_like(r)
    on = r > 0
    T = 1.0 / r[on]
    q = np.exp(-T / tau)
    out[on] = (1 + q) / (2 * T * tau * (1 - q)) - r[on] ** 2
    return np.maximum(out, 0.0)


def predicted_rmse(A: np.ndarray, D: np.ndarray, Y: np.ndarray, spiking: bool, tau: float | None) -> tuple[float, float]:
    """(static RMSE, spike-noise RMSE) for rates A (m, n), decoders D (n, k), targets Y (m, k)."""
    static = float(np.sqrt(np.mean((A @ D - Y) ** 2)))
    if not spiking:
        return static, 0.0
    if tau is None or tau <= 0:
        return static, float("inf")  # unfiltered spikes: the error is as large as a spike
    var = filtered_spike_variance(A, tau)  # (m, n)
    noise2 = var @ (D ** 2)  # (m, k)
    return static, float(np.sqrt(np.mean(noise2)))
