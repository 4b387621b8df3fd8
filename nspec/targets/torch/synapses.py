"""The torch target's synapse kernels, by kind (no torch import here: read by the capability check).

- ``lowpass``: y <- c y + (1 - c) u on the connection's state tensor;
- every other kind: the state-space step y = Cs x + Ds u, x <- A x + B u on a
  (batch, n_states, components) state tensor (nspec.kinds.synapses).

Built from the registry: every synapse kind is linear, so each has an entry.
"""

from __future__ import annotations

from ...kinds import Table
from ...kinds.synapses import SYNAPSES

LOWPASS, STATE_SPACE = "lowpass", "state_space"

SYNAPSE_KERNELS: Table[str] = Table("synapse", "torch")
for _kind in SYNAPSES:
    SYNAPSE_KERNELS.register(_kind, LOWPASS if _kind == "lowpass" else STATE_SPACE)
