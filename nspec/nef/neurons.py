"""Neuron rate curves, gain/bias solving and Loihi discretisation helpers.

Pure numpy.  All rates are in Hz, currents are dimensionless (LIF threshold 1).

Kinds
-----
``lif``, ``lif_rate``
    r(J) = 1 / (tau_ref + tau_rc * log1p(1 / (J - 1)))   for J > 1, else 0.
``relu``, ``spiking_relu``
    r(J) = max(J, 0).
``loihi_lif``
    The rate the Loihi chip actually produces: dv = round(-expm1(-dt/tau_rc)*4095),
    tau_rc' = -dt / log1p(-dv/4095), tau_ref' = dt * round(tau_ref/dt),
    period = tau_ref' + tau_rc' * log1p(1/(J-1)),  r = 1 / (dt * ceil(period/dt)).
``loihi_spiking_relu``
    r(J) = 1 / (dt * ceil(1 / (J*dt)))   for J > 0, else 0.

Loihi rates snap to 1/(dt*k) for integer k >= 1 (1000/k Hz at dt = 1 ms).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

KINDS = ("lif", "lif_rate", "relu", "spiking_relu", "loihi_lif", "loihi_spiking_relu")
LIF_KINDS = ("lif", "lif_rate", "loihi_lif")
RELU_KINDS = ("relu", "spiking_relu", "loihi_spiking_relu")

_LIF_DEFAULTS = {"tau_rc": 0.02, "tau_ref": 0.002}
DEFAULTS: dict[str, dict[str, float]] = {
    "lif": dict(_LIF_DEFAULTS),
    "lif_rate": dict(_LIF_DEFAULTS),
    "loihi_lif": dict(_LIF_DEFAULTS),
    "relu": {},
    "spiking_relu": {},
    "loihi_spiking_relu": {},
}

LOIHI_DECAY_SCALE = 4095  # decays are 12-bit: state *= (4096 - d) / 4096


# --------------------------------------------------------------------------- #
# Loihi discretisation
# --------------------------------------------------------------------------- #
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


# --------------------------------------------------------------------------- #
# Rate curves
# --------------------------------------------------------------------------- #
def _params(kind: str, params: dict | None) -> dict:
    if kind not in KINDS:
        raise ValueError(f"unknown neuron kind {kind!r}; expected one of {KINDS}")
    p = dict(DEFAULTS[kind])
    p.update(params or {})
    return p


def _lif_period(J: np.ndarray, tau_rc: float, tau_ref: float, out=None) -> tuple[np.ndarray, np.ndarray]:
    """(ISI tau_ref + tau_rc*log1p(1/(J-1)) where J > 1 and finite junk elsewhere, the mask J > 1).

    Computed in place over the whole array, no warnings: callers multiply by the mask.
    Ufuncs with ``where=`` masks lose their SIMD loops (4x slower on the (eval points x
    neurons) matrices of large ensembles), and boolean-indexed copies cost memory.
    """
    on = J > 1
    period = np.subtract(J, 1.0, out=np.empty(J.shape) if out is None else out)  # out may be J itself
    np.maximum(period, 1e-300, out=period)
    np.reciprocal(period, out=period)
    np.log1p(period, out=period)
    period *= tau_rc
    period += tau_ref
    return period, on


def rates(kind: str, J, params: dict | None = None, dt: float = 0.001, out=None) -> np.ndarray:
    """Steady-state firing rate (Hz) for input current J (any shape); see module doc.

    ``out`` (lif, lif_rate: may be J itself) receives the rates without a temporary."""
    p = _params(kind, params)
    J = np.asarray(J, dtype=float)
    if kind in ("lif", "lif_rate"):
        period, on = _lif_period(J, p["tau_rc"], p["tau_ref"], out)
        rate = np.reciprocal(period, out=period)
        rate *= on
        return rate
    if kind in ("relu", "spiking_relu"):
        return np.maximum(J, 0.0)
    if kind == "loihi_lif":
        tau_rc, tau_ref = loihi_lif_constants(p["tau_rc"], p["tau_ref"], dt)
        period, on = _lif_period(J, tau_rc, tau_ref)
        return on / (dt * np.ceil(period / dt))
    # loihi_spiking_relu
    period = np.full(J.shape, np.inf)
    on = J > 0
    with np.errstate(over="ignore"):
        period[on] = 1.0 / (J[on] * dt)
    return 1.0 / (dt * np.ceil(period))


# --------------------------------------------------------------------------- #
# Gain and bias
# --------------------------------------------------------------------------- #
def _check(kind, m, c, tau_ref):
    if np.any(~(m > 0)):
        raise ValueError(f"{kind}: max_rates must be > 0 (got min {np.min(m)!r})")
    if np.any(~((c >= -1) & (c < 1))):
        raise ValueError(f"{kind}: intercepts must lie in [-1, 1) (got range "
                         f"[{np.min(c)!r}, {np.max(c)!r}])")
    if kind in LIF_KINDS and tau_ref > 0 and np.any(m >= 1.0 / tau_ref):
        raise ValueError(f"{kind}: max_rates must be < 1/tau_ref = {1.0 / tau_ref:g} Hz "
                         f"(got max {np.max(m)!r})")


def gain_bias(kind: str, max_rates, intercepts, params: dict | None = None,
              dt: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Gain and bias so that r(gain*c + bias) = 0 at the intercept c and
    r(gain + bias) = m at x = radius.

    LIF kinds:  x = 1 / (1 - exp((tau_ref - 1/m) / tau_rc)),
                gain = (1 - x) / (c - 1),  bias = 1 - gain*c.
    ReLU kinds: gain = m / (1 - c),  bias = -c * gain.

    ``loihi_lif`` uses the LIF form with the discretised tau_rc', tau_ref'
    (see :func:`loihi_lif_constants`); ``loihi_spiking_relu`` the ReLU form.
    For those two the chip rate snaps to 1/(dt*k) at and above the intercept,
    so r(gain + bias) = 1/(dt*ceil(1/(m*dt))) <= m, equal only when 1/(m*dt)
    is an integer.

    For LIF kinds the bias is lowered by at most a few ulp so that the float64
    current gain*c + bias is <= 1, i.e. the neuron is silent exactly at c.
    Raises ValueError unless 0 < m (< 1/tau_ref for LIF kinds) and -1 <= c < 1.
    """
    p = _params(kind, params)
    m, c = np.broadcast_arrays(np.asarray(max_rates, float), np.asarray(intercepts, float))
    if kind in RELU_KINDS:
        _check(kind, m, c, 0.0)
        gain = m / (1.0 - c)
        return gain, -c * gain
    tau_rc, tau_ref = p["tau_rc"], p["tau_ref"]
    if kind == "loihi_lif":
        tau_rc, tau_ref = loihi_lif_constants(tau_rc, tau_ref, dt)
    _check(kind, m, c, tau_ref)
    x = -1.0 / np.expm1((tau_ref - 1.0 / m) / tau_rc)
    gain = (1.0 - x) / (c - 1.0)
    bias = 1.0 - gain * c
    for _ in range(4):  # float64 guard: silent at the intercept
        over = gain * c + bias > 1.0
        if not np.any(over):
            break
        bias = np.where(over, np.nextafter(bias, -np.inf), bias)
    return gain, bias


def max_rates_intercepts(kind: str, gain, bias, params: dict | None = None,
                         dt: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`gain_bias`: max_rates = rates(kind, gain + bias);
    intercepts c = (1 - bias)/gain (LIF kinds) or -bias/gain (ReLU kinds)."""
    _params(kind, params)
    gain, bias = np.asarray(gain, float), np.asarray(bias, float)
    c = (1.0 - bias) / gain if kind in LIF_KINDS else -bias / gain
    return rates(kind, gain + bias, params, dt), c


def tuning_currents(gain, bias, encoders, x, radius: float = 1.0, out=None) -> np.ndarray:
    """Input currents J = gain * (x @ e.T) / radius + bias (into ``out`` if given).

    gain, bias: (n,); encoders e: (n, d) unit rows; x: (m, d) -> J: (m, n).
    1-D encoders mean d = 1; with d = 1 a 1-D x is read as m points.
    """
    e = np.asarray(encoders, float)
    e = e[:, None] if e.ndim == 1 else e
    x = np.asarray(x, float)
    x = x.reshape(-1, e.shape[1]) if x.ndim < 2 else x
    J = np.matmul(x, np.ascontiguousarray(e.T), out=out)  # (with e.T itself and out, numpy leaves BLAS: 30x)
    J *= np.asarray(gain) / radius
    J += np.asarray(bias)
    return J


def activities(kind: str, gain, bias, encoders, x, params: dict | None = None, dt: float = 0.001,
               radius: float = 1.0, block: int = 32) -> np.ndarray:
    """Rates (m, n) of every neuron at every point x (m, d), computed a block of rows at a time.

    The same numbers as rates(kind, tuning_currents(...)), without the passes over
    a full (m, n) temporary that make large ensembles memory-bound; LIF rates are
    computed in place in the result. Large matrices are split over the cores (numpy's
    ufuncs release the GIL).
    """
    x = np.asarray(x, float)
    e = np.asarray(encoders, float)
    e = e[:, None] if e.ndim == 1 else e
    x = x.reshape(-1, e.shape[1]) if x.ndim < 2 else x
    out = np.empty((x.shape[0], e.shape[0]))
    in_place = kind in ("lif", "lif_rate")

    def fill(lo: int, hi: int) -> None:
        for i in range(lo, hi, block):
            rows = out[i:min(i + block, hi)]
            J = tuning_currents(gain, bias, e, x[i:min(i + block, hi)], radius, out=rows)
            if in_place:
                rates(kind, J, params, dt, out=rows)
            else:
                rows[:] = rates(kind, J, params, dt)

    workers = min(os.cpu_count() or 1, max(1, out.size // PARALLEL_ENTRIES))
    if workers == 1:
        fill(0, x.shape[0])
        return out
    edges = np.linspace(0, x.shape[0], workers + 1).astype(int)
    with ThreadPoolExecutor(workers) as pool:
        list(pool.map(fill, edges[:-1], edges[1:]))
    return out


PARALLEL_ENTRIES = 4_000_000  # an activities matrix this large is split over the cores
