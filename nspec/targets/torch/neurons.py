"""Neuron models on torch tensors of shape (B, n): the cpu kernels' steps, and rate curves for training.

``step`` follows nspec/targets/cpu/kernels.py exactly (same update order and
float operations, vectorised). ``rate`` gives each kind's steady-state rate
(REFERENCE section 1-2); with ``surrogate=True`` the forward value is still the
exact curve, but the gradient is that of a smooth curve:

lif, lif_rate     soft LIF: j = sigma softplus((J - 1) / sigma), sigma = 0.02,
                  r = 1 / (tau_ref + tau_rc log1p(1 / j))
loihi_lif         the same soft LIF with the chip's tau_rc', tau_ref'
relu, spiking_relu  max(J, 0) (its own gradient)
loihi_spiking_relu  exact 1 / (dt ceil(1 / (J dt))); gradient of J / (1 + J dt / 2),
                  the curve with ceil replaced by its mean (+ 1/2)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ...kinds import Table
from ...kinds.neurons import NEURONS
from ...nef import neurons as nef_neurons
from ..cpu.neurons import lif_constants



class _Torch:
    """torch, imported on first use: the table is read when a spec is compiled, where torch may be absent."""

    def __getattr__(self, name: str):
        import torch as real

        globals()["torch"] = real
        return getattr(real, name)


torch = _Torch()
SOFT_SIGMA = 0.02


def _lif_rate(J, tau_rc, tau_ref):
    on = J > 1
    safe = torch.where(on, J - 1, torch.ones_like(J))
    return torch.where(on, 1.0 / (tau_ref + tau_rc * torch.log1p(1.0 / safe)), torch.zeros_like(J))


def _soft_lif(J, tau_rc, tau_ref):
    j = SOFT_SIGMA * torch.nn.functional.softplus((J - 1) / SOFT_SIGMA)
    j = torch.clamp(j, min=1e-30)
    return 1.0 / (tau_ref + tau_rc * torch.log1p(1.0 / j))


def _loihi_relu_rate(J, dt):
    on = J > 0
    safe = torch.where(on, J, torch.ones_like(J))
    return torch.where(on, 1.0 / (dt * torch.ceil(1.0 / (safe * dt))), torch.zeros_like(J))


def _straight_through(exact, smooth):
    return smooth + (exact - smooth).detach()


def rate(kind: str, J: torch.Tensor, p: dict, dt: float = 0.001, surrogate: bool = False) -> torch.Tensor:
    """Steady-state rate (Hz) of ``kind`` at current J (``p``: every parameter); see the module doc for the
    surrogate gradients."""
    return NEURON_KERNELS[kind].rate(J, p, dt, surrogate)


def params(kind: str, p: dict, dt: float) -> tuple[float, ...]:
    """The kind's step constants, as the cpu engine plans them (see nspec/targets/cpu/kernels.py)."""
    return NEURON_KERNELS[kind].constants(NEURONS[kind].params(p), dt)


def step(kind: str, J, v, s1, s2, c: tuple, dt: float):
    """One step of the neuron model: returns (activity in Hz, v, s1, s2); states a kind does not use pass through."""
    return NEURON_KERNELS[kind].step(J, v, s1, s2, c, dt)


@dataclass(frozen=True)
class TorchNeuron:
    constants: Callable[[dict, float], tuple]  # (params, dt) -> the step's constants, planned once
    step: Callable  # (J, v, s1, s2, constants, dt) -> (activity, v, s1, s2)
    rate: Callable  # (J, params, dt, surrogate) -> Hz


def _lif_rate_curve(J, p, dt, surrogate):
    exact = _lif_rate(J, p["tau_rc"], p["tau_ref"])
    return _straight_through(exact, _soft_lif(J, p["tau_rc"], p["tau_ref"])) if surrogate else exact


def _loihi_lif_rate_curve(J, p, dt, surrogate):
    tau_rc, tau_ref = nef_neurons.loihi_lif_constants(p["tau_rc"], p["tau_ref"], dt)
    on = J > 1
    safe = torch.where(on, J - 1, torch.ones_like(J))
    period = tau_ref + tau_rc * torch.log1p(1.0 / safe)
    exact = torch.where(on, 1.0 / (dt * torch.ceil(period / dt)), torch.zeros_like(J))
    return _straight_through(exact, _soft_lif(J, tau_rc, tau_ref)) if surrogate else exact


def _loihi_relu_rate_curve(J, p, dt, surrogate):
    exact = _loihi_relu_rate(J, dt)
    if not surrogate:
        return exact
    Jp = torch.relu(J)
    return _straight_through(exact, Jp / (1.0 + 0.5 * dt * Jp))


def _relu_rate_curve(J, p, dt, surrogate):
    return torch.relu(J)


def _lif_step(J, v, clock, s2, c, dt):
    """The cpu kernel's lif step (nspec/targets/cpu/kernels.py), vectorised: ``clock`` holds
    exp((r - dt) / tau_rc) for the refractory time r (0 once it has run out), so a step needs no
    exponential or logarithm; c = (1 - exp(-dt/tau_rc), exp(-dt/tau_rc), exp(tau_ref/tau_rc), min_voltage)."""
    full, k, ref_clock, floor = c
    clock = clock * k
    g = torch.where(clock <= k, full, torch.where(clock < 1.0, 1.0 - clock, 0.0))  # full, part of the step, none
    x = v + (J - v) * g
    spk = x > 1.0
    clock = torch.where(spk, ref_clock * (J - x) / (J - 1.0), torch.where(clock >= 1.0, clock, 0.0))
    out = spk.to(J.dtype) * (1.0 / dt)
    x = torch.where(spk, 0.0, torch.where(x < floor, floor, x))
    return out, x, clock, s2


def _spiking_relu_step(J, v, s1, s2, c, dt):
    x = v + torch.relu(J) * dt
    k = torch.floor(x)
    return k * (1.0 / dt), x - k, s1, s2


def _loihi_lif_step(J, v, ref, s2, c, dt):
    keep, steps, floor = c
    zero = torch.zeros_like(J)
    hold = ref > 0.0
    x = v * keep + J * (1.0 - keep)
    x = torch.where(x < floor, floor, x)
    spk = (x > 1.0) & ~hold
    out = torch.where(spk, torch.full_like(J, 1.0 / dt), zero)
    new_v = torch.where(hold | spk, zero, x)
    new_ref = torch.where(hold, ref - 1.0, torch.where(spk, torch.full_like(J, steps), ref))
    return out, new_v, new_ref, s2


def _loihi_relu_step(J, v, s1, s2, c, dt):
    x = torch.clamp(v + J * dt, min=0.0)
    spk = x >= 1.0
    zero = torch.zeros_like(J)
    return torch.where(spk, torch.full_like(J, 1.0 / dt), zero), torch.where(spk, zero, x), s1, s2


NEURON_KERNELS: Table[TorchNeuron] = Table("neuron kind", "torch")
NEURON_KERNELS.register("lif", TorchNeuron(
    lambda p, dt: (*lif_constants(p["tau_rc"], p["tau_ref"], dt), p["min_voltage"]), _lif_step, _lif_rate_curve))
NEURON_KERNELS.register("lif_rate", TorchNeuron(
    lambda p, dt: (p["tau_rc"], p["tau_ref"]),
    lambda J, v, s1, s2, c, dt: (_lif_rate(J, *c), v, s1, s2), _lif_rate_curve))
NEURON_KERNELS.register("relu", TorchNeuron(
    lambda p, dt: (), lambda J, v, s1, s2, c, dt: (torch.relu(J), v, s1, s2), _relu_rate_curve))
NEURON_KERNELS.register("spiking_relu", TorchNeuron(lambda p, dt: (), _spiking_relu_step, _relu_rate_curve))
NEURON_KERNELS.register("loihi_lif", TorchNeuron(
    lambda p, dt: (1.0 - nef_neurons.loihi_decay(p["tau_rc"], dt) / 4095.0, float(round(p["tau_ref"] / dt)),
                   p["min_voltage"]),
    _loihi_lif_step, _loihi_lif_rate_curve))
NEURON_KERNELS.register("loihi_spiking_relu", TorchNeuron(lambda p, dt: (), _loihi_relu_step, _loihi_relu_rate_curve))


def _adaptive_lif_step(J, v, ref, n, c, dt):
    out, v, ref, _ = _lif_step(J - n, v, ref, None, c[:4], dt)
    return out, v, ref, n + c[4] * (c[5] * out - n)


def _adaptive_lif_rate_step(J, v, n, s2, c, dt):
    out = _lif_rate(J - n, c[0], c[1])
    return out, v, n + c[2] * (c[3] * out - n), s2


NEURON_KERNELS.register("adaptive_lif", TorchNeuron(
    lambda p, dt: (*lif_constants(p["tau_rc"], p["tau_ref"], dt), p["min_voltage"], dt / p["tau_n"], p["inc_n"]),
    _adaptive_lif_step, _lif_rate_curve))
NEURON_KERNELS.register("adaptive_lif_rate", TorchNeuron(
    lambda p, dt: (p["tau_rc"], p["tau_ref"], dt / p["tau_n"], p["inc_n"]), _adaptive_lif_rate_step, _lif_rate_curve))

