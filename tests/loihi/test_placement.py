"""Placement on the loihi target: chip or host per object, on_host overrides, strict, the notes it prints."""

import sys
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.diagnostics import NSpecError, Severity
from nspec.passes import PassLog
from nspec.targets.loihi import chip as chips

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE.parent))
from helpers import channel  # noqa: E402


def compile_text(text: str, log: PassLog | None = None, **options):
    return nspec.compile(nspec.loads(text, path="spec.yaml"), "loihi", options=options or None, log=log)


def notes(text: str, **options) -> list[tuple[str, int]]:
    log = PassLog()
    compile_text(text, log=log, **options)
    return [(d.code, d.loc.line) for d in log.warnings if d.code.startswith("NS44")]


def test_everything_the_chip_runs_is_on_the_chip_without_a_note():
    art = compile_text(channel(0))
    assert chips.get(art.graph).partition.chip == ("a", "b") and notes(channel(0)) == []


def test_on_host_moves_an_ensemble_and_the_host_runs_it_as_the_cpu_does():
    """Ensemble a named in on_host runs on the host's cpu engine: its decoded probe equals the cpu target's."""
    text = channel(0) + "  a_out: {of: a, synapse: 0.01}\n"
    art = compile_text(text, on_host=("a",))
    split = chips.get(art.graph).partition
    assert split.chip == ("b",) and "a" in split.host and [m.forced for m in split.moved] == [True]
    assert notes(channel(0), on_host=("a",)) == [("NS440", 8)]
    loihi = art.simulator().run(0.3)["a_out"]
    cpu = nspec.compile(nspec.loads(text, path="spec.yaml"), "cpu").simulator().run(0.3)["a_out"]
    np.testing.assert_allclose(loihi, cpu, rtol=0, atol=1e-12)


def test_strict_allows_what_on_host_names():
    text = channel(0).replace("a: {n_neurons: 100, dimensions: 1}", "a: {n_neurons: 100, dimensions: 1, neuron: relu}")
    with pytest.raises(NSpecError) as e:
        compile_text(text, strict=True)
    assert [(d.code, d.loc.line) for d in e.value.diagnostics] == [("NS441", 8)]
    assert chips.get(compile_text(text, strict=True, on_host=("a",)).graph).partition.chip == ("b",)


def test_an_unknown_on_host_name_is_ns442_at_its_line():
    text = channel(0) + "targets:\n  loihi:\n    on_host: [a, bb]\n"
    with pytest.raises(NSpecError) as e:
        nspec.compile(nspec.loads(text, path="spec.yaml"), "loihi")
    d = e.value.diagnostics[0]
    assert (d.code, d.loc.line) == ("NS442", 17) and "did you mean 'b'" in d.message


def test_a_probed_input_current_puts_its_ensemble_on_the_host():
    text = channel(0) + "  a_in: {of: a, kind: input}\n"
    assert notes(text) == [("NS440", 8)]
    with pytest.raises(NSpecError) as e:
        compile_text(text, strict=True)
    assert e.value.codes == ["NS441"]


def test_moving_an_ensemble_moves_what_drives_its_neurons_from_the_chip():
    """b's input from a goes as full weights; with b on the host the chip cannot read currents out, so a follows."""
    text = channel(0).replace("- {from: a, to: b}", "- {from: a, to: b, solver: {weights: true}}")
    split = chips.get(compile_text(text, on_host=("b",)).graph).partition
    assert split.chip == () and {m.name: m.forced for m in split.moved} == {"b": True, "a": False}


def test_the_input_projection_of_host_inputs_runs_on_the_host_with_the_ensemble_on_chip():
    art = nspec.compile(ROOT / "specs" / "examples" / "arm_adapt.yaml", "loihi")
    chip = chips.get(art.graph)
    assert chip.partition.chip == ("adapt",) and chip.partition.projected == ("adapt",)
    (inp,) = chip.inputs
    assert inp.dims == 13 and inp.means is not None  # the 12-D input, projected to the 13-D sphere
    with pytest.raises(NSpecError) as e:
        nspec.compile(ROOT / "specs" / "examples" / "arm_adapt.yaml", "loihi", options={"strict": True})
    assert e.value.codes == ["NS441"]


def test_the_projected_ensemble_fires_as_on_the_cpu():
    """Same build, a constant 12-D input projected on the host: the chip's per-neuron rates over 0.4 s (after
    0.1 s) match the cpu's (mean within 15%, correlation over neurons > 0.95; few neurons fire: small caps)."""
    path = ROOT / "specs" / "examples" / "arm_adapt.yaml"
    state = "[0.5, 1.0, 2.0, -1.0, 0.3, 0.0, 0.5, -0.5, 1.0, 0.0, 0.2, -0.2]"
    text = path.read_text().replace("state: {host: 12}", f"state: {{value: {state}}}").replace(
        "ctrl_error: {host: 6}", "ctrl_error: {value: [0, 0, 0, 0, 0, 0]}") + (
        "  spikes: {of: adapt.neurons, kind: spikes}\n")
    ls = nspec.loads(text, path=str(path))
    rates = {}
    for t in ("cpu", "loihi"):
        data = nspec.compile(ls, t).simulator().run(0.5)
        rates[t] = np.asarray(data["spikes"]).reshape(500, -1)[100:].mean(axis=0)
    assert rates["cpu"].sum() > 0 and abs(rates["loihi"].mean() / rates["cpu"].mean() - 1) < 0.15
    assert np.corrcoef(rates["cpu"], rates["loihi"])[0, 1] > 0.95  # the same neurons active (measured 0.98)


def test_a_layer_stack_runs_on_the_chip_from_its_first_layer_and_naming_its_first_layer_keeps_it_on_the_host():
    """The whole stack runs on the chip, the camera values sent as on/off spikes (tests/loihi/test_layers.py);
    naming its first layer keeps that layer on the host with a note; naming the stack puts it all on the host."""
    log = PassLog()
    # on_host (): the spec names vision.layer0, as the paper places it; without it the chip takes the whole stack
    art = nspec.compile(ROOT / "specs" / "examples" / "rover_sketch.yaml", "loihi", log=log, options={"on_host": ()})
    assert not [d for d in log.warnings if d.code == "NS440"]
    assert "vision:layer0:neuron" in chips.get(art.graph).partition.layers
    log = PassLog()
    art = nspec.compile(ROOT / "specs" / "examples" / "rover_sketch.yaml", "loihi", log=log,
                        options={"on_host": ("vision.layer0",)})
    (d,) = [d for d in log.warnings if d.code == "NS440"]
    assert d.severity == Severity.NOTE and d.path == "layers.vision.stack[0]"
    assert chips.get(art.graph).partition.layers and "vision:layer0:neuron" not in chips.get(art.graph).partition.layers
    art = nspec.compile(ROOT / "specs" / "examples" / "rover_sketch.yaml", "loihi", options={"on_host": ("vision",)})
    (m,) = chips.get(art.graph).partition.moved
    assert m.forced and m.what == "layers" and not chips.get(art.graph).partition.layers


BIG = {"specs/rover/rover_full.yaml", "specs/rover/rover_nef.yaml", "specs/examples/functions.yaml"}  # 10-45 s


@pytest.mark.parametrize("spec", [pytest.param(s, marks=pytest.mark.slow) if s in BIG else s for s in sorted(
    p.relative_to(ROOT).as_posix() for d in ("examples", "arm", "rover") for p in (ROOT / "specs" / d).glob("*.yaml"))])
def test_every_example_and_robot_spec_compiles_for_loihi(spec):
    art = nspec.compile(ROOT / spec, "loihi")
    assert chips.get(art.graph).placement is not None


def test_the_report_shows_each_objects_place_and_cores(tmp_path):
    from nspec.targets.loihi import board

    art = compile_text(channel(0, n=900), on_host=("a",))
    rows = {p["object"]: p for p in board.resources(art.graph)["placement"]}
    assert rows["b"]["where"] == "chip" and rows["b"]["cores"] == ["0.0"]
    assert rows["a"]["where"] == "host" and rows["a"]["forced"]
    text = board.text_report(art.graph)
    assert "    b -> chip, core(s) 0.0" in text and "    a (ensemble) -> host (on_host)" in text
    assert "<h2>Placement</h2>" in board.html_report(art.graph)


MIXED = """
nspec: 1
name: mix
seed: 0
inputs:
  u: {function: "sin(2 * pi * t)"}
  w: {function: "0.5 * cos(2 * pi * 0.5 * t)"}
ensembles:
  a: {n_neurons: 200, dimensions: 1}
  b: {n_neurons: 200, dimensions: 2}
connections:
  - {from: u, to: a, synapse: 0.005}
  - {from: a, to: "b[0]", synapse: 0.005}
  - {from: w, to: "b[1]", synapse: SYN}
probes:
  b: {of: b, synapse: 0.01}
"""


@pytest.mark.parametrize("syn", ["0.005", "0.05"])
def test_a_relayed_synapse_costs_little_accuracy_and_some_lag(syn):
    """b's block filters with 5 ms; w's connection at 50 ms goes through relay compartments that filter with
    50 ms (then the block's 5 ms). Against the cpu over 0.2-2 s, best lag: RMSE < 0.036 on each dimension
    (measured 0.027-0.029 relayed or not, seeds 0-1; 25% over the worst), the relayed one lagging at most 12
    steps (measured 6-8)."""
    from helpers import delayed_rmse

    text = MIXED.replace("SYN", syn)
    art = compile_text(text, strict=True)
    assert chips.get(art.graph).partition.relayed == (() if syn == "0.005" else ("c2_w_b",))
    loihi = art.simulator().run(2.0)
    cpu = nspec.compile(nspec.loads(text, path="spec.yaml"), "cpu").simulator().run(2.0)
    mask = cpu["t"] > 0.2
    for k in (0, 1):
        rmse = [delayed_rmse(loihi["b"][:, k], cpu["b"][:, k], mask, lag) for lag in range(13)]
        assert min(rmse) < 0.036, (k, rmse)
