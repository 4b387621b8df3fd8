"""Synapse kinds: linear time-invariant filters, one module each, registered in SYNAPSES.

Every synapse is a single-input single-output LTI filter applied to each
component of a connection's output u. A kind declares

- its parameters (``params``: name and type), from which its spec form
  ``{name: value}`` (one parameter) or ``{name: {param: value, ...}}`` follows;
- its continuous transfer function H(s) = num(s) / den(s) (``transfer``);
- optionally a closed-form discretisation (``discrete``), which must equal the
  zero-order hold of H(s) (lowpass's reproduces c = exp(-dt/tau) to the bit);
- optionally ``check``: what the spec value must satisfy beyond its types,
  as (param, message, note) problems, reported at the spec line;
- optionally ``as_lowpass``: the tau of the lowpass that its params make it,
  if any (lowering then gives the lowpass, which every target runs).

Discrete time (zero-order hold, as Nengo's LinearFilter with analog=True):

    x[k+1] = A x[k] + B u[k],   y[k] = C x[k] + D u[k]

One step of a synapse (``step_form``, ``reference``), as Nengo steps it: with no
passthrough (D = 0) the input is advanced one step, x <- A x + B u, y = C x;
otherwise y = C x + D u, then x <- A x + B u. Either way a step reads
y = Cs x + Ds u, then x <- A x + B u, with (Cs, Ds) = (C A, C B) when D = 0 and
(C, D) otherwise. Targets deliver the y of a step into the post object at the
start of the next step: a synapse delays by one step.

The state a target keeps per filtered component is ``n_states`` = len(den) - 1
numbers. Adding a kind: one module here; cpu and torch run it through their
state-space path, and loihi refuses it unless it maps onto the chip's decay.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import Registry

Params = dict  # param name -> float or tuple of floats


@dataclass(frozen=True, slots=True)
class Param:
    name: str
    type: str  # "positive" (a number > 0) or "coefficients" (a non-empty list of numbers)


@dataclass(frozen=True, slots=True)
class StateSpace:
    """Discrete (A, B, C, D) of one SISO filter: A (n, n), B (n,), C (n,), D a float."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float

    @property
    def n_states(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True, slots=True)
class SynapseKind:
    name: str
    params: tuple[Param, ...]
    transfer: Callable[[Params], tuple[tuple[float, ...], tuple[float, ...]]]  # (num, den) of H(s)
    discrete: Callable[[Params, float], StateSpace] | None = None  # closed form of zoh(transfer, dt)
    check: Callable[[Params], list[tuple[str, str, str]]] = field(default=lambda p: [])
    as_lowpass: Callable[[Params], float | None] = field(default=lambda p: None)  # tau of an equal lowpass
    doc: str = ""


SYNAPSES: Registry[SynapseKind] = Registry("synapse")


# --------------------------------------------------------------------------- maths


def zoh(num, den, dt: float) -> StateSpace:
    """Zero-order hold of H(s) = num(s)/den(s): controllable canonical (A, B, C, D), then

        [[Ad, Bd], [0, I]] = expm(dt [[A, B], [0, 0]]),   Cd = C, Dd = D.
    """
    import warnings

    from scipy.linalg import expm
    from scipy.signal import BadCoefficients, tf2ss

    if len(den) == 1:  # a pure gain: no state (scipy's tf2ss would give one dead state)
        return StateSpace(np.zeros((0, 0)), np.zeros(0), np.zeros(0), float(num[-1] / den[0]))
    with warnings.catch_warnings():  # scipy's note on tiny leading numerator terms, which it drops: a
        warnings.simplefilter("ignore", BadCoefficients)  # non-finite result is NS256 at the spec line
        A, B, C, D = tf2ss(np.asarray(num, float), np.asarray(den, float))
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt)
    return StateSpace(E[:n, :n], E[:n, n], C[0].copy(), float(D.item()))


def kind_of(synapse) -> tuple[str, Params] | None:
    """(kind, params) of an IR synapse value: None (same step), a float (a lowpass's tau), or a
    (kind, params) value such as nspec.ir.Synapse."""
    if synapse is None:
        return None
    if isinstance(synapse, (int, float)):
        return "lowpass", {"tau": float(synapse)}
    return synapse.kind, dict(synapse.params)


def discretise(kind: str, params: Params, dt: float) -> StateSpace:
    """The kind's discrete form for dt: its closed form where it has one, else the zero-order hold."""
    k = SYNAPSES[kind]
    if k.discrete is not None:
        return k.discrete(params, dt)
    return zoh(*k.transfer(params), dt)


def step_form(ss: StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, Cs, Ds) of one step: y = Cs x + Ds u, then x <- A x + B u (see the module docstring)."""
    if ss.D == 0.0:
        return ss.A, ss.B, ss.C @ ss.A, float(ss.C @ ss.B)
    return ss.A, ss.B, ss.C, ss.D


def reference(ss: StateSpace, u: np.ndarray) -> np.ndarray:
    """The plain numpy statement of a synapse: u (steps, ...) filtered along axis 0, step by step."""
    A, B, Cs, Ds = step_form(ss)
    x = np.zeros((ss.n_states,) + u.shape[1:])
    y = np.zeros(u.shape)
    for k in range(u.shape[0]):
        y[k] = np.tensordot(Cs, x, 1) + Ds * u[k]
        x = np.tensordot(A, x, 1) + np.multiply.outer(B, u[k])
    return y


def lowpass_decay(tau: float, dt: float) -> float:
    """c = exp(-dt/tau): a lowpass's one-step decay, y <- c y + (1 - c) u."""
    return math.exp(-dt / tau)


# --------------------------------------------------------------------------- kinds


def _load_kinds() -> None:
    """Register every kind module of this package (sorted by name: a stable registry order)."""
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        importlib.import_module(f"{__name__}.{info.name}")


_load_kinds()

__all__ = ["SYNAPSES", "Param", "StateSpace", "SynapseKind", "discretise", "kind_of", "lowpass_decay", "reference",
           "step_form", "zoh"]
