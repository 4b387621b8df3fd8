"""Host/chip split: record what runs where, with the hardware profile, in a new chip IR.

Requires: a pruned graph with Loihi neuron kinds (pass ``loihi_neurons``).
Ensures: ``meta["loihi.chip"]`` is a new :class:`..chip.Chip` holding the
checked hardware profile (read once, here, from ``ctx.options.profile``,
relative to the spec's folder) and the partition of :mod:`..split`. What the
chip cannot run in that partition was refused (NS401) by the capability pass
(``split.refusals``).
"""

from __future__ import annotations

from ....ir import Graph
from .. import chip as chips
from .. import profile as profiles
from ..split import partition


def run(graph: Graph, ctx) -> Graph:
    loc = ctx.locate(("targets", "loihi", "profile")) if ctx.locate else None
    prof = profiles.load(ctx.options.profile, graph.meta_dict().get("spec"), ctx.root, loc)
    split = partition(graph)
    return chips.put(graph, chips.Chip(dt=graph.dt, passes=(), profile=prof.name,
                                       profile_data=chips.profile_json(prof), partition=split), "loihi_split")
