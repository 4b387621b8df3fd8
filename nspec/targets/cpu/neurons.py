"""Neuron kernels of the ``cpu`` target: one compiled step per neuron kind, registered in :data:`NEURON_KERNELS`.

A kind's entry gives its kernel id (its branch of :func:`step_neurons`), its
constants for a given parameter set and dt (at most ``N_CONST``, computed once
at build time), and how many rows of extra state it keeps besides the voltage
(refractory clock, adaptation). What each kind computes is its definition in
``nspec.kinds.neurons``; the kernels compute the same (tested against the
reference steps), arranged to vectorise, activities in Hz:

lif          the refractory clock r is kept as c = exp((r - dt)/tau_rc) (see the lif branch)
lif_rate     1 / (tau_ref + tau_rc log1p(1 / (J - 1))) for J > 1, else 0
relu         max(J, 0)
spiking_relu v <- v + max(J, 0) dt; k = floor(v) spikes; v <- v - k; output k / dt
loihi_lif    counter c: while c > 0: c -= 1, v = 0; else v <- v keep + J (1 - keep);
             spike if v > 1: output 1/dt, v <- 0, c <- round(tau_ref/dt)
loihi_spiking_relu  v <- max(v + J dt, 0); spike if v >= 1: output 1/dt, v <- 0
adaptive_lif, adaptive_lif_rate  J - n through lif (lif_rate), then n <- n + (dt/tau_n)(inc_n a - n)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from numba import njit

from ...kinds import Table
from ...kinds.neurons.loihi import loihi_decay

N_CONST = 5  # constants per ensemble (seg_p columns)
LIF, LIF_RATE, RELU, SPIKING_RELU, LOIHI_LIF, LOIHI_SPIKING_RELU, ADAPTIVE_LIF, ADAPTIVE_LIF_RATE = range(8)


@dataclass(frozen=True)
class CpuNeuron:
    id: int  # the branch of step_neurons
    constants: Callable[[dict, float], tuple[float, ...]]  # (params, dt) -> at most N_CONST numbers
    state_rows: int = 0  # rows of extra state (s1, s2) besides the voltage


def lif_constants(tau_rc: float, tau_ref: float, dt: float) -> tuple[float, float, float]:
    """The lif kernel's constants: 1 - exp(-dt/tau_rc), exp(-dt/tau_rc), exp(tau_ref/tau_rc)."""
    return -math.expm1(-dt / tau_rc), math.exp(-dt / tau_rc), math.exp(tau_ref / tau_rc)


def _lif(p, dt):
    return lif_constants(p["tau_rc"], p["tau_ref"], dt)


def _loihi_lif(p, dt):
    return 1.0 - loihi_decay(p["tau_rc"], dt) / 4095.0, float(round(p["tau_ref"] / dt))


def _none(p, dt):
    return ()


NEURON_KERNELS: Table[CpuNeuron] = Table("neuron kind", "cpu")
NEURON_KERNELS.register("lif", CpuNeuron(LIF, _lif, 1))
NEURON_KERNELS.register("lif_rate", CpuNeuron(LIF_RATE, lambda p, dt: (p["tau_rc"], p["tau_ref"])))
NEURON_KERNELS.register("relu", CpuNeuron(RELU, _none))
NEURON_KERNELS.register("spiking_relu", CpuNeuron(SPIKING_RELU, _none))
NEURON_KERNELS.register("loihi_lif", CpuNeuron(LOIHI_LIF, _loihi_lif, 1))
NEURON_KERNELS.register("loihi_spiking_relu", CpuNeuron(LOIHI_SPIKING_RELU, _none))


def constants(kind: str, params: dict, dt: float) -> tuple[float, ...]:
    """The kind's kernel constants, padded with zeros to N_CONST."""
    c = tuple(float(x) for x in NEURON_KERNELS[kind].constants(params, dt))
    return c + (0.0,) * (N_CONST - len(c))


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lif_step(J, out, pos, v, ref, p1, p2, p3, inv, spikes, ns):
    # ref holds c = exp((r - dt) / tau_rc) for the refractory clock r (0 once r <= 0 is
    # reached), so that the clock's step r <- r - dt is c <- c k (k = exp(-dt/tau_rc)),
    # the partial integration 1 - exp(-(dt - r)/tau_rc) is 1 - c, and the clock set at a
    # spike, r = tau_ref + dt + tau_rc log1p(-(x - 1)/(J - 1)), is
    # c = exp(tau_ref/tau_rc) (J - x)/(J - 1): the same arithmetic as the clock in seconds
    # without a logarithm or exponential a spike. The pass over the neurons is then
    # branch-free and vectorises (branches on who spikes are unpredictable: a branchy
    # loop is 10x slower); a second, branch-free pass lists the spikes.
    n = J.shape[0]
    for i in range(n):
        c = ref[i] * p2
        g = p1 if c <= p2 else (1.0 - c if c < 1.0 else 0.0)  # full, part of the step, none
        Ji = J[i]
        x = v[i] + (Ji - v[i]) * g
        fire = x > 1.0
        out[i] = inv if fire else 0.0
        ref[i] = p3 * (Ji - x) / (Ji - 1.0) if fire else (c if c >= 1.0 else 0.0)
        v[i] = 0.0 if fire | (x < 0.0) else x
    for i in range(n):
        spikes[ns] = pos + i  # the list keeps a spare last slot
        ns += out[i] != 0.0
    return ns


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lif_rate(J, out, tau_rc, tau_ref):
    for i in range(J.shape[0]):
        out[i] = 1.0 / (tau_ref + tau_rc * math.log1p(1.0 / (J[i] - 1.0))) if J[i] > 1.0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _adapt(out, a, inc, adaptation):
    for i in range(out.shape[0]):
        adaptation[i] += a * (inc * out[i] - adaptation[i])


@njit(cache=True, nogil=True, error_model="numpy")
def step_neurons(kind, J, out, pos, v, s1, s2, p, dt, spikes, n_spikes):
    """One step of len(J) neurons of one kind; activities go to ``out``.

    v: voltages; s1, s2: the kind's extra state rows; p: its constants (see NEURON_KERNELS).
    A spiking neuron i that fires appends pos + i (its buffer position) to ``spikes``
    (count in n_spikes[0]), which needs a slot for every spiking neuron of the step and
    one spare. J may be overwritten.
    """
    inv = 1.0 / dt
    n = J.shape[0]
    ns = n_spikes[0]
    if kind == LIF:
        ns = _lif_step(J, out, pos, v, s1, p[0], p[1], p[2], inv, spikes, ns)
    elif kind == LIF_RATE:
        _lif_rate(J, out, p[0], p[1])
    elif kind == RELU:
        for i in range(n):
            out[i] = J[i] if J[i] > 0.0 else 0.0
    elif kind == SPIKING_RELU:
        for i in range(n):
            x = v[i] + (J[i] if J[i] > 0.0 else 0.0) * dt
            k = math.floor(x)
            v[i] = x - k
            out[i] = k * inv
            if k > 0.0:
                spikes[ns] = pos + i
                ns += 1
    elif kind == LOIHI_LIF:
        keep, steps = p[0], p[1]
        for i in range(n):
            if s1[i] > 0.0:
                s1[i] -= 1.0
                v[i] = 0.0
                out[i] = 0.0
                continue
            x = v[i] * keep + J[i] * (1.0 - keep)
            if x > 1.0:
                out[i] = inv
                spikes[ns] = pos + i
                ns += 1
                x = 0.0
                s1[i] = steps
            else:
                out[i] = 0.0
            v[i] = x
    elif kind == LOIHI_SPIKING_RELU:
        for i in range(n):
            x = v[i] + J[i] * dt
            if x < 0.0:
                x = 0.0
            if x >= 1.0:
                out[i] = inv
                spikes[ns] = pos + i
                ns += 1
                x = 0.0
            else:
                out[i] = 0.0
            v[i] = x
    n_spikes[0] = ns
