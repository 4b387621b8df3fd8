"""Issue #28: nothing a user types hurts them on the newer surfaces (importers, cost files, profiles, learned
weights, figures, the Python API). One section per class of failure; each test is named after its class."""

from __future__ import annotations

import json
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.cli import main
from nspec.diagnostics import NSpecError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "specs" / "examples"
onnx = pytest.importorskip("onnx")
h5py = pytest.importorskip("h5py")
nir = pytest.importorskip("nir")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzz_models as M  # noqa: E402
import fuzzing as F  # noqa: E402

HOST = "nspec: 1\nname: h\ninputs:\n  x: {host: 2}\nensembles:\n  a: {n_neurons: 20, dimensions: 2}\n" \
       "connections:\n  - {from: x, to: a}\nprobes:\n  p: {of: a, synapse: 0.01}\n"


def project(tmp_path: Path) -> Path:
    (tmp_path / "nspec.toml").write_text("")
    return tmp_path


def chain(nodes, inits, inp=("x", [1, 4]), out="y") -> bytes:
    graph = helper.make_graph(
        nodes, "g", [helper.make_tensor_value_info(inp[0], TensorProto.FLOAT, inp[1])],
        [helper.make_tensor_value_info(out, TensorProto.FLOAT, None)],
        [numpy_helper.from_array(np.asarray(v, np.float32), k) for k, v in inits.items()])
    return helper.make_model(graph).SerializeToString()


def dense_onnx(folder: Path, name: str = "m.onnx") -> Path:
    (folder / name).write_bytes(chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))}))
    return folder / name


def import_codes(path: Path, max_memory=None) -> tuple[list[str], str]:
    from nspec.commands.interchange import read_stack

    with pytest.raises(NSpecError) as e:
        read_stack(str(path), max_memory)
    return e.value.codes, str(e.value)


def err_codes(capsys) -> str:
    return capsys.readouterr().err


# --------------------------------------------------------------------------- size


def test_size_onnx_external_data_counts_each_reference(tmp_path):
    """Forty initializers over the same 4 KiB of outside bytes declare 7.5 GiB: NS405 before any is read."""
    m = onnx.load_from_string(chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))}))
    (tmp_path / "w.bin").write_bytes(bytes(4096))
    for i in range(40):
        t = m.graph.initializer.add(name=f"big{i}", data_type=1, dims=[M.BOMB_VALUES // 64, 64])
        t.data_location = 1
        t.external_data.add(key="location", value="w.bin")
        m.graph.node[0].input.append(f"big{i}")
    (tmp_path / "m.onnx").write_bytes(m.SerializeToString())
    codes, text = import_codes(tmp_path / "m.onnx", "1G")
    assert codes == ["NS405"] and "budget is 1.0 GiB" in text and "big" in text


def test_size_nir_compressed_datasets_count_by_uncompressed_size(tmp_path):
    data = M.nir_bytes(M.nir_graph(F.RandomDraw("size")))
    import io

    buf = io.BytesIO(data)
    with h5py.File(buf, "r+") as f:
        for i in range(6):  # 6 x 384 MiB declared, a few KiB stored
            f.create_dataset(f"node/nodes/input/pad{i}", shape=(M.BOMB_VALUES // 1024, 1024), dtype="f8",
                             chunks=(1024, 1024), compression="gzip", fillvalue=0.0)
    (tmp_path / "g.nir").write_bytes(buf.getvalue())
    assert (tmp_path / "g.nir").stat().st_size < 2 ** 20
    codes, text = import_codes(tmp_path / "g.nir", "1G")
    assert codes == ["NS405"] and "dataset /node/nodes/input/pad" in text


def _keras(tmp_path: Path, extra) -> Path:
    config, arrays = M.keras_model(F.RandomDraw("keras-size"))
    (tmp_path / "m.keras").write_bytes(M.keras_bytes(config, arrays, extra))
    return tmp_path / "m.keras"


def test_size_keras_layers_the_model_does_not_call_are_not_read(tmp_path):
    def unused(f):
        for i in range(6):
            f.create_dataset(f"layers/unused_{i}/vars/0", shape=(M.BOMB_VALUES // 1024, 1024), dtype="f8",
                             chunks=(1024, 1024), compression="gzip", fillvalue=0.0)

    from nspec.interchange.keras_import import import_keras

    imp = import_keras(str(_keras(tmp_path, unused)), "1G")  # would read 2.3 GiB if the unused layers were read
    assert imp.layers

    def used(f):  # the same size in the layer the model calls
        del f["layers/dense/vars/0"]
        f.create_dataset("layers/dense/vars/0", shape=(M.BOMB_VALUES // 1024, 1024), dtype="f8",
                         chunks=(1024, 1024), compression="gzip", fillvalue=0.0)

    config, arrays = M.keras_model(F.RandomDraw("keras-size"))
    if "dense" in arrays:
        (tmp_path / "u.keras").write_bytes(M.keras_bytes(config, arrays, used))
        assert import_codes(tmp_path / "u.keras", "512M")[0] == ["NS405"]


# --------------------------------------------------------------------------- writes


def test_writes_save_learned_never_replaces_the_runs_probes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(EXAMPLES / "pes.yaml"), "--duration", "0.01", "-o", str(out), "--no-plots",
                 "--save-learned", "probes.npz", "--quiet"]) == 1
    assert "NS120" in err_codes(capsys) and not out.exists()  # refused before anything is written

    from nspec.outputs import RunDir

    d = RunDir(tmp_path / "r")
    (tmp_path / "r").mkdir()
    d.write("probes.npz", b"x")
    with pytest.raises(NSpecError) as e:
        d.write("probes.npz", b"y")
    assert e.value.codes == ["NS120"] and (tmp_path / "r" / "probes.npz").read_bytes() == b"x"


def test_writes_import_never_overwrites_a_users_npz(tmp_path, capsys):
    model = dense_onnx(project(tmp_path))
    np.savez(tmp_path / "mine.npz", precious=np.arange(3.0))  # any zip: not nspec's
    before = (tmp_path / "mine.npz").read_bytes()
    assert main(["import", str(model), "-o", str(tmp_path / "m.yaml"), "--weights", "mine.npz"]) == 1
    assert "NS120" in err_codes(capsys)
    assert (tmp_path / "mine.npz").read_bytes() == before and not (tmp_path / "m.yaml").exists()
    assert main(["import", str(model), "-o", str(tmp_path / "m.yaml"), "--weights", "w.npz"]) == 0
    assert main(["import", str(model), "-o", str(tmp_path / "m.yaml"), "--weights", "w.npz"]) == 0  # its own
    from nspec.outputs import NPZ

    assert NPZ(tmp_path / "w.npz") and not NPZ(tmp_path / "mine.npz")


def test_writes_export_never_overwrites_a_users_hdf5(tmp_path, capsys):
    mine = tmp_path / "model.nir"
    with h5py.File(mine, "w") as f:
        f["precious"] = np.arange(3.0)
    before = mine.read_bytes()
    assert main(["export", str(EXAMPLES / "layers.yaml"), "-o", str(mine)]) == 1
    assert "NS120" in err_codes(capsys) and mine.read_bytes() == before
    out = tmp_path / "new.nir"
    assert main(["export", str(EXAMPLES / "layers.yaml"), "-o", str(out)]) == 0
    assert main(["export", str(EXAMPLES / "layers.yaml"), "-o", str(out)]) == 0  # its own: replaced


def test_writes_weights_outside_the_root_are_refused_before_anything_is_written(tmp_path, capsys):
    (tmp_path / "proj").mkdir()
    proj = project(tmp_path / "proj")
    model = dense_onnx(proj)
    outside = tmp_path / "outside.npz"
    assert main(["import", str(model), "-o", str(proj / "m.yaml"), "--weights", "../outside.npz"]) == 1
    assert "NS125" in err_codes(capsys)
    assert not outside.exists() and not (proj / "m.yaml").exists()


def test_writes_import_errors_name_files_that_exist(tmp_path, capsys):
    model = dense_onnx(project(tmp_path))
    assert main(["import", str(model), "-o", str(tmp_path / "m.yaml"), "--neuron", "no_such_neuron"]) == 1
    err = err_codes(capsys)
    assert "NS462" in err and "m.onnx" in err and "m.yaml:" not in err  # no line of a spec never written
    assert not (tmp_path / "m.yaml").exists() and not (tmp_path / "m_net.npz").exists()


# --------------------------------------------------------------------------- numbers


def _profile(tmp_path: Path, edit) -> Path:
    import yaml

    data = yaml.safe_load((ROOT / "nspec" / "targets" / "loihi" / "profiles" / "loihi1.yaml").read_text())
    edit(data)
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(data))
    spec = tmp_path / "s.yaml"
    spec.write_text(HOST + "targets:\n  loihi: {profile: p.yaml}\n")
    return spec


@pytest.mark.parametrize("edit", [
    lambda d: d["cost"]["synop_energy"].update(value=1e300),  # finite, but inf once multiplied
    lambda d: d["cost"]["static_power"].update(value=1e12),
    lambda d: d["formats"].update(state_bits=80),  # past the emulator's 64-bit integers
    lambda d: d["formats"].update(accumulator_bits=64),
    lambda d: d["formats"].update(decay_bits=40),
    lambda d: d["formats"].update(weight_exp=[-6, 90]),
    lambda d: d["chip"].update(cores=10 ** 12),
], ids=["synop-energy", "static-power", "state-bits", "acc-bits", "decay-bits", "weight-exp", "cores"])
def test_numbers_profiles_are_finite_and_within_bounds(tmp_path, edit):
    spec = _profile(project(tmp_path), edit)
    with pytest.raises(NSpecError) as e:
        nspec.compile(str(spec), "loihi")
    assert e.value.codes == ["NS403"]
    d = e.value.diagnostics[0]
    assert d.loc is not None and d.loc.file == str(spec) and d.loc.line == len(HOST.splitlines()) + 2  # the profile line


@pytest.fixture(scope="module")
def loihi_run(tmp_path_factory) -> Path:
    d = project(tmp_path_factory.mktemp("lo"))
    (d / "h.yaml").write_text(HOST)
    assert main(["run", str(d / "h.yaml"), "--target", "loihi", "--duration", "0.02", "-o", str(d / "out"),
                 "--no-plots", "--quiet"]) == 0
    return d / "out"


@pytest.mark.parametrize("key, value", [("steps", -5), ("cores", 0), ("chips", 1.5), ("energy_per_step_nJ", "NaN"),
                                        ("dt", "1e999"), ("mean_power_mW", -1.0), ("profile", "\x1b[2J"),
                                        ("per_step", {"synops": "many"}), ("real_time", "yes")])
def test_numbers_report_checks_cost_json_as_untrusted(loihi_run, tmp_path, capsys, key, value):
    d = tmp_path / "run"
    shutil.copytree(loihi_run, d)
    assert main(["report", str(d)]) == 0
    text = (d / "cost.json").read_text()
    cost = json.loads(text)
    raw = json.dumps({**cost, key: "@V@"}).replace('"@V@"', value if value in ("NaN", "1e999") else json.dumps(value))
    (d / "cost.json").write_text(raw)
    capsys.readouterr()
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert "NS450" in err and key in err and "\x1b" not in err


def test_numbers_cost_json_never_holds_infinity(loihi_run):
    text = (loihi_run / "cost.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    from nspec.targets.loihi import energy

    assert energy.check(json.loads(text)) is None
    with pytest.raises(NSpecError) as e:
        energy.dumps({**json.loads(text), "energy_per_step_nJ": float("inf")})
    assert e.value.codes == ["NS450"]


@pytest.mark.parametrize("ref, why", [("1/0", "infinite"), ("1e308 * 1e308", "infinite"),
                                      ("sqrt(-1 - t)", "NaN everywhere")])
def test_numbers_overlay_refuses_inf_and_all_nan_references(tmp_path, capsys, ref, why):
    spec = project(tmp_path) / "h.yaml"
    spec.write_text(HOST)
    assert main(["run", str(spec), "--duration", "0.01", "-o", str(tmp_path / "out"), "--overlay", f"p={ref}"]) == 1
    err = capsys.readouterr().err
    assert "NS420" in err and why in err and not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- bounds


@pytest.mark.parametrize("every", ["1e300", "9.3e15", "1e20"])
def test_bounds_sample_every_past_int64_is_ns425_at_validate(every):
    with pytest.raises(NSpecError) as e:
        nspec.loads(HOST.replace("synapse: 0.01}", f"synapse: 0.01, sample_every: {every}}}"))
    assert e.value.codes == ["NS425"] and e.value.diagnostics[0].path == "probes.p.sample_every"


def test_bounds_a_probe_without_samples_is_a_note_and_files_are_written(tmp_path, capsys):
    spec = project(tmp_path) / "h.yaml"
    spec.write_text(HOST.replace("synapse: 0.01}", "synapse: 0.01, sample_every: 0.5}"))
    out = tmp_path / "out"
    assert main(["run", str(spec), "--duration", "0.1", "-o", str(out), "--overlay", "p=sin(t)"]) == 0
    assert "probe p recorded no samples" in capsys.readouterr().err
    assert {p.name for p in out.iterdir()} >= {"probes.npz", "p.png", "p_overlay.png"}
    with np.load(out / "probes.npz") as data:
        assert data["p"].shape == (0, 2) and len(data["t"]) == 100


@pytest.mark.parametrize("device", ["cuda:7", "bogus", "meta", "mps"])
def test_bounds_torch_device_option_is_ns431(tmp_path, capsys, device):
    pytest.importorskip("torch")
    import torch

    if device.startswith("cuda") and torch.cuda.device_count() > 7:
        pytest.skip("this machine has a cuda:7")
    spec = project(tmp_path) / "h.yaml"
    spec.write_text(HOST)
    assert main(["run", str(spec), "--target", "torch", "--option", f"device={device}", "--duration", "0.01",
                 "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "NS431" in err and "valid here: cpu" in err and not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- importer fields


def _onnx_case(kind: str) -> bytes:
    conv = helper.make_node("Conv", ["x", "w"], ["y"], kernel_shape=[2, 2], strides=[0, 0])
    pool = helper.make_node("AveragePool", ["x"], ["y"])  # no kernel_shape
    if kind == "stride 0":
        return chain([conv], {"w": np.ones((1, 1, 2, 2))}, ("x", [1, 1, 4, 4]))
    if kind == "missing kernel_shape":
        return chain([pool], {}, ("x", [1, 1, 4, 4]))
    m = onnx.load_from_string(chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))}))
    t = m.graph.initializer[0]
    t.data_type, t.raw_data = TensorProto.STRING, b""
    t.string_data[:] = [b"w"] * 12
    return m.SerializeToString()


@pytest.mark.parametrize("kind, code", [("stride 0", "NS462"), ("missing kernel_shape", "NS462"),
                                        ("string weights", "NS460")])
def test_importer_fields_onnx(tmp_path, kind, code):
    (tmp_path / "m.onnx").write_bytes(_onnx_case(kind))
    codes, text = import_codes(tmp_path / "m.onnx")
    assert codes == [code] and "m.onnx" in text


def _keras_config(edit) -> dict:
    config = {"class_name": "Sequential", "config": {"layers": [
        {"class_name": "InputLayer", "config": {"name": "in", "batch_shape": [None, 6, 6, 1]}},
        {"class_name": "Conv2D", "config": {"name": "conv2d", "filters": 2, "kernel_size": [3, 3],
                                            "strides": [1, 1], "padding": "valid", "activation": "relu"}},
        {"class_name": "Flatten", "config": {"name": "flatten"}},
        {"class_name": "Dense", "config": {"name": "dense", "units": 3, "activation": "linear"}}]}}
    edit(config["config"]["layers"])
    return config


@pytest.mark.parametrize("edit, ok", [
    (lambda la: la[3]["config"].pop("units"), False),
    (lambda la: la[3]["config"].update(units="3"), False),
    (lambda la: la[3]["config"].update(units=2 ** 62), False),
    (lambda la: la[1]["config"].update(strides="1"), False),
    (lambda la: la[1]["config"].update(strides=[0, 1]), False),
    (lambda la: la[1]["config"].pop("kernel_size"), False),
    (lambda la: la[1]["config"].update(kernel_size=3), True),  # an int kernel_size is Keras's shorthand
], ids=["missing-units", "string-units", "huge-units", "string-strides", "zero-stride", "missing-kernel",
        "int-kernel"])
def test_importer_fields_keras(tmp_path, edit, ok):
    from nspec.interchange.keras_import import import_keras

    arrays = {"conv2d": {"0": np.ones((3, 3, 1, 2), np.float32), "1": np.zeros(2, np.float32)},
              "dense": {"0": np.ones((32, 3), np.float32), "1": np.zeros(3, np.float32)}}
    (tmp_path / "m.keras").write_bytes(M.keras_bytes(_keras_config(edit), arrays))
    if ok:
        assert import_keras(str(tmp_path / "m.keras")).layers[0]["kernel"] == 3
        return
    codes, text = import_codes(tmp_path / "m.keras")
    assert codes == ["NS462"] and "layer '" in text and "valid:" in text


@pytest.mark.parametrize("key, value", [("nspec_tau_ref", "abc"), ("nspec_scale", "NaN"), ("nspec_tau_rc", "1e999"),
                                        ("nspec_neuron", "../../x")])
def test_importer_fields_nir_metadata_must_be_numbers(tmp_path, key, value):
    out = tmp_path / "g.nir"
    assert main(["export", str(EXAMPLES / "layers_lif.yaml"), "-o", str(out)]) == 0
    with h5py.File(out, "r+") as f:
        node = next(k for k in f["node/nodes"] if "nspec_neuron" in f[f"node/nodes/{k}"].get("metadata", {}))
        meta = f[f"node/nodes/{node}/metadata"]
        if key in meta:
            del meta[key]
        meta[key] = value
    codes, text = import_codes(out)
    assert codes == ["NS462"] and key in text and "g.nir" in text


# --------------------------------------------------------------------------- the Python API


@pytest.fixture(scope="module", params=["cpu", "ref", "loihi"])
def sim(request):
    s = nspec.compile(nspec.loads(HOST), request.param).simulator()
    yield s
    s.close()


@pytest.mark.parametrize("value", [np.array([1 + 2j, 0]), [1j, 0], complex(1, 0)])
def test_python_api_complex_host_values_are_ns411(sim, value):
    with pytest.raises(NSpecError) as e:
        sim.step({"x": value if not isinstance(value, complex) else [value, value]})
    assert e.value.codes == ["NS411"] and "complex" in str(e.value)


@pytest.mark.parametrize("duration", [float("nan"), -1, 1e12, float("inf"), "1", True])
def test_python_api_run_durations_are_ns406_with_the_step_budget(sim, duration, monkeypatch):
    monkeypatch.delenv("NSPEC_MAX_STEPS", raising=False)  # the default budget (a fuzz pool's worker sets its own)
    with pytest.raises(NSpecError) as e:
        sim.run(duration)
    assert e.value.codes == ["NS406"]
    if duration == 1e12:
        assert "step budget is 10,000,000" in str(e.value)


def test_python_api_run_returns_copies(sim):
    sim.reset()
    out = sim.run(0.01)
    out["p"][:] = 99.0
    out["t"][:] = -1.0
    assert not np.any(sim.data["p"] == 99.0) and np.all(sim.data["t"] > 0)


# --------------------------------------------------------------------------- generated model files


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    p = F.Pool(tmp_path_factory.mktemp("mfuzz"), jobs=1, mem_bytes=1 << 30, limit_s=30, warm=False)
    yield p
    p.close()


def test_generated_model_files_import_or_give_diagnostics(pool):
    cases = [M.gen_model(F.RandomDraw(f"test:{i}")) for i in range(60)]
    outs = [out for _, _, out, _, _ in pool.map([(c, "import") for c in cases], minimize_failures=False)]
    bad = [(o.status, o.detail[:200]) for o in outs if o.status not in ("ok", "rejected")]
    assert not bad
    assert {o.status for o in outs} == {"ok", "rejected"}
