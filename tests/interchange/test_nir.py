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


def test_a_graph_that_branches_and_sums_imports_as_a_spec(tmp_path):
    """in -> a -> out and in -> b -> out (NIR sums the edges into out), with a skip connection around a
    spiking layer: in -> fc -> LIF -> fc2 -> sum <- in; the spec computes the same numbers."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 4)), rng.normal(size=(4, 4))
    _write_graph(tmp_path / "g.nir", {"in": nir.Input(input_type={"input": np.array([4])}),
                                      "a": nir.Linear(weight=a), "b": nir.Affine(weight=b, bias=np.ones(4)),
                                      "out": nir.Output(output_type={"output": np.array([4])})},
                 [("in", "a"), ("in", "b"), ("a", "out"), ("b", "out")])
    assert main(["import", str(tmp_path / "g.nir"), "-o", str(tmp_path / "g.yaml"), "--dt", "0.001"]) == 0
    x = rng.uniform(-1, 1, 4)
    got = drive(tmp_path / "g.yaml", "in", [x] * 3, "out")
    np.testing.assert_allclose(got[-1], a @ x + b @ x + 1, rtol=1e-12)


def test_a_skip_connection_around_a_spiking_layer(tmp_path):
    rng = np.random.default_rng(1)
    w1, w2 = rng.uniform(0, 1, (5, 3)), rng.normal(size=(3, 5))
    n = 5
    _write_graph(tmp_path / "g.nir", {
        "x": nir.Input(input_type={"input": np.array([3])}), "fc": nir.Linear(weight=w1),
        "lif": nir.LIF(tau=np.full(n, 0.02), r=np.ones(n), v_leak=np.zeros(n), v_threshold=np.ones(n),
                       v_reset=np.zeros(n)),
        "fc2": nir.Linear(weight=w2), "y": nir.Output(output_type={"output": np.array([3])})},
        [("x", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "y"), ("x", "y")])
    assert main(["import", str(tmp_path / "g.nir"), "-o", str(tmp_path / "g.yaml")]) == 0
    _write_graph(tmp_path / "c.nir", {k: v for k, v in nir.read(str(tmp_path / "g.nir")).nodes.items()},
                 [("x", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "y")])  # the same without the skip
    assert main(["import", str(tmp_path / "c.nir"), "-o", str(tmp_path / "c.yaml")]) == 0
    x = rng.uniform(0.5, 2, 3)
    skip = drive(tmp_path / "g.yaml", "x", [x] * 2000, "y")
    plain = drive(tmp_path / "c.yaml", "x", [x] * 2000, "net")
    assert np.abs(plain.mean(0)).max() > 10  # it fires
    np.testing.assert_allclose(skip[500:].mean(0) - x, plain[500:].mean(0), atol=0.01 * np.abs(plain).mean())


def test_li_synapses_and_recurrence_become_connections(tmp_path):
    """An LI node is a lowpass on the connection through it; an edge that closes a cycle is one step of
    delay: y = LI(x + y_before)."""
    _write_graph(tmp_path / "g.nir", {
        "x": nir.Input(input_type={"input": np.array([1])}), "w": nir.Linear(weight=np.array([[0.5]])),
        "syn": nir.LI(tau=np.array([0.01]), r=np.array([2.0]), v_leak=np.array([0.0])),
        "y": nir.Output(output_type={"output": np.array([1])})},
        [("x", "w"), ("w", "syn"), ("syn", "y")])
    assert main(["import", str(tmp_path / "g.nir"), "-o", str(tmp_path / "g.yaml"), "--dt", "0.001"]) == 0
    data = nspec.load(tmp_path / "g.yaml").spec
    (c,) = data.connections
    assert c.synapse == 0.01 and c.transform == 2.0
    got = drive(tmp_path / "g.yaml", "x", [np.ones(1)] * 500, "y")
    assert got[-1, 0] == pytest.approx(1.0, rel=1e-6)  # DC gain r * 0.5


@pytest.mark.parametrize("node, why", [
    (nir.Threshold(threshold=np.ones(3)), "Heaviside"),
    (nir.I(r=np.ones(3)), "integrator"),
    (nir.Delay(delay=np.ones(3)), "delay"),
    (nir.CubaLI(tau_syn=np.ones(3), tau_mem=np.ones(3), r=np.ones(3), v_leak=np.zeros(3), w_in=np.ones(3)),
     "two synapses"),
])
def test_nodes_nspec_cannot_run_are_ns461_naming_them_and_why(tmp_path, node, why):
    _write_graph(tmp_path / "g.nir", {"in": nir.Input(input_type={"input": np.array([4])}),
                                      "fc": nir.Linear(weight=np.ones((3, 4))), "odd": node,
                                      "fc2": nir.Linear(weight=np.ones((3, 3))),
                                      "out": nir.Output(output_type={"output": np.array([3])})},
                 [("in", "fc"), ("fc", "odd"), ("odd", "fc2"), ("fc2", "out")])
    with pytest.raises(NSpecError) as e:
        import_nir(str(tmp_path / "g.nir"))
    assert e.value.codes == ["NS461"] and "'odd'" in str(e.value) and why in str(e.value)


def test_a_field_that_is_not_finite_is_ns462_naming_it(tmp_path):
    n = 3
    lif = nir.LIF(tau=np.array([0.02, np.nan, 0.02]), r=np.ones(n), v_leak=np.zeros(n), v_threshold=np.ones(n),
                  v_reset=np.zeros(n))
    _write_graph(tmp_path / "g.nir", {"in": nir.Input(input_type={"input": np.array([4])}),
                                      "fc": nir.Linear(weight=np.ones((3, 4))), "lif": lif,
                                      "fc2": nir.Linear(weight=np.ones((2, 3))),
                                      "out": nir.Output(output_type={"output": np.array([2])})},
                 [("in", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "out")])
    with pytest.raises(NSpecError) as e:
        import_nir(str(tmp_path / "g.nir"))
    assert e.value.codes == ["NS462"] and "'lif'" in str(e.value) and "'tau'" in str(e.value)


def test_dialect_note_and_forced_dialect(tmp_path, capsys):
    """A generic file says that dt was assumed; --dialect snntorch reads the same file's weights after spikes
    as snnTorch's (times dt)."""
    n = 4
    nodes = {"in": nir.Input(input_type={"input": np.array([2])}), "fc": nir.Linear(weight=np.ones((n, 2))),
             "lif": nir.LIF(tau=np.full(n, 0.02), r=np.ones(n), v_leak=np.zeros(n), v_threshold=np.ones(n),
                            v_reset=np.zeros(n)),
             "fc2": nir.Linear(weight=np.ones((1, n))), "out": nir.Output(output_type={"output": np.array([1])})}
    _write_graph(tmp_path / "g.nir", nodes, [("in", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "out")])
    generic = import_nir(str(tmp_path / "g.nir"))
    (note,) = [d for d in generic.warnings if d.code == "NS467"]
    assert note.severity == "note" and "dt 0.001 s assumed" in note.message and note.loc.file.endswith("g.nir")
    forced = import_nir(str(tmp_path / "g.nir"), dialect="snntorch")
    ratio = forced.weights["layer1.kernel"] / generic.weights["layer1.kernel"]
    np.testing.assert_allclose(ratio, 1e-4)  # snnTorch's dt
    assert main(["import", str(tmp_path / "g.nir"), "-o", str(tmp_path / "g.yaml"), "--dialect", "norse"]) == 0
    assert "Norse" in capsys.readouterr().err


def test_export_for_snntorch_cuts_what_it_cannot_read(tmp_path, capsys):
    assert main(["export", str(EXAMPLES / "channel.yaml"), "--for", "snntorch", "-o", str(tmp_path / "c.nir")]) == 0
    err = capsys.readouterr().err
    assert "NS465" in err and "reads no LI" in err
    kinds = {type(n).__name__ for n in nir.read(str(tmp_path / "c.nir")).nodes.values()}
    assert "LI" not in kinds and "Scale" not in kinds


def test_ensemble_spec_round_trips_through_nir(tmp_path):
    """channel.yaml (two 100-neuron ensembles) to NIR and back: the same neurons (gains, biases, encoders
    and decoders as weights), spike counts within one spike per neuron of 2 s, decoded values within 1.5%."""
    assert main(["export", str(EXAMPLES / "channel.yaml"), "-o", str(tmp_path / "ch.nir")]) == 0
    assert main(["import", str(tmp_path / "ch.nir"), "-o", str(tmp_path / "ch.yaml")]) == 0
    orig = nspec.compile(str(EXAMPLES / "channel.yaml"), "cpu").simulator()
    back = nspec.compile(str(tmp_path / "ch.yaml"), "cpu").simulator()
    for k in range(2000):
        orig.step({})
        back.step({"u": np.array([np.sin(2 * np.pi * (k + 1) * 0.001)])})
    for p in ("a_out", "b_out"):
        a, b = np.asarray(orig.data[p]), np.asarray(back.data[p])
        assert np.sqrt(np.mean((a - b) ** 2)) < 0.015 * np.abs(a).max(), p
    sa, sb = (np.asarray(s.data["b_spikes"]).sum(0) * 0.001 for s in (orig, back))
    assert sa.sum() > 1000 and np.abs(sa - sb).max() <= 2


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
    assert main(["import", str(tmp_path / "pes.nir"), "-o", str(tmp_path / "x.yaml")]) == 0  # a whole graph
    assert nspec.load(tmp_path / "x.yaml").spec.connections  # its synapses are connections


def test_cli_dialect_names_are_the_dialects():
    from nspec.commands.interchange import DIALECT_NAMES
    from nspec.interchange.nir_dialects import DIALECTS

    assert DIALECT_NAMES == tuple(DIALECTS)


@pytest.mark.parametrize("reader", ["snntorch", "norse"])
def test_a_file_written_for_a_reader_imports_back_exactly(tmp_path, reader):
    """nspec reads what it wrote for snnTorch or Norse in that reader's conventions (the graph says which)."""
    src = EXAMPLES / "layers_lif.yaml"
    assert main(["export", str(src), "--for", reader, "-o", str(tmp_path / "m.nir")]) == 0
    assert main(["import", str(tmp_path / "m.nir"), "-o", str(tmp_path / "back.yaml"), "--dt", "0.001"]) == 0
    values = np.random.default_rng(1).uniform(0, 8, (300, 6))
    want, got = drive(src, "u", values), drive(tmp_path / "back.yaml", "x", values)
    assert np.abs(want).max() > 0
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
