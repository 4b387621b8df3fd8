"""Differential conformance (tests/conformance.py): a derandomized subset of the generated specs, the chip
reference's own rules, the coverage of the generated population, and the declared deviations.

The full run is ``python bench/conformance.py --specs N --seed S`` (bench/README.md)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.targets.loihi import DEVIATIONS
from nspec.targets.loihi import reference as R

sys.path.insert(0, str(Path(__file__).resolve().parent))
import conformance as C  # noqa: E402
import fuzzing as F  # noqa: E402

SUBSET = range(60)  # 60 specs x 4 targets: >= 200 spec x target cases


@pytest.fixture(scope="module")
def results():
    return {seed: C.check_spec(seed) for seed in SUBSET}


def test_the_subset_holds_enough_cases(results):
    cases = sum(len(r.compiled) for r in results.values())
    compared = sum(p.status == "ok" for r in results.values() for p in r.pairs)
    assert cases >= 200 and compared >= 400


@pytest.mark.parametrize("seed", SUBSET)
def test_every_pair_within_its_tolerance(results, seed):
    r = results[seed]
    bad = [f"{p.pair}: {p.detail}" for p in r.pairs if p.status == "divergence"]
    assert not bad, "\n".join(bad) + "\n" + r.text


def test_every_pair_kind_is_compared(results):
    kinds = {p.pair.split(":")[0] if not p.pair.startswith("save") else p.pair
             for r in results.values() for p in r.pairs if p.status == "ok"}
    assert kinds >= {"ref~cpu", "ref~torch", "loihi~chipref", "loihi~cpu", "save~open:ref", "save~open:cpu",
                     "save~open:torch", "save~open:loihi"}


# -- the generated population covers every registered kind -------------------------------------------------------
def _walk(x):
    if isinstance(x, dict):
        yield x
        for v in x.values():
            yield from _walk(v)
    elif isinstance(x, list):
        for v in x:
            yield from _walk(v)


def test_the_generated_population_covers_every_kind():
    from nspec.kinds.layers import LAYERS
    from nspec.kinds.neurons import NEURONS
    from nspec.kinds.synapses import SYNAPSES
    from nspec.schema.models import LoihiOptions
    from nspec.targets import all_ops

    specs = [F.gen_valid(F.RandomDraw(f"conform-{s}"), conform=True) for s in range(400)]
    neurons, synapses, layers, options = set(), set(), set(), set()
    for spec in specs:
        for d in _walk(spec):
            t = d.get("type")
            neurons |= {d["neuron"] if isinstance(d.get("neuron"), str) else None}
            neurons |= {t} if t in NEURONS else set()
            layers |= {t} if t in LAYERS else set()
            synapses |= {k for k in d if k in SYNAPSES}
        synapses |= {"lowpass" for c in spec["connections"] if isinstance(c.get("synapse"), float)}
        options |= set(spec.get("targets", {}).get("loihi", {}))
    assert neurons >= set(NEURONS.names())
    assert synapses >= set(SYNAPSES.names())
    assert layers >= set(LAYERS.names())
    placement = {"on_host", "strict", "allocator", "chip_connections", "profile", "emulator_seed"}
    assert placement <= set(LoihiOptions.model_fields) and options >= placement
    assert any("input_projection" in e for s in specs for e in s.get("ensembles", {}).values())
    assert any("learning" in c for s in specs for c in s["connections"])
    ops = set()
    for spec in specs[:120]:
        ops |= {type(o).__name__ for o in nspec.compile(nspec.loads(F.to_yaml(spec), path="s.yaml"), "ref").graph.ops}
    assert ops >= {c.__name__ for c in all_ops()}


# -- the chip reference's rules, by hand ---------------------------------------------------------------------------
def test_wrap_and_decay_follow_the_chip():
    assert R.wrap(2 ** 21, 21) == -(2 ** 21) and R.wrap(2 ** 21 - 1, 21) == 2 ** 21 - 1
    assert R.wrap(-(2 ** 21) - 1, 21) == 2 ** 21 - 1
    assert R.decay(-5, 4095) == -4 and R.decay(5, 4095) == 4  # truncates toward zero
    assert R.decay(4096, 4096 - 200) == 3896


def test_a_compartment_spikes_resets_and_is_held():
    fmt = {"accumulator_bits": 21, "state_bits": 23}
    cfg = {"keep_u": np.array([0]), "keep_v": np.array([4096]), "ref": np.array([3]), "vmin": np.array([0]),
           "spiking": np.array([1])}
    state = {"u": np.zeros(1, np.int64), "v": np.zeros(1, np.int64), "c": np.zeros(1, np.int64)}
    vth, bias = np.array([100]), np.array([0])
    fired = [int(R.compartments(state, np.array([60]), cfg, vth, bias, fmt)[0]) for _ in range(6)]
    # u holds one step's input (keep 0); v: 60, 120 > 100 fires; held 2 steps at 0; 60, 120 fires
    assert fired == [0, 1, 0, 0, 0, 1]
    state["u"][:] = 0
    R.compartments(state, np.array([-50]), cfg, vth, bias, fmt)
    assert state["v"][0] >= 0  # the floor vmin


def test_splitmix64_matches_its_published_first_outputs():
    g = R.SplitMix64(0)
    # splitmix64 seeded with 0: first output 0xE220A8397B1DCDAF (Vigna's reference implementation)
    assert g.uniform() == (0xE220A8397B1DCDAF >> 11) / 2.0 ** 53


def test_the_lockstep_harness_sees_one_weight_off():
    spec = """
nspec: 1
name: one
inputs: {u: {value: 0.5}}
ensembles: {a: {n_neurons: 20, dimensions: 1}}
connections: [{from: u, to: a}]
probes: {a: {of: a, synapse: 0.01}}
"""
    emu = nspec.compile(nspec.loads(spec, path="s.yaml"), "loihi").simulator()
    assert C.chip_lockstep(emu, 30) is None
    emu = nspec.compile(nspec.loads(spec, path="s.yaml"), "loihi").simulator()
    emu.wacc[np.flatnonzero(emu.wacc)[0]] += 1  # one accumulator weight one unit off
    assert "differs" in C.chip_lockstep(emu, 30)


# -- declared deviations, each with its test -------------------------------------------------------------------------
def test_deviation_input_clip():
    """A host value beyond the radius reaches the chip clipped (DEVIATIONS['input-clip']): loihi~cpu says so."""
    assert "input-clip" in DEVIATIONS
    spec = """
nspec: 1
name: clip
seed: 1
inputs: {u: {value: 2.5}}
ensembles: {a: {n_neurons: 60, dimensions: 1}}
connections: [{from: u, to: a}]
probes: {a: {of: a, synapse: 0.01}}
"""
    arts = {t: nspec.compile(nspec.loads(spec, path="s.yaml"), t) for t in ("cpu", "loihi")}
    (pair,) = C.loihi_vs_cpu(arts, {})
    assert pair.status == "deviation:input-clip", pair
    within = {t: nspec.compile(nspec.loads(spec.replace("2.5", "0.5"), path="s.yaml"), t) for t in ("cpu", "loihi")}
    assert [p.status for p in C.loihi_vs_cpu(within, {})] == ["ok"]


def test_the_bound_is_in_the_compile_report():
    spec = """
nspec: 1
name: rep
inputs: {u: {value: 0.5}}
ensembles: {a: {n_neurons: 40, dimensions: 1}}
connections: [{from: u, to: a}]
probes: {a: {of: a, synapse: 0.01}}
"""
    art = nspec.compile(nspec.loads(spec, path="s.yaml"), "loihi")
    assert "conformance: quantisation bound" in art.report()
