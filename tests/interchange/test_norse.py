"""Cross-checks with Norse 1.1 through NIR, both directions, with no hand edits (Norse's own ``to_nir`` and
``from_nir``; ``nspec import``, ``nspec export --for norse``). Norse steps its LIF with Euler at dt = 1 ms,
applies a weight to a spike of value 1 and writes dt * tau for tau; docs/nir.md has the dialect.

Norse 1.1 installs beside torch 2.13 without its dependencies (``pip install --no-deps norse==1.1.0``:
its metadata asks for torchvision, whose newest release wants a newer torch; Norse's NIR code does not
import torchvision). Outputs agree to 1e-4 (the same Euler step on both sides), spike counts within 5%.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
nir = pytest.importorskip("nir")
nt = pytest.importorskip("norse.torch")

import yaml  # noqa: E402

import nspec  # noqa: E402
from nspec.cli import main  # noqa: E402
from nspec.interchange.nir_export import build_graph  # noqa: E402

from .readers import record  # noqa: E402
from .test_snntorch import TOL_COUNT, count_error, rel  # noqa: E402

DT = 1e-3  # Norse's default
TOL_NORSE = 1e-4  # of the largest mean output: the same Euler step on both sides, measured <= 6e-6
STEPS = 3000


def run_norse(module, x: np.ndarray) -> np.ndarray:
    state, out = None, []
    with torch.no_grad():
        for _ in range(STEPS):
            o, state = module(torch.tensor(x, dtype=torch.float32)[None], state)
            out.append(o.numpy()[0])
    return np.array(out)


def run_nspec(ls, x: np.ndarray) -> np.ndarray:
    name, probe = next(iter(ls.spec.inputs)), next(iter(ls.spec.probes))
    sim = nspec.compile(ls, "cpu").simulator()
    for _ in range(STEPS):
        sim.step({name: x})
    return np.asarray(sim.data[probe])


def lif_example(identity_in=None):
    data = yaml.safe_load(open("specs/examples/layers_lif.yaml"))
    stack = data["layers"]["net"]
    stack["neuron"] = {"type": "lif", "tau_rc": 0.02, "tau_ref": 0.0}
    stack["stack"] = stack["stack"][:1] + stack["stack"][-1:]
    if identity_in is None:
        return nspec.loads(data, path="specs/examples/layers_lif.yaml")
    stack["stack"][-1] = {"type": "dense", "units": 20, "neuron": None}
    np.savez(identity_in / "w.npz", **{"layer0.kernel": np.random.default_rng(3).normal(0, 1, (6, 20)),
                                       "layer1.kernel": np.eye(20)})
    stack["weights"] = "w.npz"
    return nspec.loads(data, path=str(identity_in / "lif.yaml"))


@pytest.mark.parametrize("seed", [0, 1])
def test_nspec_to_norse(seed):
    ls = lif_example()
    graph, warnings = build_graph(ls, reader="norse")
    assert not [w for w in warnings if w.code == "NS465" and "host input" not in w.message]
    x = np.random.default_rng(seed).uniform(0, 8, 6)
    ours, theirs = run_nspec(ls, x), run_norse(nt.from_nir(graph), x)
    assert np.abs(ours.mean(0)).max() > 5
    err = rel(ours, theirs)
    record("norse", "to", "dense", err, None)
    assert err < TOL_NORSE, err


def test_nspec_to_norse_spike_counts(tmp_path):
    ls = lif_example(identity_in=tmp_path)
    x = np.random.default_rng(0).uniform(0, 4, 6)
    graph, _ = build_graph(ls, reader="norse")
    ours, theirs = run_nspec(ls, x).sum(0) * DT, run_norse(nt.from_nir(graph), x).sum(0) * DT
    assert ours.sum() > 200
    err = count_error(ours, theirs)
    record("norse", "to", "dense", None, err)
    assert err < TOL_COUNT, err


def test_norse_to_nspec(tmp_path):
    torch.manual_seed(0)
    n = 20
    p = nt.LIFBoxParameters(tau_mem_inv=torch.full((n,), 50.0), v_th=torch.ones(n), v_leak=torch.zeros(n),
                            v_reset=torch.zeros(n))
    net = nt.SequentialState(torch.nn.Linear(6, n), nt.LIFBoxCell(p), torch.nn.Linear(n, 3))
    with torch.no_grad():
        net[0].weight.mul_(20.0)
    nir.write(str(tmp_path / "norse.nir"), nt.to_nir(net, torch.zeros(1, 6)))
    assert main(["import", str(tmp_path / "norse.nir"), "-o", str(tmp_path / "n.yaml")]) == 0
    ls = nspec.load(tmp_path / "n.yaml")
    tau = ls.spec.layers["net"].neuron.tau_rc
    assert ls.spec.dt == DT and tau == pytest.approx(-DT / np.log(1 - DT / 0.02), rel=1e-6)  # Euler's decay
    x = np.random.default_rng(0).uniform(0, 1, 6)
    ours, theirs = run_nspec(ls, x), run_norse(net, x)
    assert ours.std(0).max() > 0.01
    err = rel(theirs, ours)
    record("norse", "from", "dense", err, None)
    assert err < TOL_NORSE, err
