"""The cpu target's synapse kernels, by kind: what ``Plan`` steps each synapse kind with.

- ``lowpass``: the LOWPASS instruction, y <- c y + (1 - c) u over every lowpass
  state at once (the fast path, kernels.lowpass);
- every other kind: the STATESPACE instruction, one per group of synapses of the
  same kind and parameters, y = Cs x + Ds u, x <- A x + B u (kernels.state_space,
  the step of nspec.kinds.synapses).

Every synapse kind is a linear filter with a state-space form, so each has an
entry here; the table is built from the registry, so a new kind needs no line.
"""

from __future__ import annotations

from ...kinds import Table
from ...kinds.synapses import SYNAPSES

LOWPASS, STATE_SPACE = "lowpass", "state_space"

SYNAPSE_KERNELS: Table[str] = Table("synapse", "cpu")
for _kind in SYNAPSES:
    SYNAPSE_KERNELS.register(_kind, LOWPASS if _kind == "lowpass" else STATE_SPACE)
