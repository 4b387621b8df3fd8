"""Lowpass: H(s) = 1 / (tau s + 1), Nengo's Lowpass. Spec: ``{lowpass: tau}`` or the number ``tau``.

Discrete (zero-order hold, in closed form): y <- c y + (1 - c) u with
c = exp(-dt/tau): A = c, B = 1 - c, C = 1, D = 0. One state. Loihi's
compartment current decay is this filter (du from c, see nspec.nef.neurons).
"""

from __future__ import annotations

import numpy as np

from . import SYNAPSES, Param, StateSpace, SynapseKind, lowpass_decay


def _discrete(p, dt: float) -> StateSpace:
    c = lowpass_decay(p["tau"], dt)
    return StateSpace(np.array([[c]]), np.array([1.0 - c]), np.array([1.0]), 0.0)


LOWPASS = SYNAPSES.register(SynapseKind(
    name="lowpass",
    params=(Param("tau", "positive"),),
    transfer=lambda p: ((1.0,), (p["tau"], 1.0)),
    discrete=_discrete,
    doc="y <- c y + (1 - c) u, c = exp(-dt/tau)",
))
