"""Alpha: H(s) = 1 / (tau s + 1)^2, Nengo's Alpha. Spec: ``{alpha: tau}``.

Two lowpasses of tau in series: den = (tau^2, 2 tau, 1), num = (1,); unit DC
gain, impulse response (t / tau^2) exp(-t/tau). Discrete: the zero-order hold
of H(s) (two states, no passthrough). No chip form on Loihi 1 (one decay).
"""

from __future__ import annotations

from . import SYNAPSES, Param, SynapseKind

ALPHA = SYNAPSES.register(SynapseKind(
    name="alpha",
    params=(Param("tau", "positive"),),
    transfer=lambda p: ((1.0,), (p["tau"] ** 2, 2.0 * p["tau"], 1.0)),
    doc="H(s) = 1 / (tau s + 1)^2",
))
