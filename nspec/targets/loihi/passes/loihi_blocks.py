"""Block splitting: each compartment group cut into blocks that fit one core.

Requires: ``meta["loihi.chip"]`` with groups and float tables (pass
``loihi_groups``). Ensures: the chip's ``blocks``, group by group in order,
each group's blocks of equal size b covering it (the last one the remainder,
so that remainders can share cores), b the largest size with

  b <= compartments (a core's)                      learned and readout groups: one block
  sum_tables fan_in * dense_words(b) <= synapse_words  (dense cost bound of a core's memory)
  b * sum_(tables out) blocks(post) <= output_axons    (one axon per compartment and post block)

Raises NS402, naming the spec line, when a group cannot be split to fit: its
fan-in over the input axons of a core, synapse memory for one compartment, or
a learned or read-out group larger than a core.
"""

from __future__ import annotations

import dataclasses
import math

from ....diagnostics import Diagnostic, NSpecError
from ....ir import Graph
from .. import chip as chips
from ..cost import dense_words


def _fail(ops: dict, group: chips.Group, msg: str, notes: list[str], source: dict) -> NSpecError:
    o = ops.get(group.source)
    return NSpecError([Diagnostic("NS402", msg, o.loc if o else None, o.path if o else None, tuple(notes))], source)


def block_sizes(chip: chips.Chip, ops: dict, source: dict) -> dict[str, int]:
    """The block size b of every group (module docstring)."""
    prof = chips.profile_of(chip)
    cap, cost = prof.capacity, prof["synapse_cost"]
    into: dict[str, list[chips.FloatTable]] = {g.name: [] for g in chip.groups}
    out_of: dict[str, list[chips.FloatTable]] = {g.name: [] for g in chip.groups}
    for t in chip.tables:
        into[t.post].append(t)
        if t.pre_kind == "group":
            out_of[t.pre].append(t)
    groups = {g.name: g for g in chip.groups}
    one_block = {g.name for g in chip.groups if g.kind == "readout" or any(t.learned for t in into[g.name])}
    size = {}
    for name, g in groups.items():
        fan_in = sum(t.W.shape[1] for t in into[name])
        label = ops[g.source].path if g.source in ops else name
        if fan_in > cap["input_axons"]:
            need = math.ceil(fan_in / cap["input_axons"])
            raise _fail(ops, g, f"{label}: fan-in of {fan_in:,} axons needs {need} cores of input axons; "
                        f"the profile '{prof.name}' allows {cap['input_axons']:,} input axons a core",
                        ["send it through decode neurons (targets: loihi: chip_connections: "
                         "decode_neurons) or use fewer pre neurons"], source)

        def words(b: int) -> int:
            return sum(t.W.shape[1] * dense_words(b, cost, prof["core"]["word_bits"]) for t in into[name])

        hi = g.n if name in one_block else min(g.n, cap["compartments"])
        if words(1) > cap["synapse_words"]:
            raise _fail(ops, g, f"{label}: one compartment needs {words(1):,} words of synapse memory; the "
                        f"profile '{prof.name}' has {cap['synapse_words']:,} a core",
                        ["use decode neurons or fewer pre neurons"], source)
        lo = 1
        while lo < hi:  # largest b with words(b) within the core
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if words(mid) <= cap["synapse_words"] else (lo, mid - 1)
        size[name] = lo
    for _ in range(8):  # output axons: one per (compartment, post block)
        blocks = {n: math.ceil(groups[n].n / size[n]) for n in groups}
        changed = False
        for name in groups:
            fanout = sum(blocks[t.post] for t in out_of[name])
            if fanout and size[name] * fanout > cap["output_axons"]:
                size[name] = max(1, cap["output_axons"] // fanout)
                changed = True
        if not changed:
            break
    for name, g in groups.items():
        if g.n > cap["compartments"] and size[name] < g.n and name in one_block:
            raise _fail(ops, g, f"{g.source}: {g.n} compartments of a learned or read-out connection do "
                        f"not fit one core ({cap['compartments']})", [], source)
    return size


def run(graph: Graph, ctx) -> Graph:
    chip = chips.require(graph, "loihi_blocks", "loihi_groups", ctx.source)
    size = block_sizes(chip, graph.by_name(), ctx.source)
    blocks = tuple(chips.Block(name=f"{g.name}[{i}]", group=g.name, index=i, lo=lo, hi=min(lo + size[g.name], g.n))
                   for g in chip.groups for i, lo in enumerate(range(0, g.n, size[g.name])))
    return chips.put(graph, dataclasses.replace(chip, blocks=blocks), "loihi_blocks")
