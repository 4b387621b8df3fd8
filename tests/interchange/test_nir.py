"""NIR export and import: round trips give identical cpu probes; what NIR cannot say is a boundary (NS465)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

nir = pytest.importorskip("nir")
h5py = pytest.importorskip("h5py")

import nspec  # noqa: E402
from nspec.cli import main  # noqa: E402
from nspec.diagnostics import NSpecError  # noqa: E402
from nspec.interchange.nir_export import build_graph  # noqa: E402
from nspec.interchange.nir_import import import_nir  # noqa: E402

EXAMPLES = Path("specs/examples")


def drive(spec, name: str, values: np.ndarray, probe: str = "net") -> np.ndarray:
    sim = nspec.compile(str(spec), "cpu").simulator()
    for v in values:
        sim.step({name: v})
    return np.asarray(sim.data[probe])


@pytest.mark.parametrize("example, input_name, shape, high", [("layers", "frame", (8, 8, 3), 1.0),
                                                              ("layers_lif", "u", (6,), 8.0)])
def test_spec_to_nir_to_spec_gives_identical_cpu_probes(tmp_path, example, input_name, shape, high):
    src = EXAMPLES / f"{example}.yaml"
    assert main(["export", str(src), "-o", str(tmp_path / "m.nir")]) == 0
    assert main(["import", str(tmp_path / "m.nir"), "-o", str(tmp_path / "back.yaml")]) == 0
    back = nspec.load(tmp_path / "back.yaml").spec.layers["net"]
    original = nspec.load(src).spec.layers["net"]
    assert [la.type for la in back.stack] == [la.type for la in original.stack]
    assert back.neuron.type == original.neuron.type and back.scale_firing_rates == original.scale_firing_rates
    values = np.random.default_rng(1).uniform(0, high, (300, *shape))
    want = drive(src, input_name, values)
    got = drive(tmp_path / "back.yaml", "x", values)
    assert np.abs(want).max() > 0  # it spikes
    np.testing.assert_array_equal(got, want)


def test_layer_graph_maps_nodes_and_layouts():
    graph, warnings = build_graph(nspec.load(EXAMPLES / "layers.yaml"))
    kinds = {k: type(n).__name__ for k, n in graph.nodes.items()}
    assert kinds["frame"] == "Input" and kinds["net"] == "Output"
    assert kinds["net_layer0"] == "Conv2d" and kinds["net_layer0_neuron"] == "IF"
    assert kinds["net_layer0_neuron_scale"] == "Scale" and kinds["net_layer1"] == "AvgPool2d"
    assert list(graph.nodes["frame"].output_type["output"]) == [3, 8, 8]  # channels first
    assert graph.nodes["net_layer0"].weight.shape == (4, 3, 3, 3)
    assert [w.code for w in warnings] == ["NS465"]  # the host input


@pytest.mark.parametrize("spec, n", [("specs/examples/rover_sketch.yaml", 400),
                                     pytest.param("specs/rover/rover_full.yaml", 4096, marks=pytest.mark.slow)])
def test_rover_exports_with_its_robot_io_at_the_boundaries(spec, n):
    graph, warnings = build_graph(nspec.load(spec))
    kinds = {k: type(n).__name__ for k, n in graph.nodes.items()}
    assert kinds["cams"] == "Input" and kinds["steer_q"] == "Input"
    assert kinds["drive_motor"] == "Output" and kinds["steer_motor"] == "Output"
    assert kinds["accel"] == "LIF" and kinds["accel_encoders"] == "Affine" and kinds["vision_layer1"] == "Conv2d"
    assert graph.nodes["accel"].tau.shape == (n,)
    flagged = " ".join(w.message for w in warnings if w.code == "NS465")
    for name in ("cams", "steer_q", "drive_motor", "steer_motor"):
        assert f"'{name}'" in flagged
    assert all(w.loc is not None for w in warnings)


def test_ensemble_graph_is_encoders_neurons_decoders_synapse(tmp_path):
    graph, _ = build_graph(nspec.load(EXAMPLES / "channel.yaml"))
    kinds = {k: type(n).__name__ for k, n in graph.nodes.items()}
    edges = set(graph.edges)
    assert ("a_encoders", "a") in edges and kinds["a"] == "LIF"
    lin = next(k for k in kinds if k.startswith("c1_a_b") and kinds[k] == "Linear")
    assert (lin, f"{lin}_synapse") in edges and kinds[f"{lin}_synapse"] == "LI"
    assert (f"{lin}_synapse", "b_encoders") in edges
    assert graph.nodes[lin].weight.shape == (1, nspec.load(EXAMPLES / "channel.yaml").spec.ensembles["a"].n_neurons)


def _write_graph(path, nodes, edges):
    nir.write(str(path), nir.NIRGraph(nodes=nodes, edges=edges))


def test_unknown_node_is_ns461_naming_it(tmp_path):
    w = np.ones((3, 4))
    _write_graph(tmp_path / "g.nir", {"in": nir.Input(input_type={"input": np.array([4])}),
                                      "fc": nir.Linear(weight=w),
                                      "wait": nir.Delay(delay=np.ones(3)),
                                      "out": nir.Output(output_type={"output": np.array([3])})},
                 [("in", "fc"), ("fc", "wait"), ("wait", "out")])
    with pytest.raises(NSpecError) as e:
        import_nir(str(tmp_path / "g.nir"))
    assert e.value.codes == ["NS461"] and "'wait'" in str(e.value)


def test_a_graph_that_branches_is_ns463(tmp_path):
    w = np.ones((4, 4))
    _write_graph(tmp_path / "g.nir", {"in": nir.Input(input_type={"input": np.array([4])}),
                                      "a": nir.Linear(weight=w), "b": nir.Linear(weight=w),
                                      "out": nir.Output(output_type={"output": np.array([4])})},
                 [("in", "a"), ("in", "b"), ("a", "out"), ("b", "out")])
    with pytest.raises(NSpecError) as e:
        import_nir(str(tmp_path / "g.nir"))
    assert e.value.codes == ["NS463"]


def test_hostile_nir_files_are_ns460(tmp_path):
    bad = tmp_path / "bad.nir"
    bad.write_bytes(b"not hdf5 at all" * 100)
    with pytest.raises(NSpecError) as e:
        import_nir(str(bad))
    assert e.value.codes == ["NS460"]
    with h5py.File(tmp_path / "big.nir", "w") as f:  # declares 8 TB, stores nothing
        f.create_dataset("node/weight", shape=(2 ** 20, 2 ** 20), dtype="f8", chunks=(64, 64))
    with pytest.raises(NSpecError) as e:
        import_nir(str(tmp_path / "big.nir"))
    assert e.value.codes == ["NS460"]
    (tmp_path / "secret.h5").write_bytes(b"")
    with h5py.File(tmp_path / "link.nir", "w") as f:
        f["node"] = h5py.ExternalLink(str(tmp_path / "secret.h5"), "/")
    with pytest.raises(NSpecError) as e:
        import_nir(str(tmp_path / "link.nir"))
    assert e.value.codes == ["NS460"]


def test_export_refuses_to_replace_a_file_it_did_not_write(tmp_path):
    mine = tmp_path / "model.nir"
    mine.write_text("my notes")
    assert main(["export", str(EXAMPLES / "layers.yaml"), "-o", str(mine)]) == 1
    assert mine.read_text() == "my notes"


def test_an_imported_graph_runs_on_cpu_torch_and_loihi(tmp_path):
    """The layer example through NIR and back runs on every target: torch (float64) gives cpu's spikes; loihi,
    the stack named on the host, too (its host side is the cpu engine); by default the chip runs the stack
    (spiking_relu as loihi_spiking_relu: tests/loihi/test_layers.py holds it to the cpu)."""
    pytest.importorskip("torch")
    assert main(["export", str(EXAMPLES / "layers.yaml"), "-o", str(tmp_path / "m.nir")]) == 0
    assert main(["import", str(tmp_path / "m.nir"), "-o", str(tmp_path / "back.yaml")]) == 0
    frame = np.random.default_rng(2).uniform(0, 1, (8, 8, 3))
    on_chip = nspec.compile(str(tmp_path / "back.yaml"), "loihi").graph.meta_dict()["loihi.chip"]
    assert "net:layer0:neuron" in on_chip.partition.layers
    outs = {}
    for target, options in (("cpu", None), ("torch", {"dtype": "float64"}), ("loihi", {"on_host": ("net",)})):
        sim = nspec.compile(str(tmp_path / "back.yaml"), target, options=options).simulator()
        for _ in range(30):
            sim.step({"x": frame})
        outs[target] = np.asarray(sim.data["net"]).reshape(30, -1)
    assert np.abs(outs["cpu"]).max() > 0
    np.testing.assert_allclose(outs["torch"], outs["cpu"], atol=1e-9)
    np.testing.assert_allclose(outs["loihi"], outs["cpu"], atol=1e-9)


def test_cli_export_reports_what_nir_cannot_say_and_succeeds(tmp_path, capsys):
    assert main(["export", str(EXAMPLES / "pes.yaml"), "--format", "nir", "-o", str(tmp_path / "pes.nir")]) == 0
    err = capsys.readouterr().err
    assert "NS465" in err and "learning" in err
    kinds = {type(n).__name__ for n in nir.read(str(tmp_path / "pes.nir")).nodes.values()}
    assert {"LIF", "Affine", "Linear", "LI", "Input", "Output"} <= kinds
    with pytest.raises(SystemExit) as e:  # a format nspec does not read is a usage error
        main(["import", str(tmp_path / "pes.txt"), "-o", str(tmp_path / "x.yaml")])
    assert e.value.code == 2
    assert main(["import", str(tmp_path / "pes.nir"), "-o", str(tmp_path / "x.yaml")]) == 1  # not one chain
    assert "NS463" in capsys.readouterr().err
