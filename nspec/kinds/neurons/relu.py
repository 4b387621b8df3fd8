"""Rectified linear: ``relu`` (rate) and ``spiking_relu`` (integrate and fire without leak), as Nengo defines them.

Rate (both):  r(J) = max(J, 0).
Gain, bias:   gain = m / (1 - c),  bias = -c gain.
Step (spiking_relu): v <- v + max(J, 0) dt;  k = floor(v) spikes;  v <- v - k;  output k / dt.
"""

from __future__ import annotations

import numpy as np

from . import NEURONS, NeuronKind, check_rates_intercepts


def relu_rates(J, p=None, dt=None, out=None) -> np.ndarray:
    return np.maximum(np.asarray(J, dtype=float), 0.0, out=out)


def relu_gain_bias(kind: str, max_rates, intercepts):
    m, c = np.broadcast_arrays(np.asarray(max_rates, float), np.asarray(intercepts, float))
    check_rates_intercepts(kind, m, c)
    gain = m / (1.0 - c)
    return gain, -c * gain


def relu_intercepts(gain, bias, p) -> np.ndarray:
    return -np.asarray(bias, float) / np.asarray(gain, float)


def _spiking_step(J, state, p, dt):
    v = state["voltage"]
    v += np.maximum(J, 0.0) * dt
    k = np.floor(v)
    v -= k
    return k / dt


NEURONS.register(NeuronKind(
    name="relu", summary="Rectified linear, rate.", parameters=(), state=(), spiking=False, rates=relu_rates,
    gain_bias=lambda m, c, p, dt: relu_gain_bias("relu", m, c), intercepts=relu_intercepts,
    step=lambda J, s, p, dt: relu_rates(J)))

NEURONS.register(NeuronKind(
    name="spiking_relu", summary="Rectified linear, spiking.", parameters=(), state=("voltage",), spiking=True,
    rates=relu_rates, gain_bias=lambda m, c, p, dt: relu_gain_bias("spiking_relu", m, c),
    intercepts=relu_intercepts, step=_spiking_step, rate_kind="relu", hardware={"loihi": "loihi_spiking_relu"}))
