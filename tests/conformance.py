"""Differential conformance: generated specs on every target, every pair compared at the tolerance it declares.

Used by tests/test_conformance.py (a derandomized subset) and bench/conformance.py (the full run).

For one generated spec (:func:`fuzzing.gen_valid` with ``conform=True``), :func:`check_spec` compiles it
for every target (a refusal is ``unsupported`` with its codes), runs each for ``STEPS`` steps on the same
host inputs, and compares:

- ``ref~cpu``, ``ref~torch`` (float64): every probe within ``FLOAT_TOL`` of max(1, its largest |value|),
  spike probes of spiking ensembles equal (tests/test_ref.py's tolerances);
- ``loihi~chipref``: the emulator's chip against :class:`nspec.targets.loihi.reference.ChipReference`,
  stepped on the same host values: every u, v, refractory counter, spike, generator state, learned
  weight, trace and readout value equal, every step;
- ``loihi~cpu``: each decoded output the loihi compile bounds (``chip_bounds``, the compile report's
  "conformance" lines) within its bound: the mean over the second half of a ``LONG_STEPS`` run;
- ``save~open:<target>``: the artifact saved, opened and rerun equals the in-memory run bit for bit
  (probes; on loihi cost() too).

A pair outside its tolerance is a divergence unless a declared deviation explains it
(``nspec.targets.loihi.DEVIATIONS``, the ``KNOWN`` table below for the work other changes do).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

import fuzzing as F

TARGETS = ("ref", "cpu", "torch", "loihi")
STEPS = 40
FLOAT_TOL = 1e-9


@dataclasses.dataclass
class Pair:
    pair: str  # "ref~cpu", "loihi~chipref", "save~open:cpu", ...
    status: str  # "ok", "divergence", "deviation:<name>", "skipped:<reason>"
    detail: str = ""


@dataclasses.dataclass
class SpecResult:
    seed: int
    compiled: dict  # target -> "ok" or "unsupported:NSxxx[,NSyyy]" or "error:<text>"
    pairs: list
    seconds: float = 0.0
    text: str = ""


# -- the chip in lockstep ------------------------------------------------------------------------------------------
def chip_lockstep(emu, steps: int, inputs: dict | None = None) -> str | None:
    """Step the emulator and a ChipReference on the same host values; the first difference, or None."""
    from nspec.targets.loihi.reference import ChipReference

    chip = emu.chip
    ref = ChipReference(chip, emu._seed)
    feed = emu._inputs.check(inputs) if inputs else None
    by_conn = {i.conn: i for i in chip.inputs if not i.spikes}
    layout, buf = emu.host.plan.layout, emu.host.plan.buf
    gens = [(i.offset, i.n) for i in chip.inputs if not i.spikes]
    for n in range(1, steps + 1):
        outs = emu._advance(feed)
        values = {by_conn[sink.removesuffix(":tochip")].name: emu.y[s].copy() for sink, s, _ in emu.y_slices}
        spikes = {i.name: buf[layout.slice(i.conn)].copy() for i in chip.inputs if i.spikes}
        errors = {}
        for rule in chip.learning:
            sink, idx = emu.io["errors"][rule.pes]
            errors[rule.pes] = outs[sink] if idx is None else np.asarray(outs[sink])[list(idx)]
        reads = ref.step(values, spikes, errors, n)
        N = chip.n_compartments
        got_gen = np.zeros(chip.n_sources)
        got_gen[emu.gen_offset:emu.gen_offset + emu.gen_v.size] = emu.gen_v
        want_gen = np.zeros(chip.n_sources)
        for i in chip.inputs:
            if not i.spikes:
                want_gen[i.offset:i.offset + i.n] = ref.gen[i.name]
        checks = [("u", emu.u, ref.state["u"]), ("v", emu.v, ref.state["v"]), ("refractory", emu.cnt, ref.state["c"]),
                  ("spikes", emu.sv, ref.sources), ("generators", got_gen[N:], want_gen[N:])]
        checks += [(f"readout {k}", emu.fromchip[k], v) for k, v in reads.items()]
        for L, R in zip(emu.learners, ref.learn):
            checks += [(f"weights {R['pes']}", L["t"]["w"], R["w"]), (f"trace {R['pes']}", L["trace"], R["trace"])]
        for what, a, b in checks:
            if not np.array_equal(np.asarray(a), np.asarray(b)):
                d = np.flatnonzero(np.asarray(a) != np.asarray(b))
                return f"step {n}: {what} differs at {d[:5].tolist()} ({np.asarray(a)[d[:3]]} vs {np.asarray(b)[d[:3]]})"
    del gens
    return None
