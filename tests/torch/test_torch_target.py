"""The torch target against the cpu target on every example spec, and its batch of independent copies.

Tolerances (float64): rate mode (every spiking neuron kind swapped for its rate kind, on the
same built graph for both targets) 1e-5 absolute on every probe, measured <= 2e-12; spiking
mode (the specs as written) 1e-6 absolute, measured <= 2e-14 (the same spikes on every example).
float32 torch against float64 cpu, rate mode: 1e-3 relative to each probe's range.
The compiled step (compile=True, slow tests) against cpu, float64: COMPILED_TOL absolute.
"""

import dataclasses
import os
import stat
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec import ir
from nspec.diagnostics import NSpecError
from nspec.ir import layers as L
from nspec.kinds.neurons import retyped
from nspec.targets.cpu.engine import Simulator as CpuSimulator

torch = pytest.importorskip("torch")
from nspec.targets.torch.engine import Simulator as TorchSimulator  # noqa: E402

pytestmark = pytest.mark.torch
torch.set_num_threads(1)

EXAMPLES = Path(__file__).resolve().parents[2] / "specs" / "examples"
SUPPORTED = ["channel", "functions", "pes", "neurons", "nodes", "arm_adapt", "rover_sketch", "layers", "layers_lif"]
UNSUPPORTED: dict[str, str] = {}  # every example compiles and runs on torch
COMPILED_TOL = 1e-8  # inductor computes expm1 as exp - 1 and may contract other operations
RATE = {"lif": "lif_rate", "spiking_relu": "relu", "loihi_lif": "lif_rate", "loihi_spiking_relu": "relu"}


def rate_graph(g: ir.Graph) -> ir.Graph:
    ops = []
    for o in g.ops:
        if isinstance(o, (ir.Ensemble, L.LayerNeuron)) and o.neuron.kind in RATE:
            o = dataclasses.replace(o, neuron=retyped(o.neuron, RATE[o.neuron.kind]))
        ops.append(o)
    return g.replace_ops(ops)


def host_inputs(g: ir.Graph, seed: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    return {o.name: rng.uniform(0, 1, o.size) * (0.3 if o.size < 100 else 1.0)
            for o in g.of_type(ir.Source) if o.source in ("host", "sensor")}


@pytest.fixture(scope="module")
def built():
    return {name: nspec.compile(EXAMPLES / f"{name}.yaml", "torch") for name in SUPPORTED}


def test_every_example_is_listed():
    assert sorted(SUPPORTED + list(UNSUPPORTED)) == sorted(p.stem for p in EXAMPLES.glob("*.yaml"))


@pytest.mark.parametrize("mode,tol", [("rate", 1e-10), ("spiking", 1e-10)])
@pytest.mark.parametrize("name", SUPPORTED)
def test_torch_matches_cpu(built, name, mode, tol):
    g = built[name].graph
    g = rate_graph(g) if mode == "rate" else g
    inputs = host_inputs(g)
    a = CpuSimulator(g).run(0.3, inputs=inputs)
    b = TorchSimulator(g, batch=2, dtype="float64").run(0.3, inputs=inputs)
    assert set(a) == set(b)
    for key in a:
        if key == "t":
            np.testing.assert_allclose(b[key], a[key])
            continue
        assert b[key].shape == (2,) + a[key].shape
        for copy in range(2):
            np.testing.assert_allclose(b[key][copy], a[key], rtol=0, atol=tol, err_msg=f"{name} {key}")


def test_float32_default_is_close(built):
    g = rate_graph(built["functions"].graph)
    a = CpuSimulator(g).run(0.3)
    b = TorchSimulator(g).run(0.3)
    for key in ("square", "product", "angle"):
        assert b[key].dtype == np.float64  # returned as float64 numpy, computed in float32
        span = np.ptp(a[key]) + 1e-12
        assert np.max(np.abs(b[key][0] - a[key])) / span < 1e-3


def test_copies_are_independent_and_learn_separately(built):
    """B = 3 copies with their own host inputs equal 3 separate cpu runs, PES included."""
    g = built["arm_adapt"].graph
    rng = np.random.default_rng(4)
    states, errors = rng.uniform(-0.5, 0.5, (3, 12)), rng.uniform(-1, 1, (3, 6))
    sim = TorchSimulator(g, batch=3, dtype="float64")
    outs = [sim.step({"state": states, "ctrl_error": errors})["u_adapt"] for _ in range(200)]
    assert outs[-1].shape == (3, 6)
    for k in range(3):
        cpu = CpuSimulator(g)
        ref = [cpu.step({"state": states[k], "ctrl_error": errors[k]})["u_adapt"] for _ in range(200)]
        np.testing.assert_allclose(np.array(outs)[:, k], np.array(ref), atol=1e-9)
    assert np.abs(outs[-1][0] - outs[-1][1]).max() > 1e-4  # different errors, different learning


def test_api_names_and_errors(built):
    sim = nspec.compile(EXAMPLES / "arm_adapt.yaml", "torch", options={"batch": 4}).simulator()
    assert isinstance(sim, TorchSimulator) and sim.batch == 4
    assert sim.input_names == ["state", "ctrl_error"] and sim.output_names == ["u_adapt"]
    with pytest.raises(KeyError, match="not a host input"):
        sim.step({"nope": 1.0})
    out = sim.step({"state": np.zeros(12)})  # (size,) is broadcast to every copy
    assert out["u_adapt"].shape == (4, 6)


# -- the planned step: its layouts and the form a compiled step takes --------------------------
MANY = "\n".join(["nspec: 1", "name: many", "dt: 0.001", "seed: 2", "inputs:", '  u: {function: "sin(6 * t)"}',
                  "ensembles:"] + [f"  e{k}: {{n_neurons: 12, dimensions: {1 + k % 2}}}" for k in range(90)]
                 + ["connections:"] + [f"  - {{from: u, to: \"e{k}[0]\", synapse: 0.005}}" for k in range(90)]
                 + [f"  - {{from: \"e{k}[0]\", to: \"e{k + 1}[0]\", synapse: 0.01}}" for k in range(89)]
                 + ["probes:", "  last: {of: e89, synapse: 0.01}", "  first: {of: e0, synapse: 0.01}",
                    "  v: {of: e5, kind: voltage}"])


def test_many_small_ensembles_take_the_gathered_encoding_and_match_cpu():
    """90 ensembles of 12 neurons in one group: encoders padded and gathered, not a block-diagonal matrix."""
    g = nspec.compile(nspec.loads(MANY, path="many.yaml"), "torch").graph
    sim = TorchSimulator(g, batch=2, dtype="float64")
    (group,) = sim.net.levels[0].groups
    assert group.gather is not None and group.n == 90 * 12
    a, b = CpuSimulator(g).run(0.2), sim.run(0.2)
    for key in ("last", "first", "v"):
        np.testing.assert_allclose(b[key][1], a[key], rtol=0, atol=1e-10, err_msg=key)


@pytest.mark.parametrize("name", ["channel", "nodes", "neurons", "layers", "pes"])
def test_the_compiled_form_of_the_step_matches_cpu(built, name):
    """The step as it is written for the compiler (thin maps as fused products), run eagerly."""
    g = built[name].graph
    inputs = host_inputs(g)
    sim = TorchSimulator(g, batch=2, dtype="float64")
    sim.net.fused = True
    a, b = CpuSimulator(g).run(0.3, inputs=inputs), sim.run(0.3, inputs=inputs)
    for key in set(a) - {"t"}:
        np.testing.assert_allclose(b[key][0], a[key], rtol=0, atol=1e-10, err_msg=f"{name} {key}")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["channel", "nodes", "layers", "pes"])
def test_compiled_step_matches_cpu(built, name, tmp_path, monkeypatch):
    """compile=True: AOTInductor packages (tens of seconds to build each), cached and loaded again."""
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "inductor"))
    monkeypatch.setenv("NSPEC_TORCH_CACHE_DIR", str(tmp_path / "nspec"))
    g = built[name].graph
    inputs = host_inputs(g)
    a = CpuSimulator(g).run(0.3, inputs=inputs)
    sim = TorchSimulator(g, batch=2, dtype="float64", compile=True)
    assert len(sim.net.compiled.loaders) == len(sim.net.segments)
    b = sim.run(0.3, inputs=inputs)
    for key in set(a) - {"t"}:
        np.testing.assert_allclose(b[key][1], a[key], rtol=0, atol=COMPILED_TOL, err_msg=f"{name} {key}")
    packages = sorted(tmp_path.glob("nspec/step-*.pt2"))
    assert len(packages) == len(sim.net.segments)
    again = TorchSimulator(g, batch=2, dtype="float64", compile=True)  # loaded, not built
    assert sorted(tmp_path.glob("nspec/step-*.pt2")) == packages
    c = again.run(0.3, inputs=inputs)
    for key in b:
        np.testing.assert_array_equal(c[key], b[key])


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX permissions")
def test_compiled_steps_are_kept_only_in_a_private_folder(tmp_path, monkeypatch):
    """A package is a shared library that loading runs: a folder others can write to, or a link, is
    refused (NS485), and a new one is made private."""
    from nspec.targets.torch.engine import _cache_dir

    fresh = tmp_path / "fresh"
    monkeypatch.setenv("NSPEC_TORCH_CACHE_DIR", str(fresh))
    assert _cache_dir() == fresh and stat.S_IMODE(fresh.stat().st_mode) & 0o077 == 0
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    link = tmp_path / "link"
    link.symlink_to(fresh)
    for bad in (shared, link):
        monkeypatch.setenv("NSPEC_TORCH_CACHE_DIR", str(bad))
        with pytest.raises(NSpecError) as e:
            _cache_dir()
        assert e.value.codes == ["NS485"]


def test_threads_option_holds_while_stepping_and_is_restored(built):
    g = built["channel"].graph
    before = torch.get_num_threads()
    seen = []
    sim = TorchSimulator(g, threads=1)
    real = sim.net.forward
    sim.net.forward = lambda: (seen.append(torch.get_num_threads()), real())[1]
    torch.set_num_threads(2)
    try:
        sim.run(0.005)
        sim.step()
        assert seen and set(seen) == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
