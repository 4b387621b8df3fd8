"""The loihi target's typed chip IR: filled pass by pass, frozen, verified, printed, serialized, checked on read."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec import passes
from nspec.artifact import compile_spec, open_artifact
from nspec.diagnostics import NSpecError
from nspec.ir.printer import format_graph
from nspec.ir.serialize import graph_from_data, graph_to_data
from nspec.passes import PASSES, Context, PassLog, run_pipeline
from nspec.targets import loihi
from nspec.targets.loihi import board
from nspec.targets.loihi import chip as chips
from nspec.targets.loihi.verify import ChipError, verify_chip

sys.path.insert(0, str(Path(__file__).resolve().parent))
from helpers import PES  # noqa: E402

CHIP_PASSES = ["loihi_split", "loihi_groups", "loihi_blocks", "loihi_quantise", "loihi_allocate"]


@pytest.fixture(scope="module")
def built():
    log = PassLog()
    art = compile_spec(nspec.loads(PES, path="pes.yaml"), "loihi", print_after_each=True, log=log)
    return art, dict(log.dumps)


def test_loihi_chip_is_three_passes_in_the_pipeline():
    pipe = loihi.pipeline({})
    assert [p for p in pipe if p in CHIP_PASSES] == CHIP_PASSES
    assert "loihi_neurons" in pipe and "loihi_chip" not in PASSES
    assert all(p in PASSES for p in pipe)


def test_each_pass_fills_its_part_and_prints_it(built):
    _, dumps = built
    expect = {  # objects present (+) and absent (-) in the chip IR printed after each pass
        "loihi_split": ("Partition",), "loihi_groups": ("Group", "SpikeInput", "FloatTable", "FloatLearning",
                                                         "Readout", "-Block"),
        "loihi_blocks": ("Block", "FloatTable", "-SynapseTable"),
        "loihi_quantise": ("SynapseTable", "Learning", "-FloatTable", "-Placement"),
        "loihi_allocate": ("Placement", "Core", "Resources"),
    }
    assert "meta loihi.chip" not in dumps["nef_build"].split("  meta")[0]
    for name, kinds in expect.items():
        text = dumps[name].split("  meta loihi.chip:")[1]
        for k in kinds:
            present = f"    {k.lstrip('-')} " in text or f"    {k.lstrip('-')}:" in text
            assert present == (not k.startswith("-")), (name, k)
        assert max(len(line) for line in text.splitlines()) < 400  # arrays print as dtype[shape]#hash
    assert "int16[40, 200]#" in dumps["loihi_quantise"]


def test_chip_objects_are_frozen_with_read_only_arrays(built):
    chip = chips.get(built[0].graph)
    with pytest.raises(dataclasses.FrozenInstanceError):
        chip.groups[0].n = 3
    for t in chip.synapses:
        assert not t.w.flags.writeable and not t.exp.flags.writeable and t.w.dtype == np.int16
    assert chip.n_sources == chip.n_compartments + sum(i.n for i in chip.inputs)
    assert chip.placement.n_cores == len(chip.placement.cores) >= 1


def _first(items, **changes):
    return (dataclasses.replace(items[0], **changes),) + tuple(items[1:])


def _learned_first(chip):
    i = next(k for k, t in enumerate(chip.synapses) if t.learned)
    return chip.synapses[i:] + chip.synapses[:i]


BREAKS = {
    "group offset": lambda c: dataclasses.replace(c, groups=_first(c.groups, offset=1)),
    "group decay": lambda c: dataclasses.replace(c, groups=_first(c.groups, du=5000)),
    "input offset": lambda c: dataclasses.replace(c, inputs=_first(c.inputs, offset=0)),
    "table shape": lambda c: dataclasses.replace(c, synapses=_first(c.synapses, w=c.synapses[0].w[:, :1])),
    "mantissa": lambda c: dataclasses.replace(c, synapses=_first(c.synapses, w=np.full_like(c.synapses[0].w, 300))),
    "exponent": lambda c: dataclasses.replace(c, synapses=_first(c.synapses, exp=np.array(40))),
    "axon target": lambda c: dataclasses.replace(c, synapses=_first(c.synapses, pre="nowhere")),
    "block": lambda c: dataclasses.replace(c, synapses=_first(c.synapses, block="nowhere[0]")),
    "learned exponents": lambda c: dataclasses.replace(
        c, synapses=_first(_learned_first(c), exp=np.zeros(_learned_first(c)[0].w.shape[1], np.int64))),
    "block cover": lambda c: dataclasses.replace(c, blocks=_first(c.blocks, hi=c.blocks[0].hi - 1)),
    "threshold": lambda c: dataclasses.replace(c, blocks=_first(c.blocks, vth=c.blocks[0].vth + 1)),
    "bias format": lambda c: dataclasses.replace(c, blocks=_first(c.blocks, bias_exp=99)),
    "both tables": lambda c: dataclasses.replace(c, tables=(chips.FloatTable(
        name="t", conn="c", pre=c.groups[0].name, pre_kind="group", post=c.groups[0].name,
        W=np.zeros((c.groups[0].n, c.groups[0].n))),)),
    "unplaced": lambda c: dataclasses.replace(c, placement=dataclasses.replace(
        c.placement, cores=_first(c.placement.cores, blocks=c.placement.cores[0].blocks[1:]))),
    "over capacity": lambda c: dataclasses.replace(c, placement=dataclasses.replace(
        c.placement, capacity=dataclasses.replace(c.placement.capacity, compartments=1))),
    "unquantised": lambda c: dataclasses.replace(c, blocks=_first(c.blocks, scale=None)),
    "stage": lambda c: dataclasses.replace(c, passes=tuple(p for p in c.passes if p != "loihi_allocate")),
    "partition": lambda c: dataclasses.replace(c, partition=dataclasses.replace(c.partition, chip=("ghost",))),
}


@pytest.mark.parametrize("what", sorted(BREAKS))
def test_verifier_catches_each_broken_invariant(built, what):
    graph = built[0].graph
    verify_chip(graph)
    with pytest.raises(ChipError):
        verify_chip(chips.put(graph, BREAKS[what](chips.get(graph)), "test"))


def test_driver_names_the_pass_that_broke_the_chip_as_ns300(built, monkeypatch):
    graph = built[0].graph
    broken = chips.put(graph, BREAKS["mantissa"](chips.get(graph)), "test")
    monkeypatch.setattr(passes, "get", lambda name: lambda g, ctx: broken)
    with pytest.raises(NSpecError) as e:
        run_pipeline(graph, ["loihi_quantise"], Context(target="loihi"))
    assert e.value.codes == ["NS300"] and "loihi_quantise" in str(e.value)


def test_a_pass_before_the_one_it_requires_is_ns310():
    from nspec.lower import lower

    graph = lower(nspec.loads(PES, path="pes.yaml"))
    with pytest.raises(NSpecError) as e:
        run_pipeline(graph, ["loihi_blocks"], Context(target="loihi"))
    assert e.value.codes == ["NS310"]
    with pytest.raises(NSpecError) as e:  # a chip IR that lacks groups and blocks
        run_pipeline(graph, ["loihi_split", "loihi_quantise"], Context(target="loihi"))
    assert e.value.codes == ["NS310"] and "loihi_blocks" in str(e.value)


def test_serializer_round_trips_the_chip(built):
    graph = built[0].graph
    data, arrays = graph_to_data(graph)
    back = graph_from_data(json.loads(json.dumps(data)), arrays)
    assert isinstance(chips.get(back), chips.Chip)
    verify_chip(back)
    assert format_graph(back) == format_graph(graph)
    assert board.board(back)[0] == board.board(graph)[0]


def _edit_first(node, type_name: str, key: str, value) -> bool:
    """Set ``key`` of the first encoded object of ``type_name`` in a manifest; True if found."""
    if isinstance(node, dict):
        if node.get("$type") == type_name:
            node[key] = value
            return True
        return any(_edit_first(v, type_name, key, value) for v in node.values())
    if isinstance(node, list):
        return any(_edit_first(v, type_name, key, value) for v in node)
    return False


@pytest.mark.parametrize("type_name, key, value", [("Group", "offset", 7), ("Core", "blocks", {"$tuple": []}),
                                                   ("Block", "hi", 1), ("Chip", "profile_data", "{")])
def test_a_tampered_chip_in_an_artifact_is_ns302(built, tmp_path, type_name, key, value):
    built[0].save(tmp_path / "a")
    m = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert _edit_first(m, type_name, key, value)
    (tmp_path / "a" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(NSpecError) as e:
        open_artifact(tmp_path / "a").simulator()
    assert e.value.codes == ["NS302"]


def _reachable(hint, seen: set) -> None:
    """Every chip IR class a value under ``hint`` may be decoded as (the serializer decodes by hint)."""
    import dataclasses
    import typing

    if dataclasses.is_dataclass(hint) and hint not in seen:
        seen.add(hint)
        for h in typing.get_type_hints(hint).values():
            _reachable(h, seen)
    for a in typing.get_args(hint):
        _reachable(a, seen)


def test_every_chip_object_is_one_the_chip_may_hold_and_decode():
    """A class the passes put in the chip but its fields' hints leave out fails to reopen (as ConvSynapseTable
    and FloatConvTable once did: NS302 for every artifact with a convolution on the chip)."""
    seen: set = set()
    _reachable(chips.Chip, seen)
    assert set(chips.TYPES) <= seen, {t.__name__ for t in set(chips.TYPES) - seen}


def test_a_convolution_on_the_chip_round_trips_through_an_artifact(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parent / "loihi"))
    from test_layers import small_stack

    art = compile_spec(small_stack(tmp_path), "loihi")
    chip = chips.get(art.graph)
    assert {type(t).__name__ for t in chip.synapses} == {"SynapseTable", "ConvSynapseTable"}
    art.save(tmp_path / "a")
    back = nspec.open(tmp_path / "a")
    assert format_graph(back.graph) == format_graph(art.graph)
    img = {"img": np.random.default_rng(0).uniform(0, 1, 12 * 24 * 3)}
    a, b = art.simulator().run(0.05, inputs=img), back.simulator().run(0.05, inputs=img)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a) and np.abs(a["v"]).max() > 0
