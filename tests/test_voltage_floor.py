"""min_voltage, the voltage floor of the LIF kinds (Nengo's LIF): in the spec, on ref, cpu, torch and the chip.

lif and adaptive_lif keep their floor 0 by default (Nengo's), loihi_lif has the chip's (v >= 0) on every
target; null is no floor. ref is the statement; cpu and torch (float64) hold its voltages to 1e-9 / 1e-10.
"""

import numpy as np
import pytest

import nspec
from nspec.diagnostics import NSpecError
from nspec.kinds.neurons import NEURONS
from nspec.passes import PassLog
from nspec.targets.loihi import chip as chips

FLOORS = """
nspec: 1
name: floors
dt: 0.001
seed: 3
inputs:
  u: {function: "sin(2*pi*3*t)"}
ensembles:
  lif0: {n_neurons: 30, dimensions: 1}
  lif_none: {n_neurons: 30, dimensions: 1, neuron: {type: lif, min_voltage: null}}
  lif_low: {n_neurons: 30, dimensions: 1, neuron: {type: lif, min_voltage: -0.4}}
  adapt_none: {n_neurons: 30, dimensions: 1, neuron: {type: adaptive_lif, tau_n: 0.1, min_voltage: null}}
  chip0: {n_neurons: 30, dimensions: 1, neuron: loihi_lif}
  chip_none: {n_neurons: 30, dimensions: 1, neuron: {type: loihi_lif, min_voltage: null}}
  chip_low: {n_neurons: 30, dimensions: 1, neuron: {type: loihi_lif, min_voltage: -0.4}}
connections:
  - {from: u, to: lif0}
  - {from: u, to: lif_none}
  - {from: u, to: lif_low}
  - {from: u, to: adapt_none}
  - {from: u, to: chip0}
  - {from: u, to: chip_none}
  - {from: u, to: chip_low}
probes:
"""
NAMES = ("lif0", "lif_none", "lif_low", "adapt_none", "chip0", "chip_none", "chip_low")
SPEC = FLOORS + "".join(f"  {n}: {{of: {n}, kind: voltage}}\n  {n}_s: {{of: {n}, kind: spikes}}\n" for n in NAMES)


def test_the_floor_is_a_parameter_of_the_spiking_lif_kinds_with_the_old_defaults():
    p = {k: {q.name: q.default for q in NEURONS[k].parameters} for k in NEURONS}
    assert p["lif"]["min_voltage"] == 0.0 and p["adaptive_lif"]["min_voltage"] == 0.0
    assert p["loihi_lif"]["min_voltage"] == 0.0  # the chip's v >= 0
    assert "min_voltage" not in p["lif_rate"] and "min_voltage" not in p["adaptive_lif_rate"]
    assert NEURONS["lif"].params({"min_voltage": None})["min_voltage"] == -np.inf


@pytest.mark.parametrize("value, code", [("1.0", "NS114"), ("2", "NS114"), (".inf", "NS218"), ("-.inf", "NS218"),
                                         ("nan", "NS216"), ("[0]", "NS112")])
def test_a_floor_is_finite_and_below_threshold_or_null(value, code):
    text = SPEC.replace("{type: lif, min_voltage: -0.4}", f"{{type: lif, min_voltage: {value}}}")
    with pytest.raises(NSpecError) as e:
        nspec.loads(text, path="f.yaml")
    assert e.value.codes == [code] and e.value.diagnostics[0].loc.line == 11


@pytest.fixture(scope="module")
def runs():
    ls = nspec.loads(SPEC, path="floors.yaml")
    out = {"ref": nspec.compile(ls, "ref").simulator().run(0.5), "cpu": nspec.compile(ls, "cpu").simulator().run(0.5)}
    pytest.importorskip("torch")
    out["torch"] = nspec.compile(ls, "torch", options={"dtype": "float64"}).simulator().run(0.5)
    return out


def test_ref_holds_each_floor(runs):
    v = runs["ref"]
    assert v["lif0"].min() == 0.0 and v["chip0"].min() == 0.0
    assert v["lif_low"].min() == pytest.approx(-0.4) and v["lif_none"].min() < -0.4
    assert v["chip_none"].min() < -0.4 and v["adapt_none"].min() < -0.4 and v["chip_low"].min() == pytest.approx(-0.4)
    assert v["lif_none_s"].sum() > 0 and v["chip_none_s"].sum() > 0


@pytest.mark.parametrize("target, tol", [("cpu", 1e-9), ("torch", 1e-10)])
def test_cpu_and_torch_give_refs_voltages_and_spikes(runs, target, tol):
    for n in NAMES:
        ref = runs["ref"][n]
        np.testing.assert_allclose(np.reshape(runs[target][n], ref.shape), ref, rtol=0, atol=tol, err_msg=n)
        np.testing.assert_array_equal(np.reshape(runs[target][f"{n}_s"], ref.shape), runs["ref"][f"{n}_s"], err_msg=n)


def test_the_chip_holds_a_floor_of_zero_or_none_and_refuses_others():
    log = PassLog()
    art = nspec.compile(nspec.loads(SPEC, path="floors.yaml"), "loihi", log=log)
    chip = chips.get(art.graph)
    vmin = {g.name: g.vmin for g in chip.groups if g.kind == "ensemble"}
    state = -(2 ** chips.profile_of(chip)["formats"]["state_bits"])
    assert vmin == {"lif0": 0, "lif_none": state, "chip0": 0, "chip_none": state}
    moved = {m.name: m.reason for m in chip.partition.moved}
    assert set(moved) == {"lif_low", "chip_low", "adapt_none"}
    assert "min_voltage -0.4" in moved["lif_low"] and "min_voltage -0.4" in moved["chip_low"]
    assert [d.loc.line for d in log.warnings if d.code == "NS440" and "chip_low" in d.message] == [15]


def test_an_artifact_with_no_floor_reopens(tmp_path):
    art = nspec.compile(nspec.loads(SPEC, path="floors.yaml"), "cpu")
    art.save(tmp_path / "a")
    back = nspec.open(tmp_path / "a")
    assert dict(next(o for o in back.graph.ops if o.name == "lif_none").neuron.values)["min_voltage"] is None
    a, b = art.simulator().run(0.1), back.simulator().run(0.1)
    assert all(np.array_equal(a[k], b[k]) for k in a)
