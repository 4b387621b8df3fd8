"""ONNX import: PyTorch nets exported with torch.onnx.export come in as layer stacks that compute what PyTorch does.

Tolerances: rate mode (``relu``) runs the same arithmetic in float64 on weights PyTorch stored in float32, fed
the float32 image: equal to PyTorch's float64 forward of those weights to 1e-5 (measured: ~1e-7). Spiking
(``loihi_spiking_relu``, scale 400) is compared with the same net through the kind's own rate curve
(Loihi's: 1/(dt ceil(1/(J dt))) at J = 400 u, over 400) on the targets that run it, which must give the
same spikes (cpu, torch and loihi's host side run the layers with the same kernels).
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

import nspec  # noqa: E402
from nspec.cli import main  # noqa: E402
from nspec.diagnostics import NSpecError  # noqa: E402
from nspec.kinds.layers.flatten import file_order  # noqa: E402

ROVER_WEIGHTS = "specs/rover/vision.npz"


def rover_net(trained: bool = True) -> "torch.nn.Module":
    """The rover vision architecture in PyTorch (1x1 conv 3, 10x10/5 conv 16, dense 200, 100, 2; ReLU, no
    biases), with the trained weights of specs/rover/vision.npz moved into PyTorch's layout."""
    nn = torch.nn
    net = nn.Sequential(nn.Conv2d(3, 3, 1, bias=False), nn.ReLU(), nn.Conv2d(3, 16, 10, stride=5, bias=False),
                        nn.ReLU(), nn.Flatten(), nn.Linear(1920, 200, bias=False), nn.ReLU(),
                        nn.Linear(200, 100, bias=False), nn.ReLU(), nn.Linear(100, 2, bias=False))
    w = dict(np.load(ROVER_WEIGHTS))
    with torch.no_grad():
        net[0].weight[:] = torch.tensor(w["layer0.kernel"].transpose(3, 2, 0, 1))
        net[2].weight[:] = torch.tensor(w["layer1.kernel"].transpose(3, 2, 0, 1))
        net[5].weight[:] = torch.tensor(w["layer3.kernel"][np.argsort(file_order((5, 24, 16), "channels_first"))].T)
        net[7].weight[:] = torch.tensor(w["layer4.kernel"].T)
        net[9].weight[:] = torch.tensor(w["layer5.kernel"].T)
    return net


def small_net() -> "torch.nn.Module":
    """A small net with every op the importer maps: conv with bias, same padding, pooling, Gemm with bias."""
    torch.manual_seed(0)
    nn = torch.nn
    return nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.ReLU(), nn.AvgPool2d(2), nn.Conv2d(4, 6, 2, stride=2),
                         nn.ReLU(), nn.Flatten(), nn.Linear(24, 10), nn.ReLU(), nn.Linear(10, 2))


def images(n: int, h: int, w: int, seed: int = 0) -> np.ndarray:
    """(n, h, w, 3) frames: a grey floor with a red blob somewhere, float32-exact."""
    rng = np.random.default_rng(seed)
    out = np.full((n, h, w, 3), 0.4) + rng.uniform(-0.05, 0.05, (n, h, w, 3))
    for k in range(n):
        r, c = rng.integers(0, h - 4), rng.integers(0, w - 6)
        out[k, r:r + 4, c:c + 6] = [0.9, 0.1, 0.1]
    return out.astype(np.float32).astype(np.float64)


def export(net, shape, path) -> None:
    torch.onnx.export(net, (torch.zeros(1, *shape),), str(path), dynamo=False)


def reference(net, frames: np.ndarray) -> np.ndarray:
    x = torch.tensor(frames.transpose(0, 3, 1, 2))
    with torch.no_grad():
        return net.double()(x).numpy()


def run(spec, frames: np.ndarray, target: str = "cpu", repeat: int = 1) -> np.ndarray:
    """The stack's output for each frame (held ``repeat`` steps); torch in float64, as cpu."""
    options = {"dtype": "float64"} if target == "torch" else None
    sim = nspec.compile(str(spec), target, options=options).simulator()
    for f in frames:
        for _ in range(repeat):
            sim.step({"x": f})
    return np.asarray(sim.data["net"]).reshape(len(frames) * repeat, -1)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_rover_vision_from_pytorch_runs_at_pytorchs_output_in_rate_mode(tmp_path):
    net = rover_net()
    export(net, (3, 32, 128), tmp_path / "vision.onnx")
    assert main(["import", str(tmp_path / "vision.onnx"), "-o", str(tmp_path / "vision.yaml")]) == 0
    ls = nspec.load(tmp_path / "vision.yaml")
    stack = ls.spec.layers["net"]
    assert [la.type for la in stack.stack] == ["conv2d", "conv2d", "flatten", "dense", "dense", "dense"]
    assert stack.layout == "channels_first" and not stack.bias and stack.stack[-1].neuron is None
    frames = images(3, 32, 128)
    want = reference(net, frames)
    got = run(tmp_path / "vision.yaml", frames)
    assert np.abs(want).max() > 0.1  # the trained net answers these frames
    np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


def loihi_rate_forward(net, frames: np.ndarray, scale: float, dt: float = 0.001) -> np.ndarray:
    """The net with each ReLU replaced by Loihi's spiking-ReLU rate curve G(s u) / s."""
    def g(u):
        j = scale * u
        safe = np.where(j > 0, j, 1.0)
        return np.where(j > 0, 1.0 / (dt * np.ceil(1.0 / (safe * dt))), 0.0) / scale

    x = torch.tensor(frames.transpose(0, 3, 1, 2))
    with torch.no_grad():
        for m in net.double():
            x = torch.tensor(g(x.numpy())) if isinstance(m, torch.nn.ReLU) else m(x)
    return x.numpy()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("net_fn, shape, steps, tol", [
    pytest.param(small_net, (3, 8, 8), 300, 0.05, id="small"),
    pytest.param(rover_net, (3, 32, 128), 400, 0.04, id="rover", marks=pytest.mark.slow)])
def test_imported_stack_runs_spiking_on_cpu_torch_and_loihi(tmp_path, net_fn, shape, steps, tol):
    """Spiking, the mean output after 100 steps lies within ``tol`` of the net through the neuron's rate
    curve: for the small net 5% of its largest output; for the rover net 0.04 in its output units, where
    (x, y) / pi spans about +-1. Over the 0.3 s averaged, each neuron's rate is known to one spike,
    3.3 Hz, 0.008 after the scale of 400; through the readout's 100 weights (|w| < 0.3) that is
    ~0.014 (measured 0.016): 0.04 is about 3 sigma. cpu and torch (float64) give the same spikes; loihi
    runs the stack's layers after the first on the chip, in fixed point, so its spikes differ and only
    the bound holds for it."""
    net = net_fn()
    export(net, shape, tmp_path / "m.onnx")
    assert main(["import", str(tmp_path / "m.onnx"), "-o", str(tmp_path / "m.yaml"),
                 "--neuron", "loihi_spiking_relu", "--scale-firing-rates", "400"]) == 0
    # the first layer on the host, as the paper places the rover's: with the chip taking the pixels as on/off
    # spikes (the default now) the rover net is 0.17 off, over this bound (an open question of input coding)
    spec = tmp_path / "m.yaml"
    spec.write_text(spec.read_text() + "targets:\n  loihi: {on_host: [net.layer0]}\n")
    frame = images(1, shape[1], shape[2])
    want = loihi_rate_forward(net, frame, 400)[0]
    outs = {t: run(tmp_path / "m.yaml", frame, t, repeat=steps) for t in ("cpu", "torch", "loihi")}
    bound = tol * np.abs(want).max() if net_fn is small_net else tol
    for t, y in outs.items():
        err = np.abs(y[100:].mean(0) - want).max()
        assert err < bound, (t, y[100:].mean(0), want)
    np.testing.assert_allclose(outs["torch"], outs["cpu"], atol=1e-9)
    assert np.abs(outs["loihi"] - outs["cpu"]).max() > 0  # on the chip, not the cpu's stack on the host


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_small_net_with_biases_padding_and_pooling_matches_pytorch(tmp_path):
    net = small_net()
    export(net, (3, 8, 8), tmp_path / "small.onnx")
    assert main(["import", str(tmp_path / "small.onnx"), "-o", str(tmp_path / "small.yaml")]) == 0
    stack = nspec.load(tmp_path / "small.yaml").spec.layers["net"]
    assert [la.type for la in stack.stack] == ["conv2d", "avg_pool2d", "conv2d", "flatten", "dense", "dense"]
    assert stack.stack[0].padding == "same" and stack.bias
    frames = images(4, 8, 8)
    np.testing.assert_allclose(run(tmp_path / "small.yaml", frames), reference(net, frames), atol=1e-5, rtol=0)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_into_adds_the_stack_to_a_spec_keeping_its_text(tmp_path):
    net = small_net()
    export(net, (3, 8, 8), tmp_path / "small.onnx")
    spec = tmp_path / "robot.yaml"
    spec.write_text("nspec: 1\nname: robot\n# the camera, as the host gives it\ninputs:\n  cam: {host: [8, 8, 3]}\n"
                    "  other: {host: 3}\nprobes:\n  other: {of: other}\n")
    assert main(["import", str(tmp_path / "small.onnx"), "--layers", "vision", "--into", str(spec)]) == 0
    text = spec.read_text()
    assert "# the camera, as the host gives it" in text and (tmp_path / "vision.npz").is_file()
    ls = nspec.load(spec)
    assert ls.spec.layers["vision"].input == "cam"  # the one source of the model's input size
    # a second import under the same name is refused, and nothing changes
    assert main(["import", str(tmp_path / "small.onnx"), "--layers", "vision", "--into", str(spec)]) == 1
    assert spec.read_text() == text


def _chain(nodes, inits, inp=("x", [1, 4]), out="y"):
    from onnx import TensorProto, helper, numpy_helper

    graph = helper.make_graph(
        nodes, "g", [helper.make_tensor_value_info(inp[0], TensorProto.FLOAT, inp[1])],
        [helper.make_tensor_value_info(out, TensorProto.FLOAT, None)],
        [numpy_helper.from_array(np.asarray(v, np.float32), k) for k, v in inits.items()])
    return helper.make_model(graph)


def _import_codes(tmp_path, model_bytes: bytes) -> list[str]:
    f = tmp_path / "m.onnx"
    f.write_bytes(model_bytes)
    from nspec.interchange.onnx_import import import_onnx

    with pytest.raises(NSpecError) as e:
        import_onnx(str(f))
    return e.value.codes, str(e.value)


def test_unsupported_op_is_ns461_naming_the_node(tmp_path):
    from onnx import helper

    m = _chain([helper.make_node("MatMul", ["x", "w"], ["h"], name="fc1"),
                helper.make_node("Sigmoid", ["h"], ["y"], name="squash")], {"w": np.ones((4, 3))})
    codes, text = _import_codes(tmp_path, m.SerializeToString())
    assert codes == ["NS461"] and "'squash' (Sigmoid)" in text


def test_a_branching_graph_is_ns463(tmp_path):
    from onnx import helper

    m = _chain([helper.make_node("MatMul", ["x", "w"], ["h"]), helper.make_node("Relu", ["x"], ["y"])],
               {"w": np.ones((4, 4))})
    assert _import_codes(tmp_path, m.SerializeToString())[0] == ["NS463"]


def test_hostile_files_are_diagnostics_not_crashes(tmp_path):
    from onnx import helper

    assert _import_codes(tmp_path, b"\x00\xff not a model" * 10)[0] == ["NS460"]
    m = _chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))})
    w = m.graph.initializer[0]
    w.dims[:] = [4, 2 ** 40]  # declares a terabyte, holds 48 bytes
    assert _import_codes(tmp_path, m.SerializeToString())[0] == ["NS460"]
    w.dims[:] = [4, 3]
    w.data_location = 1  # external data: another file, never read
    assert _import_codes(tmp_path, m.SerializeToString())[0] == ["NS460"]


def test_import_never_replaces_a_file_nspec_did_not_write(tmp_path):
    from onnx import helper

    m = _chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))})
    (tmp_path / "m.onnx").write_bytes(m.SerializeToString())
    mine = tmp_path / "notes.yaml"
    mine.write_text("my own notes\n")
    assert main(["import", str(tmp_path / "m.onnx"), "-o", str(mine)]) == 1
    assert mine.read_text() == "my own notes\n" and not (tmp_path / "notes_net.npz").exists()
    assert main(["import", str(tmp_path / "m.onnx"), "-o", str(tmp_path / "m.yaml")]) == 0
    assert main(["import", str(tmp_path / "m.onnx"), "-o", str(tmp_path / "m.yaml")]) == 0  # its own: replaced


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_into_a_spec_that_has_layers_adds_beside_them(tmp_path):
    net = small_net()
    export(net, (3, 8, 8), tmp_path / "small.onnx")
    spec = tmp_path / "two.yaml"
    spec.write_text("nspec: 1\nname: two\ninputs:\n  cam: {host: [8, 8, 3]}\nlayers:\n  # the first stack\n"
                    "  first:\n    input: cam\n    stack:\n      - {type: flatten}\n      - {type: dense, units: 3}\n")
    assert main(["import", str(tmp_path / "small.onnx"), "--layers", "second", "--into", str(spec),
                 "--input", "cam"]) == 0
    ls = nspec.load(spec)
    assert list(ls.spec.layers) == ["second", "first"] and "# the first stack" in spec.read_text()
    frames = images(2, 8, 8)
    spec.write_text(spec.read_text() + "probes:\n  second: {of: second}\n")
    sim = nspec.compile(str(spec), "cpu").simulator()
    for f in frames:
        sim.step({"cam": f})
    np.testing.assert_allclose(np.asarray(sim.data["second"]), reference(net, frames), atol=1e-5, rtol=0)


def test_into_needs_the_input_named_when_several_fit(tmp_path, capsys):
    from onnx import helper

    m = _chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))})
    (tmp_path / "m.onnx").write_bytes(m.SerializeToString())
    spec = tmp_path / "s.yaml"
    spec.write_text("nspec: 1\nname: s\ninputs:\n  a: {host: 4}\n  b: {host: 4}\n")
    assert main(["import", str(tmp_path / "m.onnx"), "--into", str(spec)]) == 1
    assert "NS464" in capsys.readouterr().err and not (tmp_path / "net.npz").exists()
    assert main(["import", str(tmp_path / "m.onnx"), "--into", str(spec), "--input", "b"]) == 0
    assert nspec.load(spec).spec.layers["net"].input == "b"


@pytest.mark.filterwarnings("ignore")
def test_the_dynamo_exporter_and_its_external_weights_file(tmp_path):
    """torch.onnx.export's default (dynamo) exporter keeps the weights in model.onnx.data beside the model."""
    pytest.importorskip("onnxscript")
    net = small_net()
    torch.onnx.export(net, (torch.zeros(1, 3, 8, 8),), str(tmp_path / "d.onnx"), dynamo=True)
    assert main(["import", str(tmp_path / "d.onnx"), "-o", str(tmp_path / "d.yaml")]) == 0
    frames = images(2, 8, 8)
    np.testing.assert_allclose(run(tmp_path / "d.yaml", frames), reference(net, frames), atol=1e-5, rtol=0)


def test_external_data_is_read_only_beside_the_model(tmp_path):
    from onnx import helper

    (tmp_path / "secret.bin").write_bytes(np.ones(12, np.float32).tobytes())
    (tmp_path / "models").mkdir()
    m = _chain([helper.make_node("MatMul", ["x", "w"], ["y"])], {"w": np.ones((4, 3))})
    w = m.graph.initializer[0]
    w.ClearField("raw_data")
    w.data_location = 1
    for where in ("../secret.bin", str(tmp_path / "secret.bin")):
        del w.external_data[:]
        w.external_data.add(key="location", value=where)
        f = tmp_path / "models" / "m.onnx"
        f.write_bytes(m.SerializeToString())
        from nspec.interchange.onnx_import import import_onnx

        with pytest.raises(NSpecError) as e:
            import_onnx(str(f))
        assert e.value.codes == ["NS460"], where
    (tmp_path / "models" / "w.bin").write_bytes(np.ones(8, np.float32).tobytes())  # 8 of the 12 values
    del w.external_data[:]
    w.external_data.add(key="location", value="w.bin")
    (tmp_path / "models" / "m.onnx").write_bytes(m.SerializeToString())
    with pytest.raises(NSpecError) as e:
        import_onnx(str(tmp_path / "models" / "m.onnx"))
    assert e.value.codes == ["NS460"]
