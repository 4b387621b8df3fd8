"""Block splitting: each compartment group cut into blocks that fit one core.

Requires: ``meta["loihi.chip"]`` with groups and float tables (pass
``loihi_groups``). Ensures: the chip's ``blocks``, group by group in order,
each group's blocks of equal size b covering it (the last one the remainder,
so that remainders can share cores), b the largest size with

  b <= compartments (a core's)                      learned and readout groups: one block
  sum_tables fan_in * dense_words(b) <= synapse_words  (dense cost bound of a core's memory)
  b * sum_(tables out) blocks(post) <= output_axons    (one axon per compartment and post block)

Layer groups (the neurons of a chip layer stack) are split with the cores in
view: each starts at the fewest equal blocks that fit a core alone (a
convolution's words and input axons counted for each block's rows:
:mod:`..layers`), then, while it lowers the cores first-fit packs the
estimated blocks into (dense upper bounds of every table, the other groups'
blocks as above), over every combination of up to MORE_BLOCKS more blocks
per layer (GRID combinations at most), then one group at a time takes one
block more while that helps. Smaller blocks of
a layer that reads few axons (a convolution) share cores with the blocks of a
layer that needs memory (a dense layer), which equal largest blocks do not.

Raises NS402, naming the spec line, when a group cannot be split to fit: its
fan-in over the input axons of a core, synapse memory for one compartment, or
a learned or read-out group larger than a core.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from ....diagnostics import Diagnostic, NSpecError
from ....ir import Graph
from .. import alloc
from .. import chip as chips
from .. import layers as chip_layers
from ..cost import dense_words

MORE_BLOCKS = 4  # a layer group tries up to this many blocks more than the fewest that fit
GRID = 256  # at most this many combinations of block counts are packed; beyond, one group at a time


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
        if g.kind == "layer":
            continue
        fan_in = sum(chip_layers.columns(t) for t in into[name])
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
        blocks = {n: math.ceil(groups[n].n / size[n]) for n in size}
        changed = False
        for name in size:
            fanout = sum(blocks.get(t.post, 1) for t in out_of[name])
            if fanout and size[name] * fanout > cap["output_axons"]:
                size[name] = max(1, cap["output_axons"] // fanout)
                changed = True
        if not changed:
            break
    for name, g in groups.items():
        if g.n > cap["compartments"] and name in size and size[name] < g.n and name in one_block:
            raise _fail(ops, g, f"{g.source}: {g.n} compartments of a learned or read-out connection do "
                        f"not fit one core ({cap['compartments']})", [], source)
    layers = [g for g in chip.groups if g.kind == "layer"]
    if layers:
        size.update(LayerSplit(chip, prof, into, out_of, size, ops, source).sizes(layers))
    return size


class LayerSplit:
    """Block sizes of the layer groups, chosen with the cores in view (module docstring)."""

    def __init__(self, chip, prof, into, out_of, size, ops, source):
        self.groups = {g.name: g for g in chip.groups}
        self.prof, self.cap, self.into, self.out_of = prof, prof.capacity, into, out_of
        self.cost, self.word = prof["synapse_cost"], prof["core"]["word_bits"]
        self.fixed = {n: math.ceil(g.n / size[n]) for n, g in self.groups.items() if n in size}
        self.ops, self.source = ops, source
        self._in: dict[tuple[str, int, int], tuple[int, int]] = {}

    def spans(self, name: str, k: int) -> list[tuple[int, int]]:
        n = self.groups[name].n
        b = math.ceil(n / k)
        return [(lo, min(lo + b, n)) for lo in range(0, n, b)]

    def table_in(self, t, lo: int, hi: int) -> tuple[int, int]:
        """(words, input axons) of a float table's rows lo .. hi - 1, an upper bound of the quantised table's."""
        key = (t.name, lo, hi)
        if key not in self._in:
            if isinstance(t, chips.FloatConvTable):
                self._in[key] = chip_layers.conv_words_and_axons(t, lo, hi, self.cost, self.word)
            else:
                cols = t.W.shape[1]
                self._in[key] = (cols * dense_words(hi - lo, self.cost, self.word), cols)
        return self._in[key]

    def block_use(self, name: str, lo: int, hi: int, counts: dict[str, int]) -> dict[str, int]:
        words = axons = 0
        for t in self.into[name]:
            w, a = self.table_in(t, lo, hi)
            words, axons = words + w, axons + a
        out = sum(counts[t.post] * (-(-(hi - lo) // t.in_shape[2]) if isinstance(t, chips.FloatConvTable)
                                    else hi - lo) for t in self.out_of[name])
        return {"compartments": hi - lo, "input_axons": axons, "output_axons": out, "synapse_words": words,
                "compartment_configs": 1, "threshold_configs": 1, "synapse_configs": max(1, len(self.into[name])),
                "trace_configs": sum(t.learned is not None for t in self.into[name])}

    def fits(self, use: dict[str, int]) -> bool:
        return all(use[r] <= self.cap[r] for r in self.cap)

    def cores(self, counts: dict[str, int]) -> float:
        use = [self.block_use(n, lo, hi, counts) for n in self.groups for lo, hi in self.spans(n, counts[n])]
        if not all(self.fits(u) for u in use):
            return math.inf
        U, cap = alloc._matrix(use), alloc._cap(self.cap)
        order = sorted(range(len(use)), key=lambda b: -float(np.max(U[b] / cap)))  # first-fit decreasing, one order
        return len(alloc._pack(order, U, cap))

    def sizes(self, layers: list[chips.Group]) -> dict[str, int]:
        counts = dict(self.fixed)
        for g in layers:  # the fewest blocks that fit a core alone (output axons: the others' counts so far)
            counts[g.name] = math.ceil(g.n / self.cap["compartments"])
        for g in layers:
            counts[g.name] = self.fewest(g, counts)
        fewest = dict(counts)
        best, best_counts = self.cores(counts), dict(counts)
        grid = [range(fewest[g.name], min(g.n, fewest[g.name] + MORE_BLOCKS) + 1) for g in layers]
        if math.prod(len(r) for r in grid) <= GRID:  # every combination of a few more blocks per layer
            for ks in itertools.product(*grid):
                c = {**counts, **{g.name: k for g, k in zip(layers, ks)}}
                n = self.cores(c)
                if n < best:
                    best, best_counts = n, c
            counts = best_counts
        while True:  # then one block more at a time, while it helps
            trials = [(self.cores({**counts, g.name: counts[g.name] + 1}), g.name) for g in layers
                      if counts[g.name] < min(g.n, fewest[g.name] + 2 * MORE_BLOCKS)]
            if not trials or min(trials)[0] >= best:
                break
            best, name = min(trials)
            counts[name] += 1
        return {g.name: math.ceil(g.n / counts[g.name]) for g in layers}

    def fewest(self, g: chips.Group, counts: dict[str, int]) -> int:
        k = counts[g.name]
        while k <= g.n:
            c = {**counts, g.name: k}
            if all(self.fits(self.block_use(g.name, lo, hi, c)) for lo, hi in self.spans(g.name, k)):
                return k
            k = max(k + 1, math.ceil(k * 1.25))
        label = self.ops[g.source].path if g.source in self.ops else g.name
        raise _fail(self.ops, g, f"{label}: the layer's blocks do not fit a core of the profile '{self.prof.name}' "
                    "even with one compartment each (input axons or synapse memory)",
                    ["put the layer on the host (targets: loihi: on_host) or use fewer inputs into it"], self.source)


def run(graph: Graph, ctx) -> Graph:
    chip = chips.require(graph, "loihi_blocks", "loihi_groups", ctx.source)
    size = block_sizes(chip, graph.by_name(), ctx.source)
    blocks = tuple(chips.Block(name=f"{g.name}[{i}]", group=g.name, index=i, lo=lo, hi=min(lo + size[g.name], g.n))
                   for g in chip.groups for i, lo in enumerate(range(0, g.n, size[g.name])))
    return chips.put(graph, dataclasses.replace(chip, blocks=blocks), "loihi_blocks")
