"""The neuron kinds the ``cpu`` target runs: its table of them, read by the capability pass.

Each entry names its branch of the compiled neuron step (nspec/targets/cpu/kernels.py),
computes that branch's constants for a parameter set and dt, and says how many rows of
extra state it keeps. This module loads no numba: a compile (which only checks what the
target supports) does not pay for the kernels; the simulator loads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from ...kinds import Table
from ...kinds.neurons.loihi import loihi_decay


@dataclass(frozen=True)
class CpuNeuron:
    kernel: str  # its branch of kernels.step_neurons: the name of that branch's id there
    constants: Callable[[dict, float], tuple[float, ...]]  # (params, dt) -> at most kernels.N_CONST numbers
    state_rows: int = 0  # rows of extra state (s1, s2) besides the voltage

    @property
    def id(self) -> int:
        """The kernel's id (loads the compiled kernels, numba)."""
        from . import kernels

        return getattr(kernels, self.kernel)


def lif_constants(tau_rc: float, tau_ref: float, dt: float) -> tuple[float, float, float]:
    """The lif kernel's constants: 1 - exp(-dt/tau_rc), exp(-dt/tau_rc), exp(tau_ref/tau_rc)."""
    return -math.expm1(-dt / tau_rc), math.exp(-dt / tau_rc), math.exp(tau_ref / tau_rc)


def _lif(p, dt):
    return (*lif_constants(p["tau_rc"], p["tau_ref"], dt), p["min_voltage"])


def _loihi_lif(p, dt):
    return 1.0 - loihi_decay(p["tau_rc"], dt) / 4095.0, float(round(p["tau_ref"] / dt)), p["min_voltage"]


def _none(p, dt):
    return ()


NEURON_KERNELS: Table[CpuNeuron] = Table("neuron kind", "cpu")
NEURON_KERNELS.register("lif", CpuNeuron("LIF", _lif, 1))
NEURON_KERNELS.register("lif_rate", CpuNeuron("LIF_RATE", lambda p, dt: (p["tau_rc"], p["tau_ref"])))
NEURON_KERNELS.register("relu", CpuNeuron("RELU", _none))
NEURON_KERNELS.register("spiking_relu", CpuNeuron("SPIKING_RELU", _none))
NEURON_KERNELS.register("loihi_lif", CpuNeuron("LOIHI_LIF", _loihi_lif, 1))  # a floor of -inf: none
NEURON_KERNELS.register("loihi_spiking_relu", CpuNeuron("LOIHI_SPIKING_RELU", _none))
NEURON_KERNELS.register("adaptive_lif", CpuNeuron(
    "ADAPTIVE_LIF", lambda p, dt: (*_lif(p, dt), dt / p["tau_n"], p["inc_n"]), 2))
NEURON_KERNELS.register("adaptive_lif_rate", CpuNeuron(
    "ADAPTIVE_LIF_RATE", lambda p, dt: (p["tau_rc"], p["tau_ref"], dt / p["tau_n"], p["inc_n"]), 1))
