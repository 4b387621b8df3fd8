"""The chip IR's invariants, checked after every loihi pass and when the emulator reads an artifact.

``verify_chip(graph)`` raises :class:`ChipError` (the pass driver reports it
as NS300, naming the pass) at the first violation of:

- partition: every name is an op of the graph, every chip object an ensemble;
- groups: unique names, numbered contiguously from 0, n > 0, decays in
  [0, 4095], refractory delay in [1, refractory_max], vmin <= 0, bias (and
  max_rate) one per compartment; inputs numbered contiguously after them;
- tables (float or quantised): post is a group, pre is a group or an input as
  ``pre_kind`` says (so every axon has a target), shapes (rows, pre columns);
- stages: each part present exactly when the pass that fills it has run (``passes``);
- blocks: each group's blocks cover it in order; quantised blocks have a
  positive scale, and spiking ones a threshold vth = vth_mant 2^vth_exp and bias
  mantissas within the profile's formats; readouts read a quantised block;
- synapse tables: on an existing block with its rows, mantissas within
  +-weight_mantissa, exponents within weight_exp (one for a learned table);
  float and quantised tables never both present; learning rules on learned tables;
- placement: every block on exactly one core, cores numbered chip by chip,
  each core's use the sum of its blocks' and within the profile's limits, at
  most the board's chips.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...ir import Ensemble, Graph
from ...ir.layers import LayerOp
from . import chip as chips
from .profile import RESOURCES


class ChipError(ValueError):
    """The chip IR breaks an invariant (module docstring)."""


def _need(ok: bool, msg: str) -> None:
    if not ok:
        raise ChipError(msg)


def verify_chip(graph: Graph) -> None:
    chip = chips.get(graph)
    _need(isinstance(chip, chips.Chip), "graph.meta has no loihi.chip")
    prof = chips.profile_of(chip)
    _partition(chip.partition, graph)
    sizes = _groups(chip, prof["formats"])
    for t in chip.tables:
        _pre_post(t, sizes, chip)
        if isinstance(t, chips.FloatConvTable):
            _conv_shapes(t, sizes)
            continue
        _need(t.W.shape == (sizes[t.post], sizes[t.pre]), f"float table {t.name}: W has shape {t.W.shape}")
        if t.learned:
            rows = (sizes[t.post],)
            _need(t.learned.rho.shape == rows and t.learned.err_row.shape == rows,
                  f"float table {t.name}: learning rows do not match its {rows[0]} rows")
    _blocks(chip, prof["formats"])
    _synapses(chip, sizes, prof["formats"])
    _need((chip.placement is not None) == ("loihi_allocate" in chip.passes), "placement without loihi_allocate")
    if chip.placement is not None:
        _placement(chip, prof)


def _partition(p: chips.Partition, graph: Graph) -> None:
    ops = graph.by_name()
    for f in dataclasses.fields(p):
        if f.name == "moved":  # names objects of the spec (layer stacks too), not ops
            continue
        for name in getattr(p, f.name):
            _need(name in ops, f"partition.{f.name} names '{name}', which the graph lacks")
    for name in p.chip:
        _need(isinstance(ops[name], Ensemble), f"partition: '{name}' on chip is not an ensemble")
    for name in p.layers:
        _need(isinstance(ops[name], LayerOp) and name not in p.host, f"partition: '{name}' on chip is not a layer op")
    for name in p.projected:
        _need(name in p.chip and ops[name].projection is not None,
              f"partition: '{name}' is projected on the host but is not a chip ensemble with a projection")
    for m in p.moved:
        _need(isinstance(m, chips.OnHost) and m.name not in p.chip, f"partition: '{m}' moved to the host is on chip")


def _groups(chip: chips.Chip, fmt: dict) -> dict[str, int]:
    """Checks groups and inputs; returns the size of every spike source population by name."""
    sizes: dict[str, int] = {}
    offset = 0
    for g in chip.groups:
        _need(g.name not in sizes, f"group {g.name} appears twice")
        _need(g.n > 0 and g.offset == offset, f"group {g.name}: n={g.n} at offset {g.offset}, expected {offset}")
        _need(0 <= g.du <= 4095 and 0 <= g.dv <= 4095, f"group {g.name}: decays du={g.du}, dv={g.dv}")
        _need(1 <= g.ref <= max(1, fmt["refractory_max"]), f"group {g.name}: refractory delay {g.ref}")
        _need(g.vmin <= 0 and g.kind in ("ensemble", "decode", "readout", "layer"), f"group {g.name}: kind {g.kind}")
        _need(g.bias.shape == (g.n,) and (g.max_rate is None or g.max_rate.shape == (g.n,)),
              f"group {g.name}: bias or max_rate is not one per compartment")
        sizes[g.name] = g.n
        offset += g.n
    for i in chip.inputs:
        n = i.dims if i.spikes else 2 * i.dims
        _need(i.name not in sizes and i.n == n and i.offset == offset,
              f"input {i.name}: n={i.n} at offset {i.offset}, expected {n} at {offset}")
        sizes[i.name] = i.n
        offset += i.n
    return sizes


def _pre_post(t, sizes: dict[str, int], chip: chips.Chip) -> None:
    pres = {g.name for g in chip.groups} if t.pre_kind == "group" else {i.name for i in chip.inputs}
    _need(t.pre_kind in ("group", "input") and t.pre in pres, f"table {t.name}: no {t.pre_kind} '{t.pre}'")
    _need(t.post in {g.name for g in chip.groups}, f"table {t.name}: no group '{t.post}'")


def _conv_shapes(t, sizes: dict[str, int]) -> None:
    kh, kw, c, f = t.kernel.shape
    _need(int(np.prod(t.in_shape)) == sizes[t.pre] and t.in_shape[2] == c and t.out_shape[2] == f
          and len(t.strides) == 2 and min(t.strides) >= 1 and len(t.pads) == 4 and min(t.pads) >= 0,
          f"conv table {t.name}: kernel {t.kernel.shape} does not fit {t.in_shape} -> {t.out_shape}")
    for a, (n, k, s, p0, p1) in enumerate(((t.in_shape[0], kh, t.strides[0], *t.pads[:2]),
                                           (t.in_shape[1], kw, t.strides[1], *t.pads[2:]))):
        _need(t.out_shape[a] == (n + p0 + p1 - k) // s + 1, f"conv table {t.name}: output size on axis {a}")


def _blocks(chip: chips.Chip, fmt: dict) -> None:
    if "loihi_blocks" not in chip.passes:
        _need(not chip.blocks, "blocks before pass loihi_blocks")
        return
    names = [b.name for b in chip.blocks]
    _need(len(set(names)) == len(names), "block names are not unique")
    for g in chip.groups:
        spans = [(b.lo, b.hi) for b in chip.blocks if b.group == g.name]
        _need(bool(spans) and spans[0][0] == 0 and spans[-1][1] == g.n
              and all(lo < hi for lo, hi in spans) and all(a[1] == b[0] for a, b in zip(spans, spans[1:])),
              f"group {g.name}: blocks {spans} do not cover 0..{g.n}")
    groups = {g.name: g for g in chip.groups}
    _need(all(b.group in groups for b in chip.blocks), "a block names a group the chip lacks")
    quantised = [b.scale is not None for b in chip.blocks]
    if "loihi_quantise" not in chip.passes:
        _need(not any(quantised) and not chip.synapses, "fixed point before pass loihi_quantise")
        return
    _need(all(quantised) and not chip.tables, "pass loihi_quantise left a block or float table unquantised")
    bias_lim = 2 ** (fmt["bias_mantissa_bits"] - 1) - 1
    for b in chip.blocks:
        _need(np.isfinite(b.scale) and b.scale > 0, f"block {b.name}: scale {b.scale}")
        if not groups[b.group].spiking:
            _need(b.vth is None, f"block {b.name}: a readout block has a threshold")
            continue
        _need(b.vth is not None and b.vth_mant is not None and b.bias_mant is not None and b.bias_exp is not None,
              f"block {b.name}: a spiking block needs threshold and biases")
        _need(0 < b.vth_mant < 2 ** fmt["vth_mantissa_bits"] and b.vth == b.vth_mant << fmt["vth_exp"],
              f"block {b.name}: vth {b.vth} is not mantissa {b.vth_mant} 2^{fmt['vth_exp']}")
        _need(b.bias_mant.shape == (b.hi - b.lo,) and bool(np.all(np.abs(b.bias_mant) <= bias_lim))
              and 0 <= b.bias_exp <= fmt["bias_exp_max"], f"block {b.name}: biases out of format")
    for r in chip.readouts:
        _need(r.group in groups and groups[r.group].kind == "readout" and r.size == groups[r.group].n
              and (r.offset is None or r.offset.shape == (r.size,)),
              f"readout {r.conn}: group '{r.group}' is not a readout of {r.size}")


def _synapses(chip: chips.Chip, sizes: dict[str, int], fmt: dict) -> None:
    _need(not (chip.tables and chip.synapses), "float and quantised tables are both present")
    blocks = {b.name: b for b in chip.blocks}
    lo_e, hi_e = fmt["weight_exp"]
    learned = set()
    for t in chip.synapses:
        _pre_post(t, sizes, chip)
        b = blocks.get(t.block)
        _need(b is not None and (b.group, b.lo, b.hi) == (t.post, t.lo, t.hi),
              f"synapse table {t.name}: not on block {t.block} of {t.post}")
        cols = sizes[t.pre]
        if isinstance(t, chips.ConvSynapseTable):
            _conv_shapes(t, sizes)
            _need(int(np.prod(t.out_shape)) == sizes[t.post] and t.exp.shape == () and not t.learned
                  and t.kernel.dtype.kind == "i", f"conv table {t.name}: not a fixed, one-exponent table of {t.post}")
            _need(bool(np.all(np.abs(t.kernel) <= fmt["weight_mantissa"])),
                  f"conv table {t.name}: a mantissa is too big")
            _need(bool(lo_e <= t.exp <= hi_e), f"conv table {t.name}: exponent out of range")
            continue
        _need(t.w.shape == (t.hi - t.lo, cols) and t.w.dtype.kind == "i", f"synapse table {t.name}: w {t.w.shape}")
        _need(bool(np.all(np.abs(t.w) <= fmt["weight_mantissa"])), f"synapse table {t.name}: a mantissa is too big")
        _need(t.exp.shape in ((), (cols,)) and (not t.learned or t.exp.shape == ()),
              f"synapse table {t.name}: exponents have shape {t.exp.shape}")
        _need(bool(np.all((t.exp >= lo_e) & (t.exp <= hi_e))), f"synapse table {t.name}: exponent out of range")
        if t.learned:
            learned.add(t.name)
    tables = {t.name: t for t in chip.synapses}
    for L in chip.learning:
        _need(L.table in learned, f"learning {L.pes}: '{L.table}' is not a learned table")
        rows = (tables[L.table].hi - tables[L.table].lo,)
        _need(L.F.shape == rows and L.err_row.shape == rows, f"learning {L.pes}: rows do not match its table")


def _placement(chip: chips.Chip, prof) -> None:
    p = chip.placement
    _need(len(p.block_use) == len(chip.blocks), "placement: block_use does not match the blocks")
    index = {b.name: i for i, b in enumerate(chip.blocks)}
    placed = [name for c in p.cores for name in c.blocks]
    _need(sorted(placed) == sorted(index), "placement: not every block is on exactly one core")
    per_chip = prof.cores_per_chip
    cap = dataclasses.asdict(p.capacity)
    _need(cap == prof.capacity, "placement: capacity is not the profile's")
    _need(all(u.compartments == b.hi - b.lo for u, b in zip(p.block_use, chip.blocks)),
          "placement: a block's compartments are not its size")
    for i, c in enumerate(p.cores):
        _need((c.chip, c.core) == (i // per_chip, i % per_chip), f"placement: core {i} is {c.chip}.{c.core}")
        use = dataclasses.asdict(c.use)
        for r in RESOURCES:
            _need(use[r] == sum(getattr(p.block_use[index[b]], r) for b in c.blocks),
                  f"placement: core {c.chip}.{c.core} {r} is not the sum of its blocks'")
            _need(use[r] <= cap[r], f"placement: core {c.chip}.{c.core} uses {use[r]} {r} of {cap[r]}")
    _need(p.n_chips == (p.cores[-1].chip + 1 if p.cores else 0) and p.n_chips <= prof["board"]["max_chips"],
          f"placement: {p.n_chips} chips")
