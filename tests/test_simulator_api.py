"""The simulator API every target shares: sim.data over runs and steps, trange, reset(seed), closing,
host inputs in their declared shape, and the CLI's warning about host inputs it cannot give."""

import sys
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.cli import main
from nspec.targets.simulator import HostInputError, SimulatorClosed

sys.path.insert(0, str(Path(__file__).resolve().parent))
from helpers import PES  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "specs" / "examples"

SHAPES = """\
nspec: 1
name: shapes
dt: 0.001
seed: 0
inputs:
  img: {host: [2, 3, 2]}
  k: {host: 1}
ensembles:
  a: {n_neurons: 60, dimensions: 12}
  b: {n_neurons: 30, dimensions: 1}
connections:
  - {from: img, to: a, transform: 0.5}
  - {from: k, to: b}
probes:
  a: {of: a, synapse: 0.01}
  b: {of: b, synapse: 0.01}
"""
IMG_LINE = 6  # the line of `img:` in SHAPES


def compiled(text: str, target: str = "cpu", **options):
    return nspec.compile(nspec.loads(text, path="spec.yaml"), target, options=options or None)


@pytest.fixture(scope="module")
def pes_cpu():
    return nspec.compile(EXAMPLES / "pes.yaml")


@pytest.fixture(scope="module")
def shapes_cpu():
    return compiled(SHAPES)


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# -- data and trange ----------------------------------------------------------------------
def test_data_accumulates_runs_and_run_returns_its_own_chunk(pes_cpu):
    sim = pes_cpu.simulator()
    a, b = sim.run(0.2), sim.run(0.1)
    assert a["error"].shape == (200, 2) and b["error"].shape == (100, 2)  # run() as before: its own chunk
    assert set(sim.data) == {"post", "error", "t"}
    assert sim.data["error"].shape == (300, 2)
    np.testing.assert_array_equal(sim.data["error"], np.concatenate([a["error"], b["error"]]))
    np.testing.assert_allclose(sim.trange(), np.arange(1, 301) * 0.001, rtol=0, atol=1e-15)
    assert sim.trange()[-1] == pytest.approx(sim.time)
    one = pes_cpu.simulator().run(0.3)  # two runs are one run
    np.testing.assert_array_equal(sim.data["post"], one["post"])


def test_step_records_into_data_in_order_with_runs(pes_cpu):
    sim = pes_cpu.simulator()
    assert sim.data["post"].shape == (0, 2) and sim.trange().shape == (0,)
    sim.run(0.05)
    for _ in range(1500):  # more than one block of step records
        sim.step()
    sim.run(0.05)
    assert len(sim.trange()) == 1600 and sim.data["post"].shape == (1600, 2)
    np.testing.assert_allclose(np.diff(sim.trange()), 0.001, rtol=1e-9)
    np.testing.assert_array_equal(sim.data["post"], pes_cpu.simulator().run(1.6)["post"])
    np.testing.assert_array_equal(sim.probes()["post"], sim.data["post"][-1])


def test_probes_after_steps_are_the_last_recorded_row(pes_cpu):
    sim = pes_cpu.simulator()
    assert np.array_equal(sim.probes()["post"], np.zeros(2))
    for _ in range(7):
        sim.step()
    np.testing.assert_array_equal(sim.probes()["post"], sim.data["post"][6])


# -- reset --------------------------------------------------------------------------------
def test_reset_repeats_the_first_run_bit_for_bit_and_restores_learned_decoders(pes_cpu):
    sim = pes_cpu.simulator()
    built = {k: D.copy() for k, (D, _) in sim.plan.learned_D.items()}
    first = sim.run(0.2)
    assert any(not np.array_equal(D, built[k]) for k, (D, _) in sim.plan.learned_D.items())  # PES moved them
    sim.reset()
    assert sim.time == 0 and len(sim.trange()) == 0
    assert all(np.array_equal(D, built[k]) for k, (D, _) in sim.plan.learned_D.items())
    assert same(sim.run(0.2), first)
    for _ in range(30):
        sim.step()
    sim.reset()
    assert same(sim.run(0.2), first)


def test_reset_with_a_seed_redraws_the_initial_voltages(pes_cpu):
    sim = pes_cpu.simulator()
    first = sim.run(0.2)
    sim.reset(seed=5)
    seeded = sim.run(0.2)
    assert not np.array_equal(seeded["post"], first["post"])
    sim.reset(seed=5)
    assert same(sim.run(0.2), seeded)
    sim.reset()  # back to the built seed's state
    assert same(sim.run(0.2), first)
    with pytest.raises(ValueError, match="seed"):
        sim.reset(seed=-1)


def test_reset_restores_layer_neurons():
    art = nspec.compile(EXAMPLES / "neurons.yaml")
    sim = art.simulator()
    first = sim.run(0.1)
    sim.reset()
    assert same(sim.run(0.1), first)


# -- closing ------------------------------------------------------------------------------
def test_with_closes_and_a_closed_simulator_says_so(pes_cpu):
    with pes_cpu.simulator() as sim:
        sim.run(0.01)
        assert not sim.closed
    assert sim.closed
    for use in (lambda: sim.run(0.01), sim.step, sim.reset, lambda: sim.data, sim.probes, sim.trange):
        with pytest.raises(SimulatorClosed, match="closed"):
            use()
    sim.close()  # closing twice is fine


# -- host inputs --------------------------------------------------------------------------
def test_host_inputs_take_the_declared_shape_or_flat(shapes_cpu):
    img = np.linspace(-0.8, 0.8, 12).reshape(2, 3, 2)
    a, b, c = shapes_cpu.simulator(), shapes_cpu.simulator(), shapes_cpu.simulator()
    for _ in range(20):
        a.step({"img": img, "k": 0.5})  # declared shape; a scalar for a size-1 input
        b.step({"img": img.ravel(), "k": np.array([0.5])})  # flat
        c.step({"img": img.tolist(), "k": [0.5]})  # lists
    assert same(a.data, b.data) and same(a.data, c.data)
    assert a.data["a"].shape == (20, 12)
    d = shapes_cpu.simulator()
    assert same(d.run(0.02, inputs={"img": img, "k": 0.5}), a.data)


@pytest.mark.parametrize("value", [np.zeros((3, 2, 2)), np.zeros(11), np.zeros((12, 1)), 0.5, "abc"])
def test_other_shapes_are_ns410_at_the_input(shapes_cpu, value):
    sim = shapes_cpu.simulator()
    with pytest.raises(HostInputError) as e:
        sim.step({"img": value})
    d = e.value.diagnostics[0]
    assert e.value.codes == ["NS410"] and d.loc.line == IMG_LINE and d.path == "inputs.img"
    assert "'img'" in d.message and "(2, 3, 2)" in d.notes[0] and "(12,)" in d.notes[0]
    if isinstance(value, np.ndarray):
        assert str(value.shape).replace(" ", "") in d.message.replace(" ", "")
    with pytest.raises(HostInputError):
        sim.run(0.01, inputs={"img": value})
    assert isinstance(e.value, ValueError) and isinstance(e.value, nspec.NSpecError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_host_values_are_ns411(shapes_cpu, bad):
    sim = shapes_cpu.simulator()
    img = np.zeros(12)
    img[4] = bad
    for feed in ({"img": img}, {"k": 0.1, "img": img.reshape(2, 3, 2)}):
        with pytest.raises(HostInputError) as e:
            sim.step(feed)
        assert e.value.codes == ["NS411"] and "'img'" in e.value.diagnostics[0].message
    sim.step({"img": np.full(12, 1e200), "k": 0.0})  # large but finite: accepted


def test_unknown_input_is_a_key_error(shapes_cpu):
    with pytest.raises(KeyError, match="not a host input.*img, k"):
        shapes_cpu.simulator().step({"nope": 1.0})


def test_cli_run_warns_once_that_host_inputs_stay_at_zero(tmp_path, capsys):
    spec = tmp_path / "shapes.yaml"
    spec.write_text(SHAPES)
    assert main(["run", str(spec), "--duration", "0.01", "-o", str(tmp_path / "o"), "--no-plots", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: host input(s) img, k stay at 0") == 1
    assert main(["run", str(EXAMPLES / "pes.yaml"), "--duration", "0.01", "-o", str(tmp_path / "p"),
                 "--no-plots", "--quiet"]) == 0
    assert "host input" not in capsys.readouterr().err


# -- loihi --------------------------------------------------------------------------------
def test_loihi_reset_is_integer_exact_and_restores_learned_weights():
    art = compiled(PES, "loihi")
    sim = art.simulator()
    built = {k: t["w"].copy() for k, t in sim.learned_tables.items()}
    first = sim.run(0.2)
    assert any(not np.array_equal(t["w"], built[k]) for k, t in sim.learned_tables.items())
    sim.run(0.05)
    assert sim.data["post"].shape == (250, 2) and len(sim.trange()) == 250
    sim.reset()
    assert all(np.array_equal(t["w"], built[k]) for k, t in sim.learned_tables.items())
    assert same(sim.run(0.2), first)
    sim.reset()
    for _ in range(200):
        sim.step()
    assert same(dict(sim.data), first)
    with sim:
        pass
    with pytest.raises(SimulatorClosed):
        sim.step()


def test_loihi_host_inputs_are_checked():
    text = SHAPES.replace("a: {of: a, synapse: 0.01}", "a: {of: a, synapse: 0.01}\n  bs: {of: b, kind: spikes}")
    sim = compiled(text, "loihi").simulator()
    img = np.linspace(-0.5, 0.5, 12)
    sim.step({"img": img.reshape(2, 3, 2), "k": 0.2})
    with pytest.raises(HostInputError) as e:
        sim.step({"img": img.reshape(3, 4)})
    assert e.value.codes == ["NS410"] and e.value.diagnostics[0].loc.line == IMG_LINE
    assert sim.data["bs"].shape == (1, 30)


# -- torch --------------------------------------------------------------------------------
@pytest.mark.torch
def test_torch_data_reset_inputs_and_close():
    torch = pytest.importorskip("torch")
    art = compiled(SHAPES, "torch", batch=2, dtype="float64")
    sim = art.simulator()
    img = np.stack([np.linspace(-0.8, 0.8, 12), np.linspace(0.8, -0.8, 12)])
    first = sim.run(0.1, inputs={"img": img.reshape(2, 2, 3, 2), "k": 0.3})  # (B, *declared)
    for _ in range(20):
        sim.step({"img": img})  # (B, size)
    assert sim.data["a"].shape == (2, 120, 12) and len(sim.trange()) == 120
    np.testing.assert_array_equal(sim.data["a"][:, :100], first["a"])
    sim.reset()
    assert len(sim.trange()) == 0
    again = sim.run(0.1, inputs={"img": img, "k": [0.3]})
    assert same(again, first)
    with pytest.raises(HostInputError) as e:
        sim.step({"img": np.zeros((3, 12))})
    assert e.value.codes == ["NS410"] and "(2, 2, 3, 2)" in e.value.diagnostics[0].notes[0]
    sim.reset()
    tensors = {"img": torch.as_tensor(img.reshape(2, 2, 3, 2)), "k": torch.tensor([0.3])}
    assert same(sim.run(0.1, inputs=tensors), first)  # tensors too, in the same shapes
    sim.reset(seed=4)
    seeded = sim.run(0.1, inputs={"img": img, "k": 0.3})
    assert not np.array_equal(seeded["a"], first["a"])
    with sim:
        pass
    assert sim.net is None
    with pytest.raises(SimulatorClosed):
        sim.run(0.01)


@pytest.mark.torch
def test_torch_reset_with_pes_restores_decoders_and_agrees_with_cpu_seed():
    pytest.importorskip("torch")
    art = nspec.compile(EXAMPLES / "pes.yaml", "torch", options={"dtype": "float64"})
    sim = art.simulator()
    D0 = {k: v.clone() for k, v in sim.net.D.items()}
    first = sim.run(0.2)
    sim.reset()
    assert all(bool((sim.net.D[k] == D0[k]).all()) for k in D0)
    assert same(sim.run(0.2), first)
    cpu = nspec.compile(EXAMPLES / "pes.yaml").simulator()
    cpu.reset(seed=9)
    sim.reset(seed=9)  # both targets draw the same voltages from a reset seed
    np.testing.assert_allclose(sim.run(0.2)["post"][0], cpu.run(0.2)["post"], atol=1e-9)
