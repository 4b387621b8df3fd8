"""The loihi target's synapse kernels, by kind.

A Loihi 1 compartment filters its input current with one exponential decay,
u <- (1 - du/4096) u + input (du from exp(-dt/tau), nspec.nef.neurons): that is
a lowpass and nothing else. Every other kind (more than one state, or a
passthrough) is refused, with its reason, on any connection of a loihi build
(the host side, which runs on the cpu engine, is not placed by synapse kind).
"""

from __future__ import annotations

from ...kinds import Table
from ...kinds.synapses import SYNAPSES

SYNAPSE_KERNELS: Table[str] = Table("synapse", "loihi")
SYNAPSE_KERNELS.register("lowpass", "compartment current decay du")
for _kind in SYNAPSES:
    if _kind != "lowpass":
        SYNAPSE_KERNELS.refuse(_kind, "a Loihi 1 compartment filters its input with a single exponential "
                               "decay (a lowpass)")
