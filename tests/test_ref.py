"""The ``ref`` target, and cpu, torch and the loihi host side tested against it.

Tolerances (float64, 300 steps, each probe relative to max(1, its largest |value|)):
- cpu vs ref, rate mode (every spiking kind swapped for its rate kind): 1e-9;
  spiking (the specs as written): the same spikes (spike probes equal exactly)
  and 1e-9 on every probe. Measured: 3e-15 (rate), 3e-13 (spiking, lif voltages):
  the engines differ only in the order of float operations (cpu's fastmath sums,
  its lif clock kept as an exponential), never by a spike in these runs.
- torch (float64, batch 1) vs ref: the same tolerances (measured 5e-15, 2e-14).
- the loihi host side (the cpu engine on the host graph) vs ref on the same feed
  of chip readouts, step by step: 1e-9 on every host output and probe.
cpu's declared deviations (nspec/targets/cpu/__init__.py) are tested at the end.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec import ir
from nspec.diagnostics import NSpecError
from nspec.ir import layers as L
from nspec.ir.core import OP_TYPES
from nspec.kinds.neurons import NEURONS, retyped
from nspec.targets import ref
from nspec.targets.cpu import kernels as K
from nspec.targets.cpu.engine import Simulator as CpuSimulator
from nspec.targets.ref.engine import Simulator as RefSimulator

EXAMPLES = Path(__file__).resolve().parents[1] / "specs" / "examples"
STEPS = 300
TOL = 1e-9
RATE = {"lif": "lif_rate", "spiking_relu": "relu", "loihi_lif": "lif_rate", "loihi_spiking_relu": "relu",
        "adaptive_lif": "adaptive_lif_rate"}

# Recurrent oscillator, noise, host inputs, a function source, a sum node and full weights.
DYNAMICS = """
nspec: 1
name: dynamics
dt: 0.001
seed: 5
params: {w: 6.0}
inputs:
  kick: {function: "[1 if t < 0.05 else 0, 0]"}
  wn: {white_noise: {dimensions: 1, std: 0.3}}
  bl: {band_limited: {dimensions: 1, rms: 0.4, high: 8, period: 1}}
  h: {host: 2}
nodes:
  total: {type: sum, dimensions: 2}
ensembles:
  osc: {n_neurons: 120, dimensions: 2}
  noisy: {n_neurons: 60, dimensions: 2, neuron: spiking_relu}
  full: {n_neurons: 50, dimensions: 2}
  adapt: {n_neurons: 40, dimensions: 2, neuron: {type: adaptive_lif, tau_n: 0.1, inc_n: 0.05}}
  adapt_r: {n_neurons: 40, dimensions: 2, neuron: {type: adaptive_lif_rate, tau_n: 0.1, inc_n: 0.05}}
connections:
  - {from: kick, to: osc}
  - {from: osc, to: osc, transform: [[1, -0.6], [0.6, 1]], synapse: 0.1}
  - {from: wn, to: "noisy[0]"}
  - {from: bl, to: "noisy[1]"}
  - {from: h, to: noisy, synapse: null}
  - {from: noisy, to: full, solver: {weights: true}}
  - {from: h, to: total, synapse: null}
  - {from: osc, to: adapt, synapse: {alpha: 0.01}}
  - {from: osc, to: adapt_r, synapse: {lti: {num: [1], den: [0.0001, 0.02, 1]}}}
probes:
  adapt: {of: adapt, synapse: 0.01}
  adapt_r: {of: adapt_r, synapse: 0.01}
  osc: {of: osc, synapse: 0.01}
  full: {of: full, synapse: 0.01}
  spikes: {of: noisy, kind: spikes}
  total: {of: total}
"""

# A layer stack (conv, pool, conv, flatten, dense) from a host image into an ensemble.
LAYERS = """
nspec: 1
name: stack
dt: 0.001
seed: 3
inputs:
  img: {host: [7, 9, 2]}
layers:
  net:
    input: img
    neuron: relu
    scale_firing_rates: 50
    stack:
      - {type: conv2d, filters: 4, kernel: 3, strides: 2, padding: same}
      - {type: avg_pool2d, pool: 2, strides: 1}
      - {type: conv2d, filters: 3, kernel: [2, 1], bias: false, neuron: spiking_relu}
      - {type: flatten}
      - {type: dense, units: 5, neuron: lif}
      - {type: dense, units: 2, neuron: null}
ensembles:
  e: {n_neurons: 40, dimensions: 2}
outputs:
  y: {dimensions: 2}
connections:
  - {from: net, to: e}
  - {from: e, to: y}
probes:
  net: {of: net}
  e: {of: e, synapse: 0.02}
  h0: {of: net.layer0}                                # hidden layers: a rate layer's output,
  h1: {of: "net.layer1[0:6]", synapse: 0.01}          # a pool's (no neuron), filtered,
  h2in: {of: net.layer2, kind: input}                 # a layer's weighted sum before its neuron,
  h2: {of: net.layer2, kind: spikes, synapse: 0.005}  # a spiking layer's spikes (Hz)
  h4: {of: net.layer4}
"""

# A conv1d stack over a host sequence (length 12, 2 channels).
SEQUENCE = """
nspec: 1
name: sequence
dt: 0.001
seed: 4
inputs:
  seq: {host: [12, 2]}
layers:
  net:
    input: seq
    neuron: relu
    stack:
      - {type: conv1d, filters: 3, kernel: 3, strides: 2, padding: same}
      - {type: flatten}
      - {type: dense, units: 2, neuron: null}
outputs:
  y: {dimensions: 2}
connections:
  - {from: net, to: y, synapse: null}
probes:
  net: {of: net}
"""

SPECS = {**{p.stem: p for p in sorted(EXAMPLES.glob("*.yaml"))}, "dynamics": DYNAMICS, "stack": LAYERS,
         "sequence": SEQUENCE}


def compiled(spec, target: str = "ref", **options):
    if isinstance(spec, str):
        spec = nspec.loads(spec, path="spec.yaml")
    return nspec.compile(spec, target, options=options or None)


@pytest.fixture(scope="module")
def graphs():
    return {name: compiled(spec).graph for name, spec in SPECS.items()}


def rate_graph(g: ir.Graph) -> ir.Graph:
    ops = [dataclasses.replace(o, neuron=retyped(o.neuron, RATE[o.neuron.kind]))
           if isinstance(o, (ir.Ensemble, L.LayerNeuron)) and o.neuron.kind in RATE else o for o in g.ops]
    return g.replace_ops(ops)


def host_inputs(g: ir.Graph) -> dict:
    rng = np.random.default_rng(1)
    return {o.name: rng.uniform(0, 1, o.size) * (0.3 if o.size < 100 else 1.0)
            for o in g.of_type(ir.Source) if o.source in ("host", "sensor")}


def run(sim, g: ir.Graph, steps: int = STEPS) -> dict:
    return sim.run(steps * g.dt, inputs=host_inputs(g) or None)


def assert_close(got: dict, want: dict, g: ir.Graph) -> None:
    """Every probe within TOL of its scale; probes of spiking neurons' spikes equal."""
    spiking = {o.name for o in g.of_type(ir.Ensemble) if o.neuron.spiking}
    spikes = {p.name.removeprefix("probe:") for p in g.of_type(ir.Probe)
              if p.what == "spikes" and p.target.removesuffix(".act") in spiking}
    for name, w in want.items():
        scale = max(1.0, float(np.max(np.abs(w)))) if w.size else 1.0
        assert np.max(np.abs(got[name] - w), initial=0.0) <= TOL * scale, name
        if name in spikes:
            assert np.array_equal(got[name], w), name


def test_ref_is_a_target():
    assert "ref" in nspec.targets.TARGETS
    assert nspec.targets.get("ref") is ref


def test_every_op_class_and_neuron_kind_has_a_ref_step():
    caps = ref.CAPABILITIES
    assert set(OP_TYPES) <= caps.ops.supported() | set(caps.ops.refusals)
    assert set(NEURONS) == caps.neurons.supported() == caps.layer_neurons.supported()


def test_the_specs_cover_every_op_class_and_neuron_kind(graphs):
    ops = {type(o).__name__ for g in graphs.values() for o in g.ops}
    kinds = {o.neuron.kind for g in graphs.values() for o in g.ops if isinstance(o, (ir.Ensemble, L.LayerNeuron))}
    assert ops == set(OP_TYPES)
    assert kinds == set(NEURONS)


@pytest.mark.parametrize("mode", ["rate", "spiking"])
@pytest.mark.parametrize("name", list(SPECS))
def test_cpu_matches_ref(graphs, name, mode):
    g = rate_graph(graphs[name]) if mode == "rate" else graphs[name]
    assert_close(run(CpuSimulator(g), g), run(RefSimulator(g), g), g)


@pytest.mark.torch
@pytest.mark.parametrize("mode", ["rate", "spiking"])
@pytest.mark.parametrize("name", list(SPECS))
def test_torch_matches_ref(graphs, name, mode):
    torch = pytest.importorskip("torch")
    from nspec.targets.torch.engine import Simulator as TorchSimulator

    torch.set_num_threads(1)

    g = rate_graph(graphs[name]) if mode == "rate" else graphs[name]
    got = {k: v[0] if k != "t" else v for k, v in run(TorchSimulator(g, dtype="float64"), g).items()}
    assert_close(got, run(RefSimulator(g), g), g)


def test_step_with_changing_host_inputs_matches_cpu(graphs):
    g = graphs["stack"]
    cpu, r = CpuSimulator(g), RefSimulator(g)
    rng = np.random.default_rng(4)
    for _ in range(50):
        img = rng.uniform(0, 1, (7, 9, 2))
        a, b = cpu.step({"img": img}), r.step({"img": img})
        assert np.allclose(a["y"], b["y"], rtol=0, atol=TOL)
    assert_close(cpu.data, r.data, g)
    assert set(r.layer_rates()) == set(cpu.layer_rates())
    assert np.allclose(list(r.layer_rates().values()), list(cpu.layer_rates().values()), rtol=1e-12)


def test_reset_with_a_seed_redraws_voltages_as_cpu(graphs):
    g = graphs["dynamics"]
    cpu, r = CpuSimulator(g), RefSimulator(g)
    first = run(r, g)
    for sim in (cpu, r):
        sim.reset(seed=9)
    again = run(r, g)
    assert not np.array_equal(first["spikes"], again["spikes"])
    assert_close(run(cpu, g), again, g)
    r.reset()
    assert_close(run(r, g), first, g)


def test_weights_after_pes_match_cpu(graphs):
    g = graphs["pes"]
    cpu, r = CpuSimulator(g), RefSimulator(g)
    run(cpu, g), run(r, g)
    c = next(c for c in g.of_type(ir.Connection) if c.learned)
    learned = r.weights(c.name)
    assert np.abs(learned - np.asarray(c.decoders)).max() > 0
    assert np.allclose(learned, cpu.weights(c.name), rtol=0, atol=1e-12)
    r.reset()
    assert np.array_equal(r.weights(c.name), np.asarray(c.decoders))


def test_sample_every_and_the_api(graphs):
    text = DYNAMICS.replace("total: {of: total}", "total: {of: total, sample_every: 0.01}")
    art = compiled(text)
    with art.simulator() as sim:
        out = sim.run(0.1, inputs={"h": [0.1, 0.2]})
        assert out["total"].shape == (10, 1) and np.allclose(out["total.t"], np.arange(1, 11) * 0.01)
        assert np.allclose(out["total"], 0.3)
        assert sim.trange().shape == (100,)
    assert sim.closed


def test_float32_is_refused():
    with pytest.raises(NSpecError) as e:
        compiled(SPECS["channel"], dtype="float32")
    assert [d.code for d in e.value.diagnostics] == ["NS431"]  # the ref target's options: float64 only


@pytest.mark.parametrize("value,code", [(np.zeros(5), "NS410"), (np.full(126, np.nan), "NS411")])
def test_a_bad_host_input_is_a_diagnostic(graphs, value, code):
    sim = RefSimulator(graphs["stack"])
    with pytest.raises(NSpecError) as e:
        sim.step({"img": value})
    assert e.value.diagnostics[0].code == code


# -- the loihi host side -------------------------------------------------------------------
# A node function and a layer stack on the host feed the chip; the chip's readout feeds a host node.
LOIHI = """
nspec: 1
name: hosted
dt: 0.001
seed: 2
inputs:
  img: {host: [4, 4, 1]}
  u: {function: "sin(2 * pi * t)"}
nodes:
  shape: {dimensions: 1, function: "tanh(2 * x) * (1 + 0.5 * t)"}
  back: {dimensions: 1, function: "x ** 2"}
layers:
  vis:
    input: img
    neuron: relu
    scale_firing_rates: 100
    stack:
      - {type: conv2d, filters: 2, kernel: 2}
      - {type: avg_pool2d, pool: 3}
      - {type: flatten}
      - {type: dense, units: 1, neuron: null}
ensembles:
  a: {n_neurons: 100, dimensions: 2, neuron: loihi_lif}
connections:
  - {from: u, to: shape, synapse: null}
  - {from: shape, to: "a[0]"}
  - {from: vis, to: "a[1]"}
  - {from: a, to: back, function: "x[0] + x[1]"}
outputs:
  out: {dimensions: 1}
probes:
  back: {of: back, synapse: 0.01}
  shape: {of: shape}
"""


def test_loihi_host_side_matches_ref():
    emu = compiled(LOIHI, "loihi").simulator()
    host_graph = emu.host._graph
    assert {type(o).__name__ for o in host_graph.ops} >= {"Node", "Conv2D", "AvgPool2D", "Dense"}
    r = RefSimulator(host_graph)
    cpu_step = emu.host.step
    worst = []

    def both(feed):
        out = cpu_step(feed)
        want = r.step({k: np.array(v, float) for k, v in feed.items()})
        worst.extend(float(np.max(np.abs(out[k] - want[k]), initial=0.0)) for k in want)
        worst.extend(float(np.max(np.abs(v - r.probes()[k]), initial=0.0)) for k, v in emu.host.probes().items())
        return out

    emu.host.step = both
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        emu.step({"img": rng.uniform(0, 1, (4, 4, 1))})
    assert len(worst) > STEPS and max(worst) <= TOL


# -- the CLI ---------------------------------------------------------------------------------
def test_nspec_compile_and_run_on_ref(tmp_path):
    from nspec.cli import main

    spec = tmp_path / "n.yaml"
    spec.write_text(DYNAMICS.replace("  h: {host: 2}\n", "").replace("  - {from: h, to: noisy, synapse: null}\n", "")
                    .replace("  - {from: h, to: total, synapse: null}\n", "").replace("  total: {of: total}\n", "")
                    .replace("  total: {type: sum, dimensions: 2}\n", "").replace("nodes:\n", ""))
    assert main(["compile", str(spec), "--target", "ref", "-o", str(tmp_path / "art")]) == 0
    assert main(["run", str(tmp_path / "art"), "--duration", "0.05", "-o", str(tmp_path / "out"), "--no-plots"]) == 0
    assert (tmp_path / "out" / "probes.npz").exists()


# -- cpu's declared deviations -----------------------------------------------------------------
def test_cpu_flushes_filter_states_below_tiny_to_zero():
    """cpu sets a lowpass state below 1e-30 to 0 (TINY: no subnormal slowdown); ref keeps it."""
    text = """
nspec: 1
name: tiny
dt: 0.001
inputs:
  u: {function: "1e-26 if t < 0.003 else 0"}
nodes:
  relay: {dimensions: 1}
probes:
  y: {of: relay, synapse: 0.0005}
connections:
  - {from: u, to: relay, synapse: 0.0005}
"""
    g = compiled(text).graph
    c, r = CpuSimulator(g).run(0.05)["y"], RefSimulator(g).run(0.05)["y"]
    assert np.max(np.abs(c - r)) <= 2 * K.TINY  # the flushed synapse state and probe filter, 1e-30 each at most
    flushed = (c == 0) & (r != 0)
    assert flushed.any() and np.all(np.abs(r[flushed]) <= 2 * K.TINY)
    assert np.array_equal(c[~flushed & (np.abs(r) > 1e-29)], r[~flushed & (np.abs(r) > 1e-29)])


def test_cpu_reassociates_sums_within_a_few_ulp():
    """cpu's sums run with fastmath reassociation: within a few ulp of sum |terms| of the exact sum, as ref's."""
    rng = np.random.default_rng(0)
    n = 1001
    x = rng.standard_normal(n)
    D = rng.standard_normal((1, n))
    D[0, 0], x[0] = 1e8, 1.0  # one large term: the order of additions changes the rounding
    target = np.zeros(1)
    K.dense_out(x, D, 0, target, np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1, np.int64), False)
    terms = D[0] * x
    exact = math.fsum(terms)
    bound = 4 * np.finfo(float).eps * np.abs(terms).sum()
    assert abs(target[0] - exact) <= bound
    assert abs(float(D[0] @ x) - exact) <= bound  # ref's matmul: the same bound
    sequential = 0.0
    for t in terms:
        sequential += t
    assert abs(target[0] - sequential) <= 2 * bound
