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

import math

import torch

from ...nef import neurons as nef_neurons

SOFT_SIGMA = 0.02
RATE_OF = {"lif": "lif_rate", "spiking_relu": "relu"}  # spiking kind -> the rate kind with its curve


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


def rate(kind: str, J: torch.Tensor, tau_rc: float = 0.02, tau_ref: float = 0.002, dt: float = 0.001,
         surrogate: bool = False) -> torch.Tensor:
    """Steady-state rate (Hz) of ``kind`` at current J; see the module doc for the surrogate gradients."""
    if kind in ("relu", "spiking_relu"):
        return torch.relu(J)
    if kind in ("lif", "lif_rate", "loihi_lif"):
        if kind == "loihi_lif":
            tau_rc, tau_ref = nef_neurons.loihi_lif_constants(tau_rc, tau_ref, dt)
        if kind == "loihi_lif":
            on = J > 1
            safe = torch.where(on, J - 1, torch.ones_like(J))
            period = tau_ref + tau_rc * torch.log1p(1.0 / safe)
            exact = torch.where(on, 1.0 / (dt * torch.ceil(period / dt)), torch.zeros_like(J))
        else:
            exact = _lif_rate(J, tau_rc, tau_ref)
        return _straight_through(exact, _soft_lif(J, tau_rc, tau_ref)) if surrogate else exact
    if kind == "loihi_spiking_relu":
        exact = _loihi_relu_rate(J, dt)
        if not surrogate:
            return exact
        Jp = torch.relu(J)
        return _straight_through(exact, Jp / (1.0 + 0.5 * dt * Jp))
    raise ValueError(f"unknown neuron kind {kind!r}")


def params(kind: str, tau_rc: float, tau_ref: float, dt: float) -> tuple[float, float, float]:
    """(p1, p2, p3) as the cpu engine plans them (see nspec/targets/cpu/kernels.py)."""
    if kind == "lif":
        return -math.expm1(-dt / tau_rc), tau_rc, tau_ref
    if kind == "lif_rate":
        return tau_rc, tau_ref, 0.0
    if kind == "loihi_lif":
        return 1.0 - nef_neurons.loihi_decay(tau_rc, dt) / 4095.0, float(round(tau_ref / dt)), 0.0
    return 0.0, 0.0, 0.0


def step(kind: str, J, v, ref, p: tuple[float, float, float], dt: float):
    """One step of the neuron model: returns (activity in Hz, new v, new ref); v, ref may be None for rates."""
    p1, p2, p3 = p
    inv = 1.0 / dt
    zero = torch.zeros_like(J)
    if kind == "lif":
        r = ref - dt
        g = torch.where(r <= 0.0, torch.full_like(J, p1),
                        torch.where(r >= dt, zero, -torch.expm1(-(dt - r) / p2)))
        x = v + (J - v) * g
        spk = x > 1.0
        safe = torch.where(spk, J - 1.0, torch.ones_like(J))
        r = torch.where(spk, p3 + dt + p2 * torch.log1p(-(x - 1.0) / safe), r)
        out = torch.where(spk, torch.full_like(J, inv), zero)
        x = torch.where(spk, zero, torch.clamp(x, min=0.0))
        return out, x, r
    if kind == "lif_rate":
        return _lif_rate(J, p1, p2), v, ref
    if kind == "relu":
        return torch.relu(J), v, ref
    if kind == "spiking_relu":
        x = v + torch.relu(J) * dt
        k = torch.floor(x)
        return k * inv, x - k, ref
    if kind == "loihi_lif":
        hold = ref > 0.0
        x = v * p1 + J * (1.0 - p1)
        spk = (x > 1.0) & ~hold
        out = torch.where(spk, torch.full_like(J, inv), zero)
        new_v = torch.where(hold | spk, zero, x)
        new_ref = torch.where(hold, ref - 1.0, torch.where(spk, torch.full_like(J, p2), ref))
        return out, new_v, new_ref
    if kind == "loihi_spiking_relu":
        x = torch.clamp(v + J * dt, min=0.0)
        spk = x >= 1.0
        return torch.where(spk, torch.full_like(J, inv), zero), torch.where(spk, zero, x), ref
    raise ValueError(f"unknown neuron kind {kind!r}")
