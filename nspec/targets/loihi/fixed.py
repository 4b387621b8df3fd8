"""Loihi discretisation and fixed-point formats (REFERENCE section 2).

Decays (12 bits):   du = round(-expm1(-dt/tau_syn) 4095 - 1),  u <- u (4096 - du - 1) / 4096
                    dv = round(-expm1(-dt/tau_rc) 4095),       v <- v (4096 - dv) / 4096
                    (a connection without a synapse gets du = 4095: u holds one step's input)
Refractory delay:   round(tau_ref/dt) + 1 steps, counting the spike step.
Weights:            w_acc = m 2^(7 + e), |m| <= 127, e in [-6, 7]: one per learned table, one
                    per pre column (axon: its synapse format) in the others.
Threshold:          vth = m_th 2^6, m_th < 2^17.   Bias: b = m_b 2^e_b, |m_b| < 2^12, e_b <= 7.

Per-block scaling. A block's float model is J = bias + sum_tables W a (a in Hz, W in
"current per Hz") with threshold 1; on chip every current is multiplied by the
block's scale c = vth dv / 4096 (LIF; dt vth for dv = 0), so the steady-state
voltage J vth crosses vth where the float model crosses 1. A spike (1/dt Hz for
one step) into a synapse with chip decay k = (4095 - du)/4096 must add
w_acc = c (1 - k) W / dt, so that u tracks c times the float lowpass of W a.
vth is the largest value (below 2^(state_bits-2), leaving headroom for u and
bias) for which every bias mantissa and every table's largest weight still fit;
then each pre column of a table takes the smallest exponent that holds its largest weight
(a learned table: one exponent, its rows' shift).
"""

from __future__ import annotations

import math

import numpy as np

from ...nef.neurons import loihi_decay, loihi_refractory_steps, loihi_synapse_decay

NO_FILTER_DU = 4095

__all__ = ["NO_FILTER_DU", "bias_parts", "loihi_decay", "loihi_refractory_steps", "loihi_synapse_decay",
           "column_steps", "quantise_weights", "synapse_du", "synapse_keep", "table_exponent"]


def synapse_du(tau: float | None, dt: float) -> int:
    return NO_FILTER_DU if tau is None or tau <= 0 else loihi_synapse_decay(tau, dt)


def synapse_keep(du: int) -> float:
    """The fraction of u kept per step."""
    return (4096 - du - 1) / 4096.0


def table_exponent(max_acc, fmt: dict):
    """Smallest exponent e in the format's range with max_acc / 2^(7 + e) <= mantissa limit.

    ``max_acc`` a number (one exponent) or an array (one per entry, e.g. per pre column)."""
    lo, hi = fmt["weight_exp"]
    m = np.asarray(max_acc, float)
    with np.errstate(divide="ignore"):
        e = np.ceil(np.log2(np.maximum(m, 1e-300) / fmt["weight_mantissa"])) - 7
    e = np.where(m > 0, np.clip(e, lo, hi), lo).astype(np.int64)
    return int(e) if e.ndim == 0 else e


def column_steps(e, n_cols: int) -> np.ndarray:
    """2^(7 + e) per pre column, for one exponent or one per column."""
    return 2.0 ** (7 + np.broadcast_to(np.asarray(e, np.int64), (n_cols,)))


def quantise_weights(w_acc: np.ndarray, e, fmt: dict) -> np.ndarray:
    """Mantissas m = round(w_acc / 2^(7 + e)), clipped to +-weight_mantissa (int16); e one or one per column."""
    lim = fmt["weight_mantissa"]
    w = np.asarray(w_acc, float)
    return np.clip(np.round(w / column_steps(e, w.shape[-1])), -lim, lim).astype(np.int16)


def bias_parts(b: np.ndarray, fmt: dict) -> tuple[np.ndarray, int]:
    """(mantissas, one shared exponent) for integer biases b: the smallest exponent that holds max |b|."""
    lim = 2 ** (fmt["bias_mantissa_bits"] - 1) - 1
    top = float(np.max(np.abs(b))) if np.size(b) else 0.0
    e = 0 if top <= lim else int(math.ceil(math.log2(top / lim)))
    e = min(e, fmt["bias_exp_max"])
    return np.clip(np.round(np.asarray(b) / 2.0 ** e), -lim, lim).astype(np.int32), e


def block_vth(current_scale: float, max_bias: float, max_w: float, fmt: dict, max_sum: float = 0.0) -> int:
    """The block's threshold vth = m 2^vth_exp (an int): largest value with room for biases and weights.

    current_scale: c / vth (dv/4096, or dt for dv = 0); max_bias: largest |bias| in float units;
    max_w: largest per-vth accumulator weight over the block's tables, i.e. max |w_acc| / vth;
    max_sum: bound on one step's accumulator sum per vth (kept under 0.9 of the accumulator range).
    """
    limits = [2.0 ** (fmt["state_bits"] - 2), (2 ** fmt["vth_mantissa_bits"] - 1) * 2.0 ** fmt["vth_exp"]]
    bias_lim = (2 ** (fmt["bias_mantissa_bits"] - 1) - 1) * 2.0 ** fmt["bias_exp_max"]
    if max_bias * current_scale > 0:
        limits.append(bias_lim / (max_bias * current_scale))
    w_lim = fmt["weight_mantissa"] * 2.0 ** (7 + fmt["weight_exp"][1])
    if max_w > 0:
        limits.append(min(w_lim, 2.0 ** (fmt["accumulator_bits"] - 2)) / max_w)
    if max_sum > 0:
        limits.append(0.9 * 2.0 ** fmt["accumulator_bits"] / max_sum)
    step = 2 ** fmt["vth_exp"]
    return int(max(1, math.floor(min(limits) / step)) * step)
