"""Adaptive LIF: ``adaptive_lif`` (spiking) and ``adaptive_lif_rate``, as Nengo's AdaptiveLIF and AdaptiveLIFRate.

An adaptation state n is subtracted from the input current and follows the
activity a (Hz) with time constant tau_n:
                tau_n dn/dt = inc_n a - n
Step:           a = G(J - n) with G the lif step (adaptive_lif) or the lif rate curve
                (adaptive_lif_rate), then n <- n + (dt / tau_n) (inc_n a - n).
min_voltage (adaptive_lif): the lif step's voltage floor.
Rate, gain and bias: those of LIF (the response before any adaptation, n = 0), as in Nengo.
"""

from __future__ import annotations

from . import NEURONS, NeuronKind, Param
from .lif import MIN_VOLTAGE, TAU_RC, TAU_REF, lif_check, lif_gain_bias, lif_intercepts, lif_rates, lif_step

TAU_N = Param("tau_n", 1.0, "positive", "adaptation time constant (s)")
INC_N = Param("inc_n", 0.01, "nonnegative", "adaptation increment")


def _adapt(n, a, p, dt):
    n += (dt / p["tau_n"]) * (p["inc_n"] * a - n)
    return a


def _spiking_step(J, state, p, dt):
    n = state["adaptation"]
    return _adapt(n, lif_step(J - n, state, p["tau_rc"], p["tau_ref"], dt, p["min_voltage"]), p, dt)


def _rate_step(J, state, p, dt):
    n = state["adaptation"]
    return _adapt(n, lif_rates(J - n, p["tau_rc"], p["tau_ref"]), p, dt)


def _kind(name: str, spiking: bool) -> NeuronKind:
    return NeuronKind(
        name=name, summary=f"Adaptive leaky integrate-and-fire, {'spiking' if spiking else 'rate'}.",
        parameters=(TAU_N, INC_N, TAU_RC, TAU_REF) + ((MIN_VOLTAGE,) if spiking else ()),
        state=("voltage", "refractory_time", "adaptation") if spiking else ("adaptation",), spiking=spiking,
        rates=lambda J, p, dt, out=None: lif_rates(J, p["tau_rc"], p["tau_ref"], out),
        gain_bias=lambda m, c, p, dt: lif_gain_bias(name, m, c, p["tau_rc"], p["tau_ref"]),
        intercepts=lif_intercepts, step=_spiking_step if spiking else _rate_step,
        check=lambda p, m, dt: lif_check(name, p, m, dt), rate_kind="adaptive_lif_rate" if spiking else None,
        rates_in_place=True)


NEURONS.register(_kind("adaptive_lif", True))
NEURONS.register(_kind("adaptive_lif_rate", False))
