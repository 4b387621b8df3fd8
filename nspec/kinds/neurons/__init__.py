"""Neuron kinds: what a neuron model is, declared once, read by the spec, the IR, the NEF build and every target.

A :class:`NeuronKind` declares its parameters (from which its spec model and
IR values follow), its state variables, whether it spikes, its rate curve, its
gain/bias solve, a plain numpy reference step and the kinds it maps to on
hardware. Activities are in Hz: a spike is one step's output of 1/dt.

    rates(J, p, dt)            steady-state rate (Hz) at current J (any shape)
    gain_bias(m, c, p, dt)     (gain, bias) with rates(gain c + bias) = 0 and
                               rates(gain + bias) = m (for kinds that snap their
                               rates, the nearest rate they can fire)
    intercepts(gain, bias, p)  the inverse: the x at which the neuron starts firing
    step(J, state, p, dt)      one step of length dt; updates ``state`` (a dict of
                               arrays named by ``state``) in place, returns the
                               activities
    check(p, m, dt)            problems with these parameters at max rates m
                               (code, message, field, note), for the spec checker

``p`` is the kind's parameters, every one present (:meth:`NeuronKind.params`).
The state variable named ``voltage`` of a spiking kind starts U(0, 1); every
other state starts at 0.

Kinds register themselves in :data:`NEURONS` when their module is imported;
this package imports every module in it, so a new kind is a new module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from .. import Registry


@dataclass(frozen=True)
class Param:
    """One parameter: its default, the bound it must respect and what it means.

    ``low``: "positive" (> 0), "nonnegative" (>= 0) or "floor" (a voltage floor: a finite number below the
    threshold 1, or null for none, which :meth:`NeuronKind.params` gives as -inf)."""

    name: str
    default: float
    low: str = "positive"
    doc: str = ""

    def ok(self, value: float) -> bool:
        if self.low == "floor":
            return value == -np.inf or bool(np.isfinite(value)) and value < 1
        return bool(np.isfinite(value)) and (value > 0 if self.low == "positive" else value >= 0)


Problem = tuple[str, str, str, str]  # code, message, field ("max_rates" or a parameter), note


@dataclass(frozen=True)
class NeuronKind:
    name: str
    summary: str  # one line: the spec model's description
    parameters: tuple[Param, ...]
    state: tuple[str, ...]
    spiking: bool
    rates: Callable[..., np.ndarray]  # (J, p, dt, out=None) -> Hz; ``out`` may be J itself
    gain_bias: Callable[..., tuple[np.ndarray, np.ndarray]]  # (max_rates, intercepts, p, dt)
    intercepts: Callable[..., np.ndarray]  # (gain, bias, p) -> intercepts
    step: Callable[..., np.ndarray]  # (J, state, p, dt) -> activities; the reference step
    check: Callable[..., list[Problem]] = lambda p, m, dt: []  # noqa: E731
    rate_kind: str | None = None  # the rate kind with this kind's curve (training a spiking kind)
    hardware: Mapping[str, str] = field(default_factory=dict)  # target -> the kind it runs as there
    rates_in_place: bool = False  # rates(J, p, dt, out=J) computes without a temporary
    unsnapped: Callable[..., np.ndarray] | None = None  # a kind whose rates snap to 1/(dt k): the curve
    #                                                     they snap from, (J, p, dt) -> Hz (lint W105)
    default_max_rates: tuple[float, float] = (200.0, 400.0)  # U(lo, hi): an ensemble's tuning, where the
    default_intercepts: tuple[float, float] = (-1.0, 0.9)     # spec leaves it out

    def params(self, values: Mapping[str, float] | None = None) -> dict[str, float]:
        """Every parameter's value: the defaults, overridden by ``values`` (unknown names: KeyError); a floor
        given as None (no floor) is -inf."""
        p = {q.name: q.default for q in self.parameters}
        for k, v in (values or {}).items():
            if k not in p:
                raise KeyError(f"{self.name} neurons have no parameter '{k}'; theirs: {', '.join(p) or 'none'}")
            p[k] = -np.inf if v is None else float(v)
        return p

    def initial_state(self, n: int, rng: np.random.Generator | None) -> dict[str, np.ndarray]:
        """State of n neurons before the first step: voltages U(0, 1) from ``rng`` (spiking kinds), else 0."""
        return {s: rng.uniform(0.0, 1.0, size=n) if s == "voltage" and self.spiking and rng is not None
                else np.zeros(n) for s in self.state}


NEURONS: Registry[NeuronKind] = Registry("neuron")


def check_rates_intercepts(kind: str, m: np.ndarray, c: np.ndarray, below: float | None = None,
                           why: str = "") -> None:
    """ValueError unless 0 < m (< ``below`` where given: ``why`` names it) and -1 <= c < 1: the domain of every
    gain/bias solve."""
    if np.any(~(m > 0)):
        raise ValueError(f"{kind}: max_rates must be > 0 (got min {np.min(m)!r})")
    if np.any(~((c >= -1) & (c < 1))):
        raise ValueError(f"{kind}: intercepts must lie in [-1, 1) (got range [{np.min(c)!r}, {np.max(c)!r}])")
    if below is not None and np.any(m >= below):
        raise ValueError(f"{kind}: max_rates must be < {why}{below:g} Hz (got max {np.max(m)!r})")


def kind(name: str) -> NeuronKind:
    return NEURONS[name]


def retyped(neuron, name: str):
    """An IR neuron (``nspec.ir.Neuron``) as kind ``name``, keeping the parameter values that kind has (lif ->
    lif_rate drops min_voltage; lif -> loihi_lif keeps all three)."""
    import dataclasses

    keep = {q.name for q in NEURONS[name].parameters}
    return dataclasses.replace(neuron, kind=name, values=tuple((k, v) for k, v in neuron.values if k in keep))


def _register_all() -> None:
    """Import every module of this package: each registers its kinds (a new kind is a new module)."""
    import importlib
    import pkgutil

    core = ("lif", "relu", "loihi")  # the first kinds, in the order specs and messages list them
    for m in sorted(pkgutil.iter_modules(__path__), key=lambda m: (core.index(m.name) if m.name in core else 3, m.name)):
        importlib.import_module(f"{__name__}.{m.name}")


_register_all()

__all__ = ["NEURONS", "NeuronKind", "Param", "Problem", "check_rates_intercepts", "kind", "retyped"]
