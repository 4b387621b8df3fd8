"""Cross-checks with snnTorch 1.0 through NIR, both directions, with no hand edits: snnTorch's own
``export_to_nir`` file goes through ``nspec import`` as it is, and ``nspec export --for snntorch`` goes
to snnTorch's own ``import_from_nir`` as it is. The importer bridges snnTorch's dialect (docs/nir.md:
dt from r = tau / dt, weights after spikes times dt, Euler time constants), the exporter writes it.

Agreement is measured on dense, conv and recurrent nets, at firing rates up to ~500 Hz (a period of >= 20
steps of 0.1 ms): the mean of each output over 0.3 s, as a fraction of the largest, and the spike count of
every neuron of the first spiking layer (read through an identity readout, so both tools give spike
trains). What remains is the spike times: nspec integrates each step exactly and places the spike inside
the step, snnTorch fires and resets to 0 at the end of the step that crosses. The results go to
``docs/nir_readers.json`` (:mod:`tests.interchange.readers`), from which docs/nir.md's reader table is made.

snnTorch nets here use ``reset_delay=False``, which is what snnTorch's importer builds from NIR;
snnTorch's default Leaky (``reset_delay=True``) also loses the step after each spike, which its NIR
export does not record.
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

from .readers import record  # noqa: E402

DT = 1e-4  # snnTorch's NIR dt
STEPS = 3000
TOL_OUTPUT = 0.05  # of the largest mean output; nspec -> snnTorch measured up to 2.2% (docs/nir.md's table)
TOL_FROM = 0.01  # the same, snnTorch -> nspec: measured up to 0.54%
TOL_COUNT = 0.05  # of a neuron's spike count (counted as 20 where it is fewer: 1 spike)
# the recurrent net's counts: 6.3% since imported LIF has no voltage floor (min_voltage null, as snnTorch's);
# with nspec's floor of 0 it was 2.7%, so the gap is in how the recurrent edge is bridged, not in the floor
TOL_COUNT_RECURRENT = 0.07


def leaky(shape, beta):
    return snn.Leaky(beta=torch.full(shape, beta), threshold=torch.ones(shape), init_hidden=True,
                     reset_mechanism="zero", reset_delay=False)


def snntorch_net(kind: str):
    """(net, input shape, input high, layers up to the first spiking layer's output)."""
    torch.manual_seed(0)
    if kind == "dense":
        net = torch.nn.Sequential(torch.nn.Linear(6, 20), leaky((20,), 0.99), torch.nn.Linear(20, 10),
                                  leaky((10,), 0.98), torch.nn.Linear(10, 3))
        return net, (6,), 0.2, 2
    if kind == "conv":
        net = torch.nn.Sequential(torch.nn.Conv2d(2, 4, 3), leaky((4, 6, 6), 0.99), torch.nn.Flatten(),
                                  torch.nn.Linear(144, 3))
        with torch.no_grad():  # rates of <= 500 Hz (PyTorch's initial weights drive these to 1.5 kHz)
            net[0].weight.mul_(0.1)
            net[0].bias.mul_(0.1)
        return net, (2, 8, 8), 1.0, 2
    if kind == "synaptic":  # snnTorch's Synaptic is NIR's CubaLIF: nspec's lowpass (tau_syn, gain w_in) into a lif
        net = torch.nn.Sequential(torch.nn.Linear(6, 20),
                                  snn.Synaptic(alpha=torch.full((20,), 0.9), beta=torch.full((20,), 0.99),
                                               threshold=torch.ones(20), init_hidden=True, reset_mechanism="zero",
                                               reset_delay=False),
                                  torch.nn.Linear(20, 3))
        with torch.no_grad():  # its synapse's gain is 1 / (1 - alpha) = 10: rates of <= 500 Hz
            net[0].weight.mul_(0.1)
            net[0].bias.mul_(0.1)
        return net, (6,), 0.2, 2
    net = torch.nn.Sequential(torch.nn.Linear(6, 20),
                              snn.RLeaky(beta=torch.full((20,), 0.99), threshold=torch.ones(20), linear_features=20,
                                         init_hidden=True, reset_mechanism="zero", reset_delay=False),
                              torch.nn.Linear(20, 3))
    return net, (6,), 0.5, 2


def run_snntorch(net, x: np.ndarray, hook=None):
    for m in net.modules():
        if hasattr(m, "reset_hidden"):
            m.reset_hidden()
    spikes = []
    handle = hook.register_forward_hook(lambda m, i, o: spikes.append(
        (o[0] if isinstance(o, tuple) else o).detach().numpy()[0].reshape(-1))) if hook is not None else None
    xt = torch.tensor(x, dtype=torch.float32)[None]
    with torch.no_grad():
        out = [net(xt) for _ in range(STEPS)]
    if handle is not None:
        handle.remove()
    y = np.array([(o[0] if isinstance(o, tuple) else o).numpy()[0] for o in out])
    return y, (np.array(spikes) if spikes else None)


def run_nspec(spec, x: np.ndarray) -> np.ndarray:
    ls = nspec.load(spec) if isinstance(spec, str) else spec
    name, probe = next(iter(ls.spec.inputs)), next(iter(ls.spec.probes))
    sim = nspec.compile(ls, "cpu").simulator()
    for _ in range(STEPS):
        sim.step({name: x})
    return np.asarray(sim.data[probe])


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.mean(0) - b.mean(0)).max() / np.abs(a.mean(0)).max())


def count_error(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of two neurons' spike counts, as a fraction of the count (of 20 where fewer)."""
    return float(np.max(np.abs(a - b) / np.maximum(np.maximum(a, b), 20.0)))


def import_snntorch(tmp_path, net, shape, name: str) -> str:
    from snntorch.export_nir import export_to_nir

    with contextlib.redirect_stdout(io.StringIO()):
        graph = export_to_nir(net, torch.zeros(1, *shape), ignore_dims=[0])
    nir.write(str(tmp_path / f"{name}.nir"), graph)
    assert main(["import", str(tmp_path / f"{name}.nir"), "-o", str(tmp_path / f"{name}.yaml")]) == 0
    return str(tmp_path / f"{name}.yaml")


def channels_last(x: np.ndarray) -> np.ndarray:
    return x.transpose(1, 2, 0) if x.ndim == 3 else x


@pytest.mark.parametrize("kind", ["dense", pytest.param("conv", marks=pytest.mark.slow), "recurrent", "synaptic"])
def test_snntorch_to_nspec(tmp_path, kind):
    """(conv is slow: ~1 min, nspec's conv at 0.1 ms steps for 0.3 s, twice.)"""
    net, shape, high, cut = snntorch_net(kind)
    x = np.random.default_rng(0).uniform(0, high, shape)
    spec = import_snntorch(tmp_path, net, shape, "net")
    assert nspec.load(spec).spec.dt == pytest.approx(DT, rel=1e-9)  # from r = tau / dt
    theirs, spikes = run_snntorch(net, x, hook=net[1])
    ours = run_nspec(spec, channels_last(x))
    assert ours.std(0).max() > 0.01  # spikes move the readout (beyond its bias)
    n = spikes.shape[1]
    probe = torch.nn.Sequential(*net[:cut], *([torch.nn.Flatten()] if kind == "conv" else []),
                                torch.nn.Linear(n, n, bias=False))
    with torch.no_grad():
        probe[-1].weight.copy_(torch.eye(n))
    counts = run_nspec(import_snntorch(tmp_path, probe, shape, "probe"), channels_last(x)).sum(0)
    assert spikes.sum() > 10 * n and spikes.mean() < 0.06  # it fires, at <= 600 Hz on average
    out_err, count_err = rel(theirs, ours), count_error(spikes.sum(0), counts)
    record("snntorch", "from", kind, out_err, count_err)
    assert out_err < TOL_FROM and count_err < (TOL_COUNT_RECURRENT if kind == "recurrent" else TOL_COUNT), \
        (out_err, count_err)


def lif_example(hidden: int | None = None, identity_in=None):
    """The LIF example at snnTorch's dt, tau_rc 10 ms, tau_ref 0; ``hidden``: keep only that many layers;
    ``identity_in``: a folder for a weights file whose readout is the identity (the spike trains of the
    last spiking layer, times 1 / (dt s))."""
    data = yaml.safe_load(open("specs/examples/layers_lif.yaml"))
    data["dt"] = DT
    stack = data["layers"]["net"]
    stack["neuron"] = {"type": "lif", "tau_rc": 0.01, "tau_ref": 0.0}
    if hidden is not None:
        stack["stack"] = stack["stack"][:hidden] + stack["stack"][-1:]
    if identity_in is None:
        return nspec.loads(data, path="specs/examples/layers_lif.yaml")
    n = stack["stack"][-2]["units"]
    stack["stack"][-1] = {"type": "dense", "units": n, "neuron": None}
    kernel = np.random.default_rng(3).normal(0, 0.5, (6, n))
    np.savez(identity_in / "w.npz", **{"layer0.kernel": kernel, "layer1.kernel": np.eye(n)})
    stack["weights"] = "w.npz"
    return nspec.loads(data, path=str(identity_in / "lif.yaml"))


def to_snntorch(ls):
    from snntorch.import_nir import import_from_nir

    graph, warnings = build_graph(ls, reader="snntorch")
    assert not [w for w in warnings if w.code == "NS465" and "host input" not in w.message]  # nothing cut
    with contextlib.redirect_stdout(io.StringIO()):  # snnTorch prints its weight rescaling
        return import_from_nir(graph)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nspec_to_snntorch_one_hidden_layer(seed):
    ls = lif_example(hidden=1)
    x = np.random.default_rng(seed).uniform(0, 4, 6)
    ours, (theirs, _) = run_nspec(ls, x), run_snntorch(to_snntorch(ls), x)
    assert np.abs(ours.mean(0)).max() > 20  # it fires
    out_err = rel(ours, theirs)
    record("snntorch", "to", f"dense, input {seed}", out_err, None)
    assert out_err < TOL_OUTPUT, out_err


def test_nspec_to_snntorch_spike_counts(tmp_path):
    ls = lif_example(hidden=1, identity_in=tmp_path)
    x = np.random.default_rng(0).uniform(0, 4, 6)
    ours, (theirs, _) = run_nspec(ls, x), run_snntorch(to_snntorch(ls), x)
    s = ls.spec.layers["net"].scale_firing_rates
    ours, theirs = ours.sum(0) * DT * s, theirs.sum(0) * DT * s  # spike counts per neuron
    assert ours.sum() > 200
    err = count_error(ours, theirs)
    record("snntorch", "to", "dense", None, err)
    assert err < TOL_COUNT, err


@pytest.mark.slow
def test_nspec_to_snntorch_conv():
    """A conv stack (same padding, pool, flatten, dense) at snnTorch's dt: snnTorch runs the IF as a LIF of
    tau 1e6 s and resets it to 0, as loihi_spiking_relu does. Slow: snnTorch's graph executor takes ~40 ms a
    step for it, and 3000 steps make nspec's random initial voltages (one spike at most) small."""
    data = yaml.safe_load(open("specs/examples/layers.yaml"))
    data["dt"] = DT
    stack = data["layers"]["net"]
    stack["neuron"], stack["scale_firing_rates"] = {"type": "loihi_spiking_relu"}, 400
    stack["stack"] = stack["stack"][:2] + [{"type": "flatten"}, stack["stack"][-1]]
    ls = nspec.loads(data, path="specs/examples/layers.yaml")
    x = np.random.default_rng(0).uniform(0, 1, (8, 8, 3))
    ours, (theirs, _) = run_nspec(ls, x), run_snntorch(to_snntorch(ls), x.transpose(2, 0, 1))
    assert np.abs(ours.mean(0)).max() > 0.1
    out_err = rel(ours, theirs)
    record("snntorch", "to", "conv", out_err, None)
    assert out_err < TOL_OUTPUT, out_err


def test_recurrent_nspec_to_snntorch(tmp_path):
    """snnTorch's RLeaky net through nspec (a spec of stacks, a summing node and a delayed connection) and
    ``export --for snntorch`` back: snnTorch's importer finds its LIF <-> weight pattern again and builds the
    recurrent subgraph it builds from its own RLeaky export. snnTorch 1.0 does not run that subgraph as the
    RLeaky it came from (its own export and import differ from the net by ~46%), so the check is that nspec's
    file reads in snnTorch as snnTorch's own file does."""
    from snntorch.export_nir import export_to_nir
    from snntorch.import_nir import import_from_nir

    net, shape, high, _ = snntorch_net("recurrent")
    spec = import_snntorch(tmp_path, net, shape, "net")
    ls = nspec.load(spec)
    assert ls.spec.connections and ls.spec.nodes  # recurrence: a node and connections
    back = to_snntorch(ls)
    assert [type(m).__name__ for m in back.modules()].count("GraphModule") == 2  # the recurrent subgraph
    with contextlib.redirect_stdout(io.StringIO()):
        own = import_from_nir(export_to_nir(net, torch.zeros(1, *shape), ignore_dims=[0]))
    x = np.random.default_rng(0).uniform(0, high, shape)
    global STEPS
    steps, STEPS = STEPS, 1000
    try:
        (original, _), (theirs, _), (ours_back, _) = (run_snntorch(m, x) for m in (net, own, back))
    finally:
        STEPS = steps
    assert rel(original, theirs) > 0.2  # snnTorch 1.0's reading of its own RLeaky (when fixed: compare with nspec)
    assert rel(theirs, ours_back) < TOL_OUTPUT, rel(theirs, ours_back)
