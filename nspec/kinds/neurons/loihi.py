"""The neurons Loihi runs: ``loihi_lif`` and ``loihi_spiking_relu``, and the chip's discretisation of time constants.

Decays are 12-bit: a state decays as s <- s (4096 - d) / 4096.

loihi_lif       dv = round(-expm1(-dt/tau_rc) 4095), tau_rc' = -dt / log1p(-dv/4095),
                tau_ref' = dt round(tau_ref/dt);  period = tau_ref' + tau_rc' log1p(1/(J-1)),
                r = 1 / (dt ceil(period/dt)): rates snap to 1/(dt k) for integer k >= 1.
                Gain and bias: the LIF solve with tau_rc', tau_ref'.
                Step: while the refractory counter c > 0: c <- c - 1, v <- 0, output 0;
                else v <- max(v keep + J (1 - keep), min_voltage), keep = 1 - dv/4095; spike
                where v > 1: output 1/dt, v <- 0, c <- round(tau_ref/dt). min_voltage is 0 by
                default, the chip's floor (its compartments hold v >= vmin = 0); null: none.
loihi_spiking_relu  r(J) = 1 / (dt ceil(1 / (J dt))) for J > 0, else 0. Gain and bias: the ReLU solve.
                Step: v <- max(v + J dt, 0); spike where v >= 1: output 1/dt, v <- 0.
"""

from __future__ import annotations

import numpy as np

from . import NEURONS, NeuronKind
from .lif import MIN_VOLTAGE, TAU_RC, TAU_REF, lif_check, lif_gain_bias, lif_intercepts, lif_period, lif_rates
from .relu import relu_gain_bias, relu_intercepts, relu_rates

LOIHI_DECAY_SCALE = 4095  # decays are 12-bit: state *= (4096 - d) / 4096
# rates that snap little (1000/k Hz at dt = 1 ms) and intercepts that leave every neuron some range
CHIP_TUNING = {"default_max_rates": (100.0, 120.0), "default_intercepts": (-1.0, 0.5)}


def loihi_decay(tau: float, dt: float) -> int:
    """Voltage decay constant dv = round(-expm1(-dt/tau) * 4095), in [0, 4095].

    tau_rc = 20 ms at dt = 1 ms -> 200; tau = inf -> 0 (no leak, spiking ReLU).
    """
    return int(np.clip(np.round(-np.expm1(-dt / tau) * LOIHI_DECAY_SCALE), 0, 4095))


def loihi_synapse_decay(tau: float, dt: float) -> int:
    """Current (synapse) decay du = round(-expm1(-dt/tau) * 4095 - 1), in [0, 4095].

    The chip applies u <- u * (4096 - du - 1) / 4096.  tau_syn = 5 ms at
    dt = 1 ms -> 741.
    """
    du = np.round(-np.expm1(-dt / tau) * LOIHI_DECAY_SCALE - 1)
    return int(np.clip(du, 0, 4095))


def loihi_refractory_steps(tau_ref: float, dt: float) -> int:
    """Refractory delay in steps: round(tau_ref/dt) + 1 (2 ms at dt = 1 ms -> 3)."""
    return int(np.round(tau_ref / dt)) + 1


def loihi_lif_constants(tau_rc: float, tau_ref: float, dt: float) -> tuple[float, float]:
    """Effective (tau_rc', tau_ref') of the discretised chip LIF.

    tau_rc' = -dt / log1p(-dv/4095) with dv = loihi_decay(tau_rc, dt);
    tau_ref' = dt * round(tau_ref/dt).
    """
    dv = loihi_decay(tau_rc, dt)
    tau_rc_eff = -dt / np.log1p(-dv / LOIHI_DECAY_SCALE) if dv > 0 else np.inf
    return float(tau_rc_eff), float(dt * np.round(tau_ref / dt))


def _lif_rates(J, p, dt, out=None):
    tau_rc, tau_ref = loihi_lif_constants(p["tau_rc"], p["tau_ref"], dt)
    period, on = lif_period(np.asarray(J, dtype=float), tau_rc, tau_ref)
    return on / (dt * np.ceil(period / dt))


def _lif_gain_bias(m, c, p, dt):
    return lif_gain_bias("loihi_lif", m, c, *loihi_lif_constants(p["tau_rc"], p["tau_ref"], dt))


def _lif_step(J, state, p, dt):
    v, c = state["voltage"], state["refractory_steps"]
    keep = 1.0 - loihi_decay(p["tau_rc"], dt) / LOIHI_DECAY_SCALE
    hold = c > 0
    x = np.maximum(v * keep + J * (1.0 - keep), p["min_voltage"])
    spiked = (x > 1.0) & ~hold
    c[:] = np.where(hold, c - 1.0, np.where(spiked, float(round(p["tau_ref"] / dt)), c))
    v[:] = np.where(hold | spiked, 0.0, x)
    return np.where(spiked, 1.0 / dt, 0.0)


def _relu_rates(J, p, dt, out=None):
    J = np.asarray(J, dtype=float)
    period = np.full(J.shape, np.inf)
    on = J > 0
    with np.errstate(over="ignore"):
        period[on] = 1.0 / (J[on] * dt)
    return 1.0 / (dt * np.ceil(period))


def _relu_step(J, state, p, dt):
    v = state["voltage"]
    np.maximum(v + J * dt, 0.0, out=v)
    spiked = v >= 1.0
    v[spiked] = 0.0
    return np.where(spiked, 1.0 / dt, 0.0)


def _relu_check(p, m, dt):
    if m is not None and m.max() >= 1.0 / dt:
        return [("NS207", f"max_rates reach {m.max():g} Hz; a loihi_spiking_relu neuron fires below "
                 f"1/dt = {1.0 / dt:g} Hz", "max_rates", "")]
    return []


NEURONS.register(NeuronKind(
    name="loihi_lif", summary="Leaky integrate-and-fire as Loihi computes it (12-bit decays, whole-step refractory).",
    parameters=(TAU_RC, TAU_REF, MIN_VOLTAGE), state=("voltage", "refractory_steps"), spiking=True, rates=_lif_rates,
    gain_bias=_lif_gain_bias, intercepts=lif_intercepts, step=_lif_step,
    check=lambda p, m, dt: lif_check("loihi_lif", p, m, dt, low_default=100.0),
    unsnapped=lambda J, p, dt: lif_rates(J, *loihi_lif_constants(p["tau_rc"], p["tau_ref"], dt)), **CHIP_TUNING))

NEURONS.register(NeuronKind(
    name="loihi_spiking_relu", summary="Spiking rectified linear as Loihi computes it (rates snap to 1/(dt k)).",
    parameters=(), state=("voltage",), spiking=True, rates=_relu_rates,
    gain_bias=lambda m, c, p, dt: relu_gain_bias("loihi_spiking_relu", m, c), intercepts=relu_intercepts,
    step=_relu_step, check=_relu_check, unsnapped=lambda J, p, dt: relu_rates(J), **CHIP_TUNING))
