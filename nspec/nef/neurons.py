"""Neuron rates, gain/bias solving and activities over many points, for any registered neuron kind.

Pure numpy. All rates are in Hz, currents are dimensionless (LIF threshold 1).
Each kind's maths is its definition in :mod:`nspec.kinds.neurons`; this module
applies it with the kind's defaults filled in, and computes activity matrices
of large ensembles quickly. The Loihi discretisation helpers are re-exported
from :mod:`nspec.kinds.neurons.loihi`.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..kinds.neurons import NEURONS
from ..kinds.neurons.loihi import (  # noqa: F401  (the chip's discretisation, used by the loihi target)
    LOIHI_DECAY_SCALE, loihi_decay, loihi_lif_constants, loihi_refractory_steps, loihi_synapse_decay)

KINDS = NEURONS.names()


def _kind(kind: str):
    if kind not in NEURONS:
        raise ValueError(f"unknown neuron kind {kind!r}; expected one of {KINDS}")
    return NEURONS[kind]


def rates(kind: str, J, params: dict | None = None, dt: float = 0.001, out=None) -> np.ndarray:
    """Steady-state firing rate (Hz) for input current J (any shape), the kind's rate curve.

    ``out`` (kinds with ``rates_in_place``: may be J itself) receives the rates without a temporary."""
    k = _kind(kind)
    return k.rates(np.asarray(J, dtype=float), k.params(params), dt, **({"out": out} if out is not None else {}))


def gain_bias(kind: str, max_rates, intercepts, params: dict | None = None,
              dt: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Gain and bias so that r(gain*c + bias) = 0 at the intercept c and r(gain + bias) = m at x = radius.

    Kinds whose rates snap to 1/(dt*k) (loihi_lif, loihi_spiking_relu) reach
    1/(dt*ceil(1/(m*dt))) <= m there. Raises ValueError unless 0 < m (below the
    kind's highest rate) and -1 <= c < 1.
    """
    k = _kind(kind)
    return k.gain_bias(max_rates, intercepts, k.params(params), dt)


def max_rates_intercepts(kind: str, gain, bias, params: dict | None = None,
                         dt: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`gain_bias`: max_rates = rates(kind, gain + bias) and the intercepts."""
    k = _kind(kind)
    gain, bias = np.asarray(gain, float), np.asarray(bias, float)
    return rates(kind, gain + bias, params, dt), k.intercepts(gain, bias, k.params(params))


def tuning_currents(gain, bias, encoders, x, radius: float = 1.0, out=None) -> np.ndarray:
    """Input currents J = gain * (x @ e.T) / radius + bias (into ``out`` if given).

    gain, bias: (n,); encoders e: (n, d) unit rows; x: (m, d) -> J: (m, n).
    1-D encoders mean d = 1; with d = 1 a 1-D x is read as m points.
    """
    e = np.asarray(encoders, float)
    e = e[:, None] if e.ndim == 1 else e
    x = np.asarray(x, float)
    x = x.reshape(-1, e.shape[1]) if x.ndim < 2 else x
    if e.shape[1] == 1:  # an outer product: the same numbers, a third of matmul's time with k = 1
        J = np.multiply(x, e.T, out=out)
    else:
        J = np.matmul(x, np.ascontiguousarray(e.T), out=out)  # (with e.T itself and out, numpy leaves BLAS: 30x)
    J *= np.asarray(gain) / radius
    J += np.asarray(bias)
    return J


def activities(kind: str, gain, bias, encoders, x, params: dict | None = None, dt: float = 0.001,
               radius: float = 1.0, block: int = 32, threads: int | None = None) -> np.ndarray:
    """Rates (m, n) of every neuron at every point x (m, d), computed a block of rows at a time.

    The same numbers as rates(kind, tuning_currents(...)), without the passes over
    a full (m, n) temporary that make large ensembles memory-bound; LIF rates are
    computed in place in the result. Large matrices are split over ``threads`` threads
    (numpy's ufuncs release the GIL; default :func:`nspec.nef.threads.available`).
    """
    x = np.asarray(x, float)
    e = np.asarray(encoders, float)
    e = e[:, None] if e.ndim == 1 else e
    x = x.reshape(-1, e.shape[1]) if x.ndim < 2 else x
    out = np.empty((x.shape[0], e.shape[0]))
    in_place = _kind(kind).rates_in_place

    def fill(lo: int, hi: int) -> None:
        for i in range(lo, hi, block):
            rows = out[i:min(i + block, hi)]
            J = tuning_currents(gain, bias, e, x[i:min(i + block, hi)], radius, out=rows)
            if in_place:
                rates(kind, J, params, dt, out=rows)
            else:
                rows[:] = rates(kind, J, params, dt)

    if threads is None:
        from .threads import available

        threads = available()
    workers = min(threads, max(1, out.size // PARALLEL_ENTRIES))
    if workers == 1:
        fill(0, x.shape[0])
        return out
    edges = np.linspace(0, x.shape[0], workers + 1).astype(int)
    with ThreadPoolExecutor(workers) as pool:
        list(pool.map(fill, edges[:-1], edges[1:]))
    return out


PARALLEL_ENTRIES = 4_000_000  # an activities matrix this large is split over the cores
