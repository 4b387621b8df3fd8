"""Cross-checks with snnTorch through NIR, both directions, on the LIF example (specs/examples/layers_lif.yaml).

Conventions bridged here, and why (docs/nir.md):

- snnTorch's NIR reader and writer fix dt = 1e-4 s, so nspec runs these graphs at dt = 1e-4.
- NIR spikes are Dirac deltas (nspec: height 1/dt for one step); snnTorch applies a weight to a spike of
  value 1. A weight on spikes therefore differs by the factor dt: a graph goes to snnTorch with its
  spike-fed weights divided by dt, and comes from it with them multiplied by dt (:func:`convention`).
- nspec's lif here has tau_ref 0 (NIR has no refractory period) and tau_rc 10 ms (snnTorch: beta 0.99).

Tolerances, as a fraction of the largest mean output:

- one hidden layer (analog input): 10%. snnTorch integrates with Euler and resets to zero at the step
  it crosses, so each firing period is a whole number of steps (at <= 500 Hz and dt = 0.1 ms a period
  is >= 20 steps: up to 5% of rate); nspec integrates exactly and interpolates the spike time. Add
  float32 in snnTorch and nspec's random initial voltages (at most one spike in 0.3 s).
- the full example (two LIF layers): a spike into the second layer moves its voltage by s W / tau
  (up to ~45 thresholds with these Glorot weights), so inhibition drives voltages far below zero.
  nspec's lif holds v >= 0 (as Nengo's), snnTorch does not: the outputs differ by 30-60%. The test
  attributes that difference: a numpy model of snnTorch's update matches snnTorch to 1e-3, and the
  same model with v held at 0 or above matches nspec within the one-layer tolerance.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

torch = pytest.importorskip("torch")
nir = pytest.importorskip("nir")
snn = pytest.importorskip("snntorch")
pytest.importorskip("nirtorch")

import yaml  # noqa: E402

import nspec  # noqa: E402
from nspec.cli import main  # noqa: E402
from nspec.interchange.nir_export import build_graph  # noqa: E402

DT = 1e-4  # snnTorch's NIR dt
STEPS = 3000
TOL_ONE_LAYER = 0.10


def lif_example(hidden: int | None = None):
    """The LIF example at snnTorch's dt, tau_rc 10 ms, tau_ref 0; ``hidden``: keep only that many layers."""
    data = yaml.safe_load(open("specs/examples/layers_lif.yaml"))
    data["dt"] = DT
    stack = data["layers"]["net"]
    stack["neuron"] = {"type": "lif", "tau_rc": 0.01, "tau_ref": 0.0}
    if hidden is not None:
        stack["stack"] = stack["stack"][:hidden] + stack["stack"][-1:]
    return nspec.loads(data, path="specs/examples/layers_lif.yaml")


def convention(graph, factor: float):
    """Multiply every weight that takes spikes (the node after a LIF) by ``factor``."""
    for a, b in graph.edges:
        if isinstance(graph.nodes[a], nir.LIF) and isinstance(graph.nodes[b], (nir.Linear, nir.Affine)):
            graph.nodes[b].weight = np.asarray(graph.nodes[b].weight) * factor
    return graph


def run_nspec(ls, x: np.ndarray, name: str = "u") -> np.ndarray:
    sim = nspec.compile(ls, "cpu").simulator()
    for _ in range(STEPS):
        sim.step({name: x})
    return np.asarray(sim.data["net"])


def run_snntorch(net, x: np.ndarray) -> np.ndarray:
    for m in net.modules():
        if hasattr(m, "reset_hidden"):
            m.reset_hidden()
    xt = torch.tensor(x, dtype=torch.float32)[None]
    with torch.no_grad():
        out = [net(xt) for _ in range(STEPS)]
    return np.array([(o[0] if isinstance(o, tuple) else o).numpy()[0] for o in out])


def to_snntorch(ls):
    from snntorch.import_nir import import_from_nir

    graph, _ = build_graph(ls)
    with contextlib.redirect_stdout(io.StringIO()):  # snnTorch prints its weight rescaling
        return import_from_nir(convention(graph, 1 / DT))


def euler_model(ls, x: np.ndarray, clamp: bool, start: bool = False) -> np.ndarray:
    """snnTorch's update in nspec's units: v <- v + dt/tau (s u - v), spike where v > 1, reset to 0;
    ``clamp``: v held at 0 or above (nspec's lif); ``start``: from nspec's initial voltages, else 0."""
    from nspec.ir.layers import LayerNeuron, initial_voltage
    from nspec.lower import lower

    graph = lower(ls)
    ops = [o for o in graph.ops if hasattr(o, "kernel")]
    tau = 0.01
    v = [initial_voltage(o) if start else np.zeros(o.size) for o in graph.ops if isinstance(o, LayerNeuron)]
    out = []
    for _ in range(STEPS):
        a = x
        for k, o in enumerate(ops[:-1]):
            v[k] = v[k] + DT / tau * (a @ o.kernel - v[k])  # scale 1: J = u
            spiked = v[k] > 1
            if clamp:
                v[k] = np.maximum(v[k], 0)
            v[k][spiked] = 0
            a = spiked / DT
        out.append(a @ ops[-1].kernel)
    return np.array(out)


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.mean(0) - b.mean(0)).max() / np.abs(a.mean(0)).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nspec_to_snntorch_one_hidden_layer(seed):
    ls = lif_example(hidden=1)
    x = np.random.default_rng(seed).uniform(0, 8, 6)
    ours, theirs = run_nspec(ls, x), run_snntorch(to_snntorch(ls), x)
    assert np.abs(ours.mean(0)).max() > 50  # it fires
    assert rel(ours, theirs) < TOL_ONE_LAYER


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nspec_to_snntorch_full_lif_example_difference_is_the_voltage_floor(seed):
    ls = lif_example()
    x = np.random.default_rng(seed).uniform(0, 8, 6)
    ours, theirs = run_nspec(ls, x), run_snntorch(to_snntorch(ls), x)
    free, floored = euler_model(ls, x, clamp=False), euler_model(ls, x, clamp=True, start=True)
    assert rel(theirs, free) < 1e-3  # the model is snnTorch's update
    assert rel(ours, floored) < TOL_ONE_LAYER  # with nspec's floor it is nspec's


def test_nspec_to_snntorch_full_lif_example_twin():
    """The default-run twin of the check above: one input, its model check on the first 1000 steps."""
    global STEPS
    ls = lif_example()
    x = np.random.default_rng(0).uniform(0, 8, 6)
    steps, STEPS = STEPS, 1000
    try:
        theirs, free = run_snntorch(to_snntorch(ls), x), euler_model(ls, x, clamp=False)
    finally:
        STEPS = steps
    assert rel(theirs, free) < 1e-3


def snntorch_net():
    torch.manual_seed(0)
    n = 20
    return torch.nn.Sequential(torch.nn.Linear(6, n),
                               snn.Leaky(beta=torch.full((n,), 0.99), threshold=torch.ones(n), init_hidden=True,
                                         reset_mechanism="zero"),
                               torch.nn.Linear(n, 3))


@pytest.mark.parametrize("seed", [0, 1])
def test_snntorch_to_nspec(tmp_path, seed):
    from snntorch.export_nir import export_to_nir

    net = snntorch_net()
    graph = convention(export_to_nir(net, torch.zeros(1, 6), ignore_dims=[0]), DT)
    nir.write(str(tmp_path / "snn.nir"), graph)
    assert main(["import", str(tmp_path / "snn.nir"), "-o", str(tmp_path / "snn.yaml"), "--dt", str(DT)]) == 0
    stack = nspec.load(tmp_path / "snn.yaml").spec.layers["net"]
    assert stack.neuron.type == "lif" and stack.scale_firing_rates == pytest.approx(100, rel=1e-5)
    assert stack.neuron.min_voltage is None  # NIR's LIF has no voltage floor
    x = np.random.default_rng(seed).uniform(0, 2, 6)
    ours = run_nspec(str(tmp_path / "snn.yaml"), x, "x")
    theirs = run_snntorch(net, x)
    assert ours.std(0).max() > 0.05  # spikes move the readout (beyond its bias)
    assert rel(ours, theirs) < TOL_ONE_LAYER, rel(ours, theirs)
