"""Layer stacks on Loihi cores: placement, the shared-weight convolution table, fit and accuracy against cpu."""

import copy
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

import nspec
from nspec.diagnostics import NSpecError, Severity
from nspec.passes import PassLog
from nspec.targets.loihi import chip as chips
from nspec.targets.loihi import kernels as K
from nspec.targets.loihi.layers import coo

ROOT = Path(__file__).resolve().parents[2]
ROVER = ROOT / "specs" / "rover"


def small_stack(tmp_path: Path, into: str = "xy", on_host: tuple = (), seed: int = 0, padding: str = "valid") -> Path:
    """A host image (12x24x3) into: 1x1 conv, 4x4/2 conv, avg_pool 2, flatten, dense 24, linear dense 2 (on
    loihi all on the chip, unless ``on_host`` names a layer: ("vision.layer0",) is the paper's rover's placement)."""
    rng = np.random.default_rng(seed)
    flat = 2 * 5 * 6 if padding == "valid" else 3 * 6 * 6  # after the pool
    w = {"layer0.kernel": rng.uniform(0.3, 1.0, (1, 1, 3, 3)),
         "layer1.kernel": rng.normal(0, 1, (4, 4, 3, 6)) / np.sqrt(48),
         "layer4.kernel": rng.normal(0, 1, (flat, 24)) / np.sqrt(flat) * 1.5,
         "layer5.kernel": rng.normal(0, 1, (24, 2)) / np.sqrt(24) * 2}
    np.savez(tmp_path / "w.npz", **w)
    spec = {"nspec": 1, "name": "stack", "dt": 0.001, "seed": 0, "inputs": {"img": {"host": [12, 24, 3]}},
            "layers": {"vision": {"input": "img", "weights": "w.npz", "neuron": {"type": "loihi_spiking_relu"},
                                  "scale_firing_rates": 400, "bias": False, "stack": [
                                      {"type": "conv2d", "filters": 3, "kernel": 1},
                                      {"type": "conv2d", "filters": 6, "kernel": 4, "strides": 2,
                                       "padding": padding},
                                      {"type": "avg_pool2d", "pool": 2},
                                      {"type": "flatten"},
                                      {"type": "dense", "units": 24},
                                      {"type": "dense", "units": 2, "neuron": None}]}},
            "probes": {"v": {"of": "vision", "synapse": 0.05}}}
    if into == "xy":
        spec["outputs"] = {"xy": {"dimensions": 2}}
        spec["connections"] = [{"from": "vision", "to": "xy", "synapse": None}]
    else:  # into an ensemble on the chip: the readout folds into its table
        spec["ensembles"] = {"e": {"n_neurons": 200, "dimensions": 2}}
        spec["connections"] = [{"from": "vision", "to": "e", "synapse": 0.05}]
        spec["probes"] = {"e": {"of": "e", "synapse": 0.05}}
    if on_host:
        spec["targets"] = {"loihi": {"on_host": list(on_host)}}
    path = tmp_path / "stack.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def vision_spec(tmp_path: Path) -> Path:
    """rover_full's vision stack alone, fed by a host input of the tiled camera frame (as tests/robots does), with
    rover_full's placement (its first 1x1 convolution on the host, as the paper)."""
    full = yaml.safe_load((ROVER / "rover_full.yaml").read_text())
    stack = copy.deepcopy(full["layers"]["vision"])
    shutil.copy(ROVER / stack["weights"], tmp_path / "vision.npz")
    stack["weights"] = "vision.npz"
    spec = {"nspec": 1, "name": "rover_vision", "dt": full["dt"], "seed": full["seed"],
            "inputs": {"cams": {"host": [32, 128, 3]}}, "layers": {"vision": stack},
            "outputs": {"xy": {"dimensions": 2}}, "connections": [{"from": "vision", "to": "xy", "synapse": None}],
            "targets": full["targets"]}
    path = tmp_path / "vision.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def test_the_whole_stack_goes_on_chip_its_input_as_on_off_spikes(tmp_path):
    """No host layer: the host sends the image's 864 values as 1,728 on/off spikes into the 1x1 convolution,
    a shared-weight table over (12, 24, 2 x 3) with the kernel's + and - copies."""
    log = PassLog()
    art = nspec.compile(small_stack(tmp_path), "loihi", log=log)
    chip = chips.get(art.graph)
    assert not [d for d in log.warnings if d.code in ("NS440", "NS443")]
    assert {o for o in chip.partition.layers} >= {"vision:layer0", "vision:layer0:neuron", "vision:layer1"}
    assert [g.kind for g in chip.groups] == ["layer", "layer", "layer", "readout"]
    assert chip.groups[0].tau == 0.005 and chip.groups[1].tau is None  # the on/off spikes are filtered
    (inp,) = chip.inputs
    assert not inp.spikes and inp.n == 2 * 12 * 24 * 3 and inp.inv_radius == 1.0
    (c0,) = [t for t in chip.synapses if t.post == "vision:layer0:neuron"]
    assert isinstance(c0, chips.ConvSynapseTable) and c0.in_shape == (12, 24, 6)
    assert np.array_equal(c0.kernel[:, :, 0::2], -c0.kernel[:, :, 1::2])


def test_the_first_spiking_layer_named_on_host_sends_its_spikes_to_the_rest_on_chip(tmp_path):
    log = PassLog()
    art = nspec.compile(small_stack(tmp_path, on_host=("vision.layer0",)), "loihi", log=log)
    chip = chips.get(art.graph)
    (d,) = [d for d in log.warnings if d.code == "NS440"]
    assert d.severity == Severity.NOTE and d.path == "layers.vision.stack[0]" and d.loc.line > 0
    assert {o for o in chip.partition.layers} == {"vision:layer1", "vision:layer1:neuron", "vision:layer2",
                                                  "vision:layer3", "vision:layer4", "vision:layer4:neuron",
                                                  "vision:layer5"}
    assert [g.kind for g in chip.groups] == ["layer", "layer", "readout"]
    (inp,) = chip.inputs
    assert inp.spikes and inp.n == 12 * 24 * 3
    convs = [t for t in chip.synapses if isinstance(t, chips.ConvSynapseTable)]
    assert convs and all(t.kernel.shape == (4, 4, 3, 6) for t in convs)


def test_on_host_naming_a_later_layer_moves_the_layers_before_it(tmp_path):
    art = nspec.compile(small_stack(tmp_path, on_host=("vision.layer1",)), "loihi")
    chip = chips.get(art.graph)
    assert {m.name: m.forced for m in chip.partition.moved} == {"vision.layer0": False, "vision.layer1": True}
    assert [g.kind for g in chip.groups] == ["layer", "readout"] and chip.inputs[0].n == 5 * 11 * 6
    # the pool (layer2) is linear: the host would run up to the next spiking layer, layer4, and only the linear
    # readout would be left, so the whole stack runs on the host
    log = PassLog()
    art = nspec.compile(small_stack(tmp_path, on_host=("vision.layer2",)), "loihi", log=log)
    (m,) = chips.get(art.graph).partition.moved
    assert m.name == "vision" and m.what == "layers" and m.forced
    assert [d.path for d in log.warnings if d.code == "NS440"] == ["layers.vision"]


def test_strict_refuses_the_automatic_host_layer_and_on_host_satisfies_it(tmp_path):
    """A first dense layer reading 3,000 values would read 6,000 on/off inputs (a core has 4,096 axons): the host
    runs it, an automatic move that strict refuses."""
    spec = {"nspec": 1, "name": "wide_in", "dt": 0.001, "seed": 0, "inputs": {"x": {"host": 3000}},
            "layers": {"v": {"input": "x", "weights": "w.npz", "neuron": {"type": "loihi_spiking_relu"},
                             "bias": False, "stack": [{"type": "dense", "units": 20}, {"type": "dense", "units": 20},
                                                      {"type": "dense", "units": 2, "neuron": None}]}},
            "outputs": {"y": {"dimensions": 2}}, "connections": [{"from": "v", "to": "y", "synapse": None}]}
    np.savez(tmp_path / "w.npz", **{"layer0.kernel": np.full((3000, 20), 0.01), "layer1.kernel": np.ones((20, 20)),
                                    "layer2.kernel": np.ones((20, 2))})
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(spec))
    with pytest.raises(NSpecError) as e:
        nspec.compile(path, "loihi", options={"strict": True})
    assert [(d.code, d.path) for d in e.value.diagnostics] == [("NS441", "layers.v.stack[0]")]
    assert "6,000 on/off spike inputs" in e.value.diagnostics[0].message
    art = nspec.compile(path, "loihi", options={"strict": True, "on_host": ("v.layer0",)})
    assert chips.get(art.graph).partition.layers == ("v:layer1", "v:layer1:neuron", "v:layer2")


def test_the_stack_readout_folds_into_a_chip_ensembles_weights(tmp_path):
    art = nspec.compile(small_stack(tmp_path, into="ensemble"), "loihi")
    chip = chips.get(art.graph)
    # no decode compartments, no readout of the stack: only the probe of e reads out
    assert [g.kind for g in chip.groups] == ["ensemble", "layer", "layer", "layer", "readout"]
    (t,) = [t for t in chip.synapses if t.post == "e"]
    assert t.pre == "vision:layer4:neuron" and t.w.shape == (200, 24)


@pytest.mark.parametrize("padding", ["valid", "same"])
def test_a_convolution_delivers_what_its_expanded_table_holds(tmp_path, padding):
    """The emulator's runs into the shared kernel add exactly the expanded table's weights."""
    art = nspec.compile(small_stack(tmp_path, padding=padding), "loihi")
    sim = art.simulator()
    chip = chips.get(art.graph)
    sim.sv[:] = np.random.default_rng(1).random(sim.sv.size) < 0.3
    sim.y[:] = np.random.default_rng(2).uniform(-1, 1, sim.y.size)  # the on/off generators' values
    K.inputs_and_deliver(sim.sv, sim.y, sim.gen_dim, sim.gen_sign, sim.gen_inv_r, sim.gen_inc, sim.gen_v,
                         sim.gen_offset, sim.colptr, sim.run_row, sim.run_w, sim.run_len, sim.wacc, sim.spike_list,
                         sim.acc)
    sv = sim.sv.copy()  # the generators wrote their spikes of this step into it
    ref = np.zeros(sim.N, np.int64)
    for t in chip.synapses:
        r, k, m, e = coo(t)
        np.add.at(ref, sim.groups[t.post].offset + t.lo + r, np.where(sv[sim._pre_offset(t) + k] != 0, m << (7 + e), 0))
    assert np.abs(ref).max() > 0 and np.array_equal(ref, sim.acc)


@pytest.mark.parametrize("into, padding", [("xy", "valid"), ("ensemble", "valid"), ("xy", "same")])
def test_a_small_stack_on_chip_computes_what_it_computes_on_cpu(tmp_path, into, padding):
    """Constant image, 1 s, the first layer on the host (the rover's placement): the chip's stack output (probe
    v, 50 ms) and, into an ensemble, its decoded value against the cpu's, averaged over 0.3-1 s. Measured:
    |difference| / output scale 0.024 (xy), 0.029 (ensemble), 0.021 (same padding)."""
    path = small_stack(tmp_path, into=into, padding=padding, on_host=("vision.layer0",))
    img = np.random.default_rng(3).uniform(0, 1, 12 * 24 * 3)
    out = {}
    for target in ("cpu", "loihi"):
        sim = nspec.compile(path, target).simulator()
        key, rows = "v" if into == "xy" else "e", []
        for _ in range(1000):
            sim.step({"img": img})
            rows.append(sim.probes()[key])
        out[target] = np.mean(rows[300:], axis=0)
    scale = max(np.abs(out["cpu"]).max(), 0.1)
    assert np.abs(out["cpu"]).max() > 0.05
    assert np.abs(out["loihi"] - out["cpu"]).max() / scale < 0.08, out


def test_the_rover_vision_net_fits_five_loihi1_cores(tmp_path):
    """conv1 10x10/5 (shared weights) + dense 200 + dense 100 + readout: at most 5 cores (NengoLoihi 1.1.0: 7)."""
    art = nspec.compile(vision_spec(tmp_path), "loihi")
    chip = chips.get(art.graph)
    assert chip.placement.n_cores <= 5
    assert [g.kind for g in chip.groups] == ["layer", "layer", "layer", "readout"]
    assert [m.name for m in chip.partition.moved] == ["vision.layer0"]
    report = art.report()
    assert "vision.layer1 -> chip" in report and "vision.layer0 (layer) -> host" in report


def _frames(tmp_path, n: int):
    pytest.importorskip("mujoco")
    from nspec.cli import main

    data = tmp_path / "frames.npz"
    # seed 7: a target sequence used neither for training (0) nor for the held-out set (1)
    assert main(["dataset", str(ROVER / "rover_ideal.yaml"), "--frames", str(n), "--every", "50", "--seed", "7",
                 "-o", str(data), "--quiet"]) == 0
    with np.load(data) as d:
        return d["x"], d["y"]


HOLD, TAU = 300, 0.05  # each frame held 0.3 s; the output filtered 50 ms, read at the end of each hold


def vision_rmse(path, target, x, y) -> float:
    sim = nspec.compile(path, target).simulator()
    a = np.exp(-0.001 / TAU)
    f, pred = np.zeros(2), []
    for frame in x:
        frame = frame.ravel()
        for _ in range(HOLD):
            f = a * f + (1 - a) * sim.step({"cams": frame})["xy"]
        pred.append(f.copy())
    return float(np.sqrt(np.mean((np.array(pred) - y) ** 2)))


@pytest.mark.mujoco
@pytest.mark.slow
def test_the_rover_vision_net_on_chip_is_within_10_percent_of_cpu(tmp_path):
    """120 held-out frames (seed 7): measured RMSE loihi 0.1169, cpu 0.1155."""
    x, y = _frames(tmp_path, 120)
    path = vision_spec(tmp_path)
    cpu, loihi = vision_rmse(path, "cpu", x, y), vision_rmse(path, "loihi", x, y)
    assert loihi <= 1.10 * cpu, (cpu, loihi)


@pytest.mark.mujoco
def test_the_rover_vision_net_on_chip_is_close_to_cpu_on_a_few_frames(tmp_path):
    """The default run's share of the slow test above: 4 frames, loihi within 10% of cpu + 0.01."""
    x, y = _frames(tmp_path, 4)
    path = vision_spec(tmp_path)
    cpu, loihi = vision_rmse(path, "cpu", x, y), vision_rmse(path, "loihi", x, y)
    assert loihi <= 1.10 * cpu + 0.01, (cpu, loihi)


def test_a_table_wider_than_a_cores_axons_keeps_the_stack_on_the_host(tmp_path):
    """A readout from 5,000 layer neurons would need 5,000 input axons on one core (4,096): host, with a note."""
    np.savez(tmp_path / "w.npz", **{"layer0.kernel": np.full((300, 50), 0.01), "layer1.kernel": np.ones((50, 5000)),
                                    "layer2.kernel": np.ones((5000, 2))})
    spec = {"nspec": 1, "name": "wide", "dt": 0.001, "seed": 0, "inputs": {"x": {"host": 300}},
            "layers": {"v": {"input": "x", "weights": "w.npz", "neuron": {"type": "loihi_spiking_relu"},
                             "bias": False, "stack": [{"type": "dense", "units": 50}, {"type": "dense", "units": 5000},
                                                      {"type": "dense", "units": 2, "neuron": None}]}},
            "outputs": {"y": {"dimensions": 2}}, "connections": [{"from": "v", "to": "y", "synapse": None}]}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(spec))
    log = PassLog()
    art = nspec.compile(tmp_path / "s.yaml", "loihi", log=log)
    # and with it nothing is left on the chip: NS443
    assert [(d.code, d.path) for d in log.warnings] == [("NS440", "layers.v"), ("NS443", "targets.loihi")]
    assert not chips.get(art.graph).partition.layers


def test_a_stack_connection_with_another_synapse_goes_through_relay_neurons(tmp_path):
    """Into an ensemble whose block filters 10 ms (another input), the stack's 50 ms connection is relayed:
    decode neurons fed by the stack's last layer; the decoded value stays near the cpu's (measured 0.03)."""
    path = small_stack(tmp_path, into="ensemble")
    spec = yaml.safe_load(path.read_text())
    spec["inputs"]["u"] = {"value": [0.0, 0.0]}
    spec["connections"].append({"from": "u", "to": "e", "synapse": 0.01})
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    art = nspec.compile(path, "loihi")
    chip = chips.get(art.graph)
    (dec,) = [g for g in chip.groups if g.kind == "decode"]
    assert {t.pre for t in chip.synapses if t.post == dec.name} == {"vision:layer4:neuron"}
    img = np.random.default_rng(3).uniform(0, 1, 12 * 24 * 3)
    out = {}
    for target in ("cpu", "loihi"):
        sim = nspec.compile(path, target).simulator()
        rows = []
        for _ in range(1000):
            sim.step({"img": img})
            rows.append(sim.probes()["e"])
        out[target] = np.mean(rows[300:], axis=0)
    assert np.abs(out["loihi"] - out["cpu"]).max() / max(np.abs(out["cpu"]).max(), 0.1) < 0.1, out


def test_the_predicted_cost_names_the_layer_stack_it_cannot_predict(tmp_path):
    """A compile has no images, so the stack's spikes are left out of the prediction: said, not silent."""
    from nspec.targets.loihi import energy
    from nspec.targets.loihi.board import predicted_cost

    art = nspec.compile(small_stack(tmp_path), "loihi")
    chip = chips.get(art.graph)
    layer_n = sum(g.n for g in chip.groups if g.kind == "layer")
    cost = predicted_cost(art.graph)
    assert cost["not_predicted"] == [f"layer stack vision ({layer_n:,} chip compartments)"]  # on/off: predicted
    art = nspec.compile(small_stack(tmp_path, on_host=("vision.layer0",)), "loihi")
    layer_n = sum(g.n for g in chips.get(art.graph).groups if g.kind == "layer")
    assert predicted_cost(art.graph)["not_predicted"] == [f"layer stack vision ({layer_n:,} chip compartments and "
                                                          f"{12 * 24 * 3:,} host spike inputs)"]
    assert "not included: the spikes of layer stack vision" in energy.text(cost)
    plain = nspec.compile(nspec.loads("nspec: 1\nname: e\ninputs: {u: {function: sin(t)}}\n"
                                      "ensembles: {a: {n_neurons: 50, dimensions: 1}}\n"
                                      "connections: [{from: u, to: a}]\n", path="e.yaml"), "loihi")
    assert "not_predicted" not in predicted_cost(plain.graph)


LAYERS_LIF = ROOT / "specs" / "examples" / "layers_lif.yaml"
MIXED = np.random.default_rng(0).uniform(-1, 1, (12, 6))  # constant mixed-sign host inputs, within layer_input_range


def lif_stack(kind: str, extra: str = ""):
    """specs/examples/layers_lif.yaml (dense 20, dense 10, linear 3, fed by 6 host values) with neuron ``kind``."""
    return nspec.loads(LAYERS_LIF.read_text().replace("type: lif,", f"type: {kind},") + extra, path=str(LAYERS_LIF))


@pytest.mark.parametrize("kind, bound", [("loihi_lif", 0.05), ("lif", 0.06)])
def test_a_dense_lif_stack_runs_on_chip_cores_with_the_cpus_mean_outputs(kind, bound):
    """Every layer on the chip (lif maps to loihi_lif there, as in ensembles; the host sends the 6 inputs as 12
    on/off spike inputs): mean outputs over 0.2-1 s for 12 constant inputs, each within ``bound`` of the outputs'
    scale (the largest |output| on cpu). Measured (max over the inputs): loihi_lif 0.019, where before the
    chip's floor v >= 0 held on every target (and with the first layer on the host) one input was 0.175 off;
    lif 0.040 (the chip's rates snap to 1000/k Hz). With inputs in [-1.5, 1.5] (layer_input_range 1.5) the
    noise of the on/off inputs moves loihi_lif's worst input to 0.067."""
    log = PassLog()
    arts = {t: nspec.compile(lif_stack(kind), t, log=log if t == "loihi" else None) for t in ("cpu", "loihi")}
    chip = chips.get(arts["loihi"].graph)
    assert chip.placement.n_cores >= 1 and [g.kind for g in chip.groups] == ["layer", "layer", "readout"]
    assert {g.source: g.n for g in chip.groups if g.kind == "layer"} == {"net:layer0:neuron": 20,
                                                                         "net:layer1:neuron": 10}
    assert {o.neuron.kind for o in arts["loihi"].graph.ops if o.name in chip.partition.layers
            and hasattr(o, "neuron")} == {"loihi_lif"}
    assert not [d for d in log.warnings if d.code in ("NS440", "NS443")]
    out = {t: np.array([a.simulator().run(1.0, inputs={"u": u})["net"][200:].mean(axis=0) for u in MIXED])
           for t, a in arts.items()}
    scale = np.abs(out["cpu"]).max()
    assert scale > 10
    err = np.abs(out["loihi"] - out["cpu"]).max(axis=1) / scale
    assert err.max() < bound, err


def test_a_compile_with_nothing_on_the_chip_warns_and_strict_refuses_it(tmp_path):
    """lif_rate neurons have no compartment: the stack runs on the host (NS440) and the chip is empty (NS443, a
    warning); strict refuses the automatic move (NS441); a stack named in on_host under strict: NS443, an error."""
    log = PassLog()
    art = nspec.compile(lif_stack("lif_rate"), "loihi", log=log)
    assert [(d.code, d.severity) for d in log.warnings] == [("NS440", Severity.NOTE), ("NS443", Severity.WARNING)]
    assert chips.get(art.graph).placement.n_cores == 0 and chips.get(art.graph).groups == ()
    with pytest.raises(NSpecError) as e:
        nspec.compile(lif_stack("lif_rate"), "loihi", options={"strict": True})
    assert e.value.codes == ["NS441"]
    with pytest.raises(NSpecError) as e:
        nspec.compile(lif_stack("lif", "targets: {loihi: {on_host: [net], strict: true}}\n"), "loihi")
    assert e.value.codes == ["NS443"] and e.value.diagnostics[0].path == "targets.loihi"
    assert e.value.diagnostics[0].loc is not None  # the spec's targets.loihi line
