"""NEF ensembles: a population of neurons representing a vector.

Input current of neuron i for represented value x (after the optional input
projection p):   J_i = gain_i * (e_i . p(x)) / radius + bias_i + J_direct_i
Activity a = G(J) for the neuron model G (rate, or spikes of height 1/dt).
Input projection onto the hypersphere, D -> D+1:
  z = clip((x - means) / scales, -1, 1), theta = pi (z + 1) / 2,
  y_k = prod_{j<k} sin(theta_j) cos(theta_k),  y_D = prod_{j<D} sin(theta_j).
Before the NEF build pass gain, bias and encoders are None and the
distributions say how to draw them; after it they are arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import Op, op

@dataclass(frozen=True, slots=True, eq=False)
class Neuron:
    """A neuron kind (its definition: ``nspec.kinds.neurons.NEURONS[kind]``) and its parameter values.

    ``values`` holds the parameters given; the rest take the kind's defaults. Read a
    parameter as an attribute (``neuron.tau_rc``) or all of them with :meth:`params`
    (a voltage floor given as None, no floor, reads as -inf).
    """

    kind: str  # a name in nspec.kinds.neurons.NEURONS
    values: tuple[tuple[str, float | None], ...] = ()

    @property
    def definition(self):
        from ..kinds.neurons import NEURONS

        return NEURONS[self.kind]

    @property
    def spiking(self) -> bool:
        return self.definition.spiking

    def params(self) -> dict[str, float]:
        return self.definition.params(dict(self.values))

    def __getattr__(self, name: str) -> float:
        if name.startswith("_") or name in ("kind", "values"):
            raise AttributeError(name)
        p = self.params()
        if name not in p:
            raise AttributeError(f"{self.kind} neurons have no parameter '{name}'")
        return p[name]


@dataclass(frozen=True, slots=True, eq=False)
class Dist:
    """How to draw values: uniform(lo, hi), triangular(l, m, r), choice(array),
    sphere(method), ball(method), constant(value) or array(array)."""

    kind: str
    args: tuple = ()
    array: np.ndarray | None = None


@dataclass(frozen=True, slots=True, eq=False)
class Projection:
    means: np.ndarray
    scales: np.ndarray


@op
class Ensemble(Op):
    n_neurons: int
    dimensions: int  # size of the input x (the projection adds one internally)
    radius: float = 1.0
    neuron: Neuron = Neuron("lif")  # noqa: RUF009 (frozen: one shared default is safe)
    max_rates: Dist | None = None
    intercepts: Dist | None = None
    encoders_dist: Dist | None = None
    eval_points_dist: Dist | None = None
    n_eval_points: int | None = None
    projection: Projection | None = None
    seed: int | None = None
    gain: np.ndarray | None = None
    bias: np.ndarray | None = None
    encoders: np.ndarray | None = None  # (n_neurons, dimensions [+1]), unit rows

    @property
    def represented(self) -> int:
        return self.dimensions + (1 if self.projection is not None else 0)

    @property
    def reads(self) -> tuple[str, ...]:
        return (f"{self.name}.in", f"{self.name}.J")

    @property
    def writes(self) -> tuple[str, ...]:
        return (f"{self.name}.act",)

    @property
    def updates(self) -> tuple[str, ...]:
        return (f"{self.name}.state",) if self.neuron.spiking else ()
