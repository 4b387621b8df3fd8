"""Nengo parity: seeded noise inputs (white_noise, band_limited), probe sample_every, sim.weights()."""

from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.diagnostics import NSpecError
from nspec.targets.simulator import UnknownConnection

EXAMPLES = Path(__file__).resolve().parents[1] / "specs" / "examples"

NOISE = """\
nspec: 1
name: noise
dt: 0.001
seed: 3
inputs:
  n: {white_noise: {dimensions: 2, std: 0.1}}
  b: {band_limited: {dimensions: 2, rms: 0.5, high: 10, period: 2}}
ensembles:
  a: {n_neurons: 20, dimensions: 2}
connections:
  - {from: n, to: a}
  - {from: b, to: a}
probes:
  n: {of: n}
  b: {of: b}
  a: {of: a, synapse: 0.01}
  a10: {of: a, synapse: 0.01, sample_every: 0.01}
"""
SAMPLE_LINE = 17  # the line of probe a10 (sample_every is on it)


def compiled(text: str, target: str = "cpu", **options):
    return nspec.compile(nspec.loads(text, path="spec.yaml"), target, options=options or None)


@pytest.fixture(scope="module")
def noise_cpu():
    return compiled(NOISE)


@pytest.fixture(scope="module")
def noise_run(noise_cpu):
    return noise_cpu.simulator().run(4.0)


# -- white noise ---------------------------------------------------------------------------
def test_white_noise_has_its_std_and_is_white(noise_run):
    x = noise_run["n"]
    assert x.shape == (4000, 2)
    assert np.allclose(x.std(axis=0), 0.1, rtol=0.05)
    assert np.all(np.abs(x.mean(axis=0)) < 0.1 * 4 / np.sqrt(4000))
    lag1 = [np.corrcoef(x[:-1, d], x[1:, d])[0, 1] for d in range(2)]
    assert np.all(np.abs(lag1) < 0.06)  # a new sample each step
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 0.06


def test_noise_is_repeatable_across_simulators_reset_and_step_blocks(noise_cpu, noise_run):
    sim = noise_cpu.simulator()
    for _ in range(7):
        sim.step()
    sim.run(4.0 - 0.007)
    assert np.array_equal(sim.data["n"], noise_run["n"]) and np.array_equal(sim.data["b"], noise_run["b"])
    sim.reset(seed=5)  # the seed redraws initial voltages, not the inputs
    assert np.array_equal(sim.run(1.0)["n"], noise_run["n"][:1000])


def test_noise_seed_comes_from_the_spec_seed_and_the_name(noise_run):
    renamed = compiled(NOISE.replace("n: {white", "m: {white").replace("{from: n,", "{from: m,")
                       .replace("n: {of: n}", "n: {of: m}")).simulator().run(1.0)
    assert np.array_equal(renamed["b"], noise_run["b"][:1000])  # b's seed ignores the other input's name
    assert not np.allclose(renamed["n"], noise_run["n"][:1000])
    reseeded = compiled(NOISE.replace("seed: 3", "seed: 4")).simulator().run(1.0)
    assert not np.allclose(reseeded["n"], noise_run["n"][:1000])
    fixed = compiled(NOISE.replace("std: 0.1}", "std: 0.1, seed: 9}")).simulator().run(0.1)
    fixed2 = compiled(NOISE.replace("std: 0.1}", "std: 0.1, seed: 9}").replace("seed: 3", "seed: 4")) \
        .simulator().run(0.1)
    assert np.array_equal(fixed["n"], fixed2["n"])


# -- band-limited ----------------------------------------------------------------------------
def test_band_limited_has_its_rms_band_and_period(noise_run):
    x = noise_run["b"]
    one = x[:2000]  # one period
    assert np.allclose(np.sqrt(np.mean(one ** 2, axis=0)), 0.5, rtol=0.05)
    assert np.allclose(np.sqrt(np.mean(x ** 2, axis=0)), 0.5, rtol=0.05)
    power = np.abs(np.fft.rfft(one, axis=0)) ** 2
    freqs = np.fft.rfftfreq(2000, d=0.001)
    total = power.sum(axis=0)
    assert np.all(power[freqs > 10].sum(axis=0) < 0.01 * total)  # nothing above high
    assert np.all(power[(freqs > 5) & (freqs <= 10)].sum(axis=0) > 0.2 * total)  # the whole band, not just low
    assert np.array_equal(x[2000:], one)  # it repeats every period


def test_band_limited_high_out_of_range_is_ns426():
    with pytest.raises(NSpecError) as e:
        nspec.loads(NOISE.replace("high: 10", "high: 600"), path="spec.yaml")
    d = e.value.diagnostics[0]
    assert e.value.codes == ["NS426"] and d.loc.line == 7 and d.path == "inputs.b.band_limited.high"
    with pytest.raises(NSpecError) as e:
        nspec.loads(NOISE.replace("high: 10", "high: 0.2"), path="spec.yaml")
    assert e.value.codes == ["NS426"]
    with pytest.raises(NSpecError) as e:  # one period is held in memory
        nspec.loads(NOISE.replace("period: 2", "period: 20000"), path="spec.yaml")
    assert e.value.codes == ["NS426"] and e.value.diagnostics[0].path == "inputs.b.band_limited.period"


# -- targets ------------------------------------------------------------------------------------
@pytest.mark.torch
def test_noise_and_sample_every_on_torch_equal_cpu(noise_run):
    pytest.importorskip("torch")
    out = compiled(NOISE, "torch", dtype="float64", batch=2).simulator().run(4.0)
    for name in ("n", "b"):
        assert out[name].shape == (2, 4000, 2)
        assert np.max(np.abs(out[name] - noise_run[name][None])) < 1e-12
    assert out["a10"].shape == (2, 400, 2) and np.array_equal(out["a10.t"], noise_run["a10.t"])
    assert np.max(np.abs(out["a10"] - out["a"][:, 9::10])) == 0


def test_noise_and_sample_every_on_loihi():
    art = compiled(NOISE, "loihi")
    sim = art.simulator()
    out = sim.run(0.5)
    cpu = compiled(NOISE).simulator().run(0.5)
    assert np.max(np.abs(out["n"] - cpu["n"])) < 1e-12 and np.max(np.abs(out["b"] - cpu["b"])) < 1e-12
    assert out["a10"].shape == (50, 2) and np.array_equal(out["a10"], out["a"][9::10])


# -- sample_every ---------------------------------------------------------------------------------
def test_sample_every_keeps_every_kth_row_in_run_and_data(noise_cpu, noise_run):
    assert noise_run["a10"].shape == (400, 2) and noise_run["a"].shape == (4000, 2)
    assert np.array_equal(noise_run["a10"], noise_run["a"][9::10])
    assert np.allclose(noise_run["a10.t"], noise_run["t"][9::10], rtol=0, atol=1e-12)
    sim = noise_cpu.simulator()
    for _ in range(15):  # step() rows, then runs: the data picks steps 10, 20, ... across them
        sim.step()
    sim.run(0.02)
    sim.run(0.013)
    d = sim.data
    assert len(d["t"]) == 48 and d["a10"].shape == (4, 2)
    assert np.allclose(d["a10.t"], [0.01, 0.02, 0.03, 0.04])
    assert np.array_equal(d["a10"], d["a"][9::10])
    sim.reset()
    assert sim.data["a10"].shape == (0, 2) and sim.data["a10.t"].shape == (0,)


@pytest.mark.parametrize("every, ok", [(0.0015, False), (0.0005, False), (0.002, True), (0.001, True)])
def test_sample_every_must_be_whole_steps_ns425(every, ok):
    text = NOISE.replace("sample_every: 0.01", f"sample_every: {every}")
    if ok:
        nspec.loads(text, path="spec.yaml")
        return
    with pytest.raises(NSpecError) as e:
        nspec.loads(text, path="spec.yaml")
    d = e.value.diagnostics[0]
    assert e.value.codes == ["NS425"] and d.loc.line == SAMPLE_LINE and d.path == "probes.a10.sample_every"


# -- weights ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pes_cpu():
    return nspec.compile(EXAMPLES / "pes.yaml")


def test_weights_after_pes_differ_from_built_and_reset_restores(pes_cpu):
    sim = pes_cpu.simulator()
    built = sim.weights("c1_pre_post")
    assert built.shape == (2, 200) and np.array_equal(built, sim.weights("pre->post"))
    sim.run(1.0)
    learned = sim.weights("c1_pre_post")
    assert np.abs(built).max() == 0 and np.abs(learned).max() > 1e-5  # function "[0, 0]": built at 0
    sim.reset()
    assert np.array_equal(sim.weights("c1_pre_post"), built)
    enc = sim.weights("c0_stim_pre")  # a connection from an input: its transform
    assert np.array_equal(enc, np.eye(2))


def test_weights_of_an_unknown_connection_list_the_names(pes_cpu):
    sim = pes_cpu.simulator()
    with pytest.raises(UnknownConnection) as e:
        sim.weights("pre->nowhere")
    assert e.value.codes == ["NS428"] and "c1_pre_post" in e.value.diagnostics[0].notes[0]
    with pytest.raises(KeyError):
        sim.weights("nope")


@pytest.mark.torch
def test_weights_on_torch_match_cpu_after_pes(pes_cpu):
    pytest.importorskip("torch")
    cpu = pes_cpu.simulator()
    cpu.run(0.3)
    sim = nspec.compile(EXAMPLES / "pes.yaml", "torch", options={"dtype": "float64", "batch": 2}).simulator()
    built = sim.weights("pre->post")
    sim.run(0.3)
    w = sim.weights("pre->post")
    assert w.shape == (2, 2, 200) and np.abs(w - built).max() > 1e-6
    assert np.max(np.abs(w - cpu.weights("pre->post")[None])) < 1e-9
    sim.reset()
    assert np.array_equal(sim.weights("pre->post"), built)


def test_weights_on_loihi_are_refused_ns427():
    sim = nspec.compile(EXAMPLES / "pes.yaml", "loihi").simulator()
    with pytest.raises(NSpecError) as e:
        sim.weights("pre->post")
    assert e.value.codes == ["NS427"] and e.value.diagnostics[0].loc.line is not None


LEARN = """\
nspec: 1
name: learn
dt: 0.001
seed: 2
inputs:
  stim: {function: "sin(2 * pi * t)"}
nodes:
  err: {dimensions: 1}
ensembles:
  pre: {n_neurons: 40, dimensions: 1}
  post: {n_neurons: 40, dimensions: 1}
connections:
  - {from: stim, to: pre}
  - {from: pre, to: post, function: "0", synapse: null, learning: {learning_rate: 1e-3, error: err}}
  - {from: post, to: err}
  - {from: stim, to: err, transform: -1}
probes:
  pin: {of: post, kind: input}
  spikes: {of: pre, kind: spikes}
"""


@pytest.mark.parametrize("target", ["cpu", pytest.param("torch", marks=pytest.mark.torch)])
def test_weights_are_what_the_engine_applies(target):
    if target == "torch":
        pytest.importorskip("torch")
    opts = {"dtype": "float64"} if target == "torch" else None
    sim = nspec.compile(nspec.loads(LEARN, path="spec.yaml"), target, options=opts).simulator()
    sim.run(0.2)
    worst, moved = 0.0, 0.0
    for _ in range(50):  # a step decodes pre's spikes with the weights as they were before it
        w = sim.weights("pre->post").reshape(-1, 40)[-1]
        sim.step()
        p = sim.probes()
        worst = max(worst, abs(float(np.ravel(p["pin"])[0]) - float(w @ np.ravel(p["spikes"]))))
        moved = max(moved, float(np.abs(sim.weights("pre->post").reshape(-1, 40)[-1] - w).max()))
    assert moved > 0 and worst < 1e-9


def test_nspec_run_saves_a_sampled_probe_with_its_times(tmp_path):
    from nspec.cli import main

    (tmp_path / "noise.yaml").write_text(NOISE)
    assert main(["run", str(tmp_path / "noise.yaml"), "--duration", "0.05", "-o", str(tmp_path / "out"),
                 "--no-plots"]) == 0
    d = np.load(tmp_path / "out" / "probes.npz")
    assert d["a"].shape == (50, 2) and d["a10"].shape == (5, 2) and np.allclose(d["a10.t"], d["t"][9::10])
    assert np.array_equal(d["a10"], d["a"][9::10])
