"""Leaky integrate-and-fire: ``lif`` (spiking) and ``lif_rate`` (its rate curve), as Nengo defines them.

Rate (both):   r(J) = 1 / (tau_ref + tau_rc log1p(1 / (J - 1)))  for J > 1, else 0.
Gain, bias:    x = 1 / (1 - exp((tau_ref - 1/m) / tau_rc)),
               gain = (1 - x) / (c - 1),  bias = 1 - gain c
               (the bias lowered by a few ulp where needed, so that the float64
               current gain c + bias is <= 1: silent exactly at the intercept c).
Step (lif), per step of length dt:
               r <- r - dt;  d = clip(dt - r, 0, dt)  (the part of the step out of refractory)
               v <- v + (J - v)(1 - exp(-d / tau_rc))
               spike where v > 1: output 1/dt, spike time t* = dt + tau_rc log1p(-(v - 1)/(J - 1)),
               r <- tau_ref + t*, v <- 0;  elsewhere output 0 and v <- max(v, min_voltage)
               (Nengo's LIF: a floor of 0 by default; min_voltage null: no floor).

The helpers here (:func:`lif_period`, :func:`lif_gain_bias`, :func:`lif_step`,
:func:`lif_check`) are shared by every kind of the LIF family (loihi_lif,
adaptive_lif).
"""

from __future__ import annotations

import numpy as np

from . import NEURONS, NeuronKind, Param, Problem, check_rates_intercepts

TAU_RC = Param("tau_rc", 0.02, "positive", "membrane time constant (s)")
TAU_REF = Param("tau_ref", 0.002, "nonnegative", "absolute refractory period (s)")
MIN_VOLTAGE = Param("min_voltage", 0.0, "floor", "lower bound on the voltage after each step (null: none)")

# (1/max_rate - tau_ref) / tau_rc; exp(-30) = 1e-13 keeps three digits of a gain
MAX_LIF_RATIO = 30.0


def lif_period(J: np.ndarray, tau_rc: float, tau_ref: float, out=None) -> tuple[np.ndarray, np.ndarray]:
    """(ISI tau_ref + tau_rc*log1p(1/(J-1)) where J > 1 and finite junk elsewhere, the mask J > 1).

    Computed in place over the whole array, no warnings: callers multiply by the mask.
    Ufuncs with ``where=`` masks lose their SIMD loops (4x slower on the (eval points x
    neurons) matrices of large ensembles), and boolean-indexed copies cost memory.
    log1p(1/(J-1)) is taken as log(1 + 1/(J-1)): numpy's log has SIMD loops and log1p
    does not (10 vs 21 ns an entry); 1 + 1/(J-1) rounds to within 1e-16 of itself, so
    the log term keeps 13 digits up to J = 1000.
    """
    on = J > 1
    period = np.subtract(J, 1.0, out=np.empty(J.shape) if out is None else out)  # out may be J itself
    np.maximum(period, 1e-300, out=period)
    np.reciprocal(period, out=period)
    period += 1.0
    np.log(period, out=period)
    period *= tau_rc
    period += tau_ref
    return period, on


def lif_rates(J, tau_rc: float, tau_ref: float, out=None) -> np.ndarray:
    period, on = lif_period(np.asarray(J, dtype=float), tau_rc, tau_ref, out)
    rate = np.reciprocal(period, out=period)
    rate *= on
    return rate


def lif_gain_bias(kind: str, max_rates, intercepts, tau_rc: float, tau_ref: float):
    """Gain and bias of the LIF curve with these constants (see the module doc)."""
    m, c = np.broadcast_arrays(np.asarray(max_rates, float), np.asarray(intercepts, float))
    check_rates_intercepts(kind, m, c, 1.0 / tau_ref if tau_ref > 0 else None, "1/tau_ref = ")
    x = -1.0 / np.expm1((tau_ref - 1.0 / m) / tau_rc)
    gain = (1.0 - x) / (c - 1.0)
    bias = 1.0 - gain * c
    for _ in range(4):  # float64 guard: silent at the intercept
        over = gain * c + bias > 1.0
        if not np.any(over):
            break
        bias = np.where(over, np.nextafter(bias, -np.inf), bias)
    return gain, bias


def lif_intercepts(gain, bias, p) -> np.ndarray:
    return (1.0 - np.asarray(bias, float)) / np.asarray(gain, float)


def lif_check(kind: str, p, m: np.ndarray | None, dt: float, low_default: float = 200.0) -> list[Problem]:
    """NS207 where max_rates reach 1/tau_ref; NS221 where float64 cannot compute the neuron.

    The refractory step uses exp(tau_ref / tau_rc), inf above e^700; reaching a rate r
    needs a current exp(-(1/r - tau_ref) / tau_rc) above threshold, whose gain underflows
    to nothing beyond e^-MAX_LIF_RATIO.
    """
    tau_rc, tau_ref = p["tau_rc"], p["tau_ref"]
    if m is not None and tau_ref > 0 and m.max() >= 1.0 / tau_ref:
        return [("NS207", f"max_rates reach {m.max():g} Hz; a {kind} neuron fires below "
                 f"1/tau_ref = {1.0 / tau_ref:g} Hz", "max_rates", "")]
    low = float(m.min()) if m is not None else low_default
    if tau_ref / tau_rc > 700:
        return [("NS221", f"tau_ref / tau_rc = {tau_ref / tau_rc:g}; the neuron step computes "
                 "exp(tau_ref / tau_rc), which overflows above 700", "tau_rc", "use a tau_rc of at least tau_ref / 700")]
    if (1.0 / low - tau_ref) / tau_rc > MAX_LIF_RATIO:
        return [("NS221", f"a rate of {low:g} Hz with tau_rc = {tau_rc:g} s and tau_ref = {tau_ref:g} s needs a "
                 f"current within e^-{(1.0 / low - tau_ref) / tau_rc:.3g} of threshold: the gain underflows to 0",
                 "max_rates" if m is not None else "tau_rc",
                 f"keep (1/max_rate - tau_ref) / tau_rc below {MAX_LIF_RATIO:g}, e.g. a larger tau_rc or higher max_rates")]
    return []


def lif_step(J, state, tau_rc: float, tau_ref: float, dt: float, min_voltage: float = 0.0) -> np.ndarray:
    """One lif step (module doc) on ``state`` {"voltage", "refractory_time"}; returns the activities."""
    v, r = state["voltage"], state["refractory_time"]
    r -= dt
    d = np.clip(dt - r, 0.0, dt)
    v -= (J - v) * np.expm1(-d / tau_rc)
    spiked = v > 1.0
    out = np.where(spiked, 1.0 / dt, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_spike = dt + tau_rc * np.log1p(-(v - 1.0) / (J - 1.0))
    np.maximum(v, min_voltage, out=v)
    v[spiked] = 0.0
    r[spiked] = tau_ref + t_spike[spiked]
    return out


def _rates(J, p, dt, out=None):
    return lif_rates(J, p["tau_rc"], p["tau_ref"], out)


def _gain_bias(name):
    return lambda m, c, p, dt: lif_gain_bias(name, m, c, p["tau_rc"], p["tau_ref"])


def _check(name):
    return lambda p, m, dt: lif_check(name, p, m, dt)


NEURONS.register(NeuronKind(
    name="lif", summary="Leaky integrate-and-fire, spiking.", parameters=(TAU_RC, TAU_REF, MIN_VOLTAGE),
    state=("voltage", "refractory_time"), spiking=True, rates=_rates, gain_bias=_gain_bias("lif"),
    intercepts=lif_intercepts, step=lambda J, s, p, dt: lif_step(J, s, p["tau_rc"], p["tau_ref"], dt, p["min_voltage"]),
    check=_check("lif"), rate_kind="lif_rate", hardware={"loihi": "loihi_lif"}, rates_in_place=True))

NEURONS.register(NeuronKind(
    name="lif_rate", summary="Leaky integrate-and-fire, its rate curve.", parameters=(TAU_RC, TAU_REF),
    state=(), spiking=False, rates=_rates, gain_bias=_gain_bias("lif_rate"), intercepts=lif_intercepts,
    step=lambda J, s, p, dt: lif_rates(J, p["tau_rc"], p["tau_ref"]), check=_check("lif_rate"),
    rates_in_place=True))
