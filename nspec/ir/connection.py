"""Connections: a linear map, after an optional decoded function, through an optional synapse.

From a signal:    u = T . f(x[pre_index])                     (f the identity when absent)
From an ensemble: u = T . D . a        D solved so that D.a(x) ~ f(x[pre_index])
Full weights:     u = W . a  into the post ensemble's neuron currents,
                  W = diag(gain_post / radius_post) . E_post[post_index] . T . D
From neurons:     u = T . a[pre_index]   (pre_neurons: D is that given map, placed among the
                  n_pre columns, so no solve; with post_neurons too it is W, (n_post, n_pre))
Into neurons:     J_post[post_index] += u   (post_neurons: the post's neuron currents, no
                  encoders; from an ensemble's decoded value W = P . T . D, P placing rows)
Delivery:         post[post_index] += u                      (synapse: null, same step)
                  y <- c.y + (1 - c).u, post[post_index] += y (lowpass tau, c = exp(-dt/tau);
                  the synapse delays by one step)
                  y = Cs.x + Ds.u, x <- A.x + B.u, post[post_index] += y
                                                              (any other synapse kind: its
                  discrete state space, see nspec.kinds.synapses; also one step late)

``synapse`` is None (same step), a float (a lowpass's tau: the spec's own
shorthand, read as such by every target) or a :class:`Synapse` (kind, params).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import Op, op


@dataclass(frozen=True, slots=True, eq=False)
class Solver:
    reg: float = 0.1
    weights: bool = False
    method: str = "auto"


@dataclass(frozen=True, slots=True)
class Synapse:
    """A synapse of a registered kind other than lowpass: ``params`` as (name, value) pairs,
    a value a float or a tuple of floats (an lti's num and den)."""

    kind: str
    params: tuple[tuple[str, float | tuple[float, ...]], ...]


@op
class Connection(Op):
    pre: str  # object name
    pre_size: int
    post: str  # sink, node or ensemble name
    post_size: int
    mid_size: int  # size of f(x[pre_index]), the input of the transform
    from_ensemble: bool = False
    pre_index: tuple[int, ...] | None = None
    post_index: tuple[int, ...] | None = None
    function: str | None = None
    transform: np.ndarray | None = None  # (len(post_index), mid); None: identity
    synapse: float | Synapse | None = 0.005  # see the module docstring
    solver: Solver = Solver()
    learned: bool = False  # a PES op updates this connection's decoders
    pre_neurons: bool = False  # from the pre ensemble's neuron activities (its .neurons), not a decoded value
    post_neurons: bool = False  # into the post ensemble's neuron currents (its .neurons)
    decoders: np.ndarray | None = None  # (mid, n_pre) after the NEF build
    weights: np.ndarray | None = None  # (n_post, n_pre) for solver.weights after the NEF build

    @property
    def reads(self) -> tuple[str, ...]:
        return (f"{self.pre}.act",) if self.from_ensemble else (self.pre,)

    @property
    def writes(self) -> tuple[str, ...]:
        return (f"{self.post}.J",) if self.weights is not None or self.post_neurons else (f"{self.post}.in",)

    @property
    def updates(self) -> tuple[str, ...]:
        return (f"{self.name}.syn",) if self.synapse is not None else ()
