"""Core allocation: place every block on a core of a chip, under every limit of the profile.

Requires: ``meta["loihi.chip"]`` with quantised blocks and synapse tables
(pass ``loihi_quantise``). Ensures: its ``placement``: the allocator used and
its status, per-block resource use, cores (chip, core index, blocks, use) and
the lower bound on cores. The allocator is ``ctx.options.allocator`` (first_fit by default, or
optimal with ``allocator_time_limit`` seconds, default 10). Cores fill chips in
order (``chip.cores`` a chip). Raises NS402 when a block alone exceeds a core
or the model needs more chips than the board has, naming the spec line and
the limit; NS404 when the allocator fails.
"""

from __future__ import annotations

import dataclasses
import math

from ....diagnostics import Diagnostic, NSpecError
from ....ir import Graph
from .. import alloc
from .. import chip as chips
from ..cost import block_resources


def run(graph: Graph, ctx) -> Graph:
    chip = chips.require(graph, "loihi_allocate", "loihi_quantise", ctx.source)
    prof = chips.profile_of(chip)
    use = block_resources(chip, prof)
    cap = prof.capacity
    ops = graph.by_name()
    groups = {g.name: g for g in chip.groups}

    def where(block: chips.Block):
        o = ops.get(groups[block.group].source)
        return (o.loc, o.path) if o else (None, None)

    for b, u in zip(chip.blocks, use):
        for r, v in u.items():
            if v > cap[r]:
                loc, path = where(b)
                raise NSpecError([Diagnostic(
                    "NS402", f"{path or b.group}: block {b.name} needs {v:,} {r.replace('_', ' ')}; the profile "
                    f"'{prof.name}' allows {cap[r]:,} a core", loc, path,
                    ("split the ensemble, use fewer connections into it, or a larger profile",))], ctx.source)
    name = ctx.options.allocator
    try:
        cores, info = alloc.allocate(name, use, cap, time_limit=ctx.options.allocator_time_limit)
    except Exception as e:  # a solver failure is a diagnostic, never a traceback
        raise NSpecError([Diagnostic("NS404", f"allocator '{name}' failed: {e}")], ctx.source) from e
    bad = alloc.violations(cores, use, cap)
    if bad:
        raise NSpecError([Diagnostic("NS404", f"allocator '{name}' produced an invalid placement: {bad[0]}")],
                         ctx.source)
    per_chip = prof.cores_per_chip
    n_chips = math.ceil(len(cores) / per_chip) if cores else 0
    max_chips = int(prof["board"]["max_chips"])
    if n_chips > max_chips:
        biggest = max(chip.groups, key=lambda g: g.n)
        o = ops.get(biggest.source)
        raise NSpecError([Diagnostic(
            "NS402", f"the model needs {len(cores):,} cores on {n_chips} chips; the profile '{prof.name}' has "
            f"{max_chips} chips of {per_chip} cores", o.loc if o else None, o.path if o else None,
            (f"the largest group is {biggest.name} ({biggest.n:,} compartments)",))], ctx.source)
    placed = tuple(chips.Core(chip=i // per_chip, core=i % per_chip, blocks=tuple(chip.blocks[b].name for b in c),
                              use=chips.resources({r: sum(use[b][r] for b in c) for r in cap}))
                   for i, c in enumerate(cores))
    placement = chips.Placement(allocator=name, status=str(info["status"]),
                                lower_bound=int(alloc.lower_bound(use, cap)), n_chips=n_chips, capacity=chips.resources(cap),
                                block_use=tuple(chips.resources(u) for u in use), cores=placed)
    return chips.put(graph, dataclasses.replace(chip, placement=placement), "loihi_allocate")
