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

SPIKING = frozenset({"lif", "spiking_relu", "loihi_lif", "loihi_spiking_relu"})


@dataclass(frozen=True, slots=True, eq=False)
class Neuron:
    kind: str  # lif, lif_rate, relu, spiking_relu, loihi_lif, loihi_spiking_relu
    tau_rc: float = 0.02
    tau_ref: float = 0.002

    @property
    def spiking(self) -> bool:
        return self.kind in SPIKING

    def params(self) -> dict[str, float]:
        return {"tau_rc": self.tau_rc, "tau_ref": self.tau_ref} if "lif" in self.kind else {}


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
    neuron: Neuron = Neuron("lif")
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
