"""Calibrating a stack's scales for Loihi's spiking ReLU (docs/calibration.md), and W115's prediction of the loss.

The net is tests/data/digits_cnn.onnx: a plain-ReLU CNN trained in PyTorch on scikit-learn's digits and
exported with torch.onnx (tests/data/make_digits_cnn.py writes it; the slow test retrains it from scratch).
Tolerances: the issue's acceptance, 3 accuracy points of PyTorch's, on the loihi target; W115's predicted
loss within 25% of the measured one. Rate mode (relu) equals PyTorch's forward to 1e-5
(test_onnx_import.py), so its accuracy is PyTorch's, checked against the script's record.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

import nspec  # noqa: E402
from nspec.calibration import ideal, run_stack, stack_ops  # noqa: E402
from nspec.cli import main  # noqa: E402
from nspec.diagnostics import NSpecError  # noqa: E402
from nspec.ir import layers as L  # noqa: E402
from nspec.lint import Settings, lint_spec  # noqa: E402
from nspec.lint.layer_rules import prediction  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data"
STEPS = 100  # a presentation: 0.1 s at dt = 1 ms, the mean output over it is the answer


@pytest.fixture(scope="module")
def digits():
    return dict(np.load(DATA / "digits.npz"))


def imported(folder: Path, *args: str, onnx: Path = DATA / "digits_cnn.onnx") -> Path:
    shutil.copy(DATA / "digits.npz", folder / "digits.npz")
    spec = folder / "digits.yaml"
    assert main(["import", str(onnx), "-o", str(spec), *args]) == 0
    return spec


def accuracy(spec: Path, x: np.ndarray, y: np.ndarray, target: str, steps: int = STEPS) -> float:
    """Share of samples whose mean output over ``steps`` picks the label (torch: the batch at once, float64)."""
    x = np.asarray(x, float)
    if target == "torch":
        sim = nspec.compile(str(spec), "torch", options={"dtype": "float64", "batch": len(x)}).simulator()
        mean = np.asarray(sim.run(steps * 1e-3, {"x": x})["net"]).mean(1)
    else:
        sim = nspec.compile(str(spec), target).simulator()
        mean = []
        for sample in x:
            sim.reset()
            mean.append(np.asarray(sim.run(steps * 1e-3, {"x": sample})["net"]).mean(0))
    return float(np.mean(np.argmax(mean, 1) == y))


def test_rate_mode_has_pytorchs_accuracy(tmp_path, digits):
    spec = imported(tmp_path)
    assert accuracy(spec, digits["test_x"], digits["test_y"], "torch", steps=1) == digits["torch_accuracy"]


def test_calibrate_writes_the_spec_form_and_each_layers_percentile_fires_at_the_rate(tmp_path, digits):
    spec = imported(tmp_path, "--neuron", "loihi_spiking_relu", "--calibrate", str(tmp_path / "digits.npz"))
    sfr = nspec.load(spec).spec.layers["net"].scale_firing_rates
    assert (sfr.calibrate.file, sfr.calibrate.key, sfr.calibrate.percentile, sfr.calibrate.rate) == \
        ("digits.npz", "x", 99.9, None)
    graph = nspec.compile(str(spec), "ref").graph
    scales = {o.layer: o.scale for o in graph.of_type(L.LayerNeuron)}
    # the activations of each hidden layer in rate mode, read through hidden-layer probes of the relu import
    (tmp_path / "r").mkdir()
    rate = imported(tmp_path / "r")
    text = rate.read_text() + "".join(f"  h{i}: {{of: net.layer{i}}}\n" for i in scales)
    rate.write_text(text)
    sim = nspec.compile(str(rate), "torch", options={"dtype": "float64", "batch": 500}).simulator()
    data = sim.run(1e-3, {"x": digits["x"].astype(float)})
    for i, s in scales.items():
        a = np.asarray(data[f"h{i}"])
        assert s * np.percentile(a[a > 0], 99.9) == pytest.approx(400.0, rel=1e-9)  # 0.4 / dt
    assert len(set(np.round(list(scales.values()), 6))) == len(scales)  # one scale per layer
    assert nspec.compile(str(spec), "ref").graph.of_type(L.LayerNeuron)[0].scale == scales[0]  # deterministic


def test_calibrated_cnn_on_loihi_keeps_pytorchs_accuracy(tmp_path, digits):
    """The first 150 test images (the slow test runs all 397): measured 0.980 on loihi, PyTorch 0.967;
    at the README's uniform scale 400 the chip gives 0.82 on the whole set (W115's test)."""
    x, y = digits["test_x"][:150], digits["test_y"][:150]
    want = accuracy(imported(tmp_path), x, y, "torch", steps=1)
    spec = imported(tmp_path, "--neuron", "loihi_spiking_relu", "--calibrate", str(tmp_path / "digits.npz"))
    got = accuracy(spec, x, y, "loihi")
    assert got >= want - 0.03, (got, want)


def _lint_spec(folder: Path, scale: str) -> Path:
    spec = imported(folder, "--neuron", "loihi_spiking_relu", "--scale-firing-rates", scale)
    text = spec.read_text().replace("    stack:\n", "    lint: {data: {file: digits.npz, key: test_x}, labels: test_y}\n"
                                    "    stack:\n")
    # the first layer on the host, where W115's prediction (the chip's rate curve) was measured: the chip taking
    # the 0-16 pixels as on/off spikes within layer_input_range 1 clips them (a loss W115 does not model)
    spec.write_text(text + "targets:\n  loihi: {on_host: [net.layer0]}\n")
    return spec


def _predicted_loss(spec: Path, digits) -> tuple[float, list]:
    ls = nspec.load(spec)
    found = [d for d in lint_spec(ls, Settings()) if d.code == "W115"]
    graph = nspec.compile(str(spec), "ref").graph
    ops = stack_ops(graph.ops, "net")
    kinds = {o.name: o.neuron.kind for o in ops if isinstance(o, L.LayerNeuron)}
    p = prediction(ops, digits["test_x"].reshape(len(digits["test_x"]), -1).astype(float), graph.dt, kinds,
                   digits["test_y"])
    return p["accuracy"][0] - p["accuracy"][1], found


def test_w115_predicts_the_loss_of_a_uniform_scale_within_25_percent(tmp_path, digits):
    """Scale 400: predicted 0.179 (the rate curve: 0.791 against the model's 0.970); measured 0.149 on the
    torch target (spiking, 0.1 s a sample) and 0.146 on loihi (the slow test). Spike trains dither the
    curve's steps, so the measured loss is a little below the curve's."""
    spec = _lint_spec(tmp_path, "400")
    loss, found = _predicted_loss(spec, digits)
    assert len(found) == 1 and "loss of 0.179" in found[0].message
    assert found[0].loc.line == next(i for i, line in enumerate(spec.read_text().splitlines(), 1)
                                     if "scale_firing_rates" in line)
    x, y = digits["test_x"], digits["test_y"]
    measured = digits["torch_accuracy"] - accuracy(spec, x, y, "torch")
    assert abs(loss - measured) <= 0.25 * measured, (loss, measured)


def test_w115_is_quiet_on_the_calibrated_stack(tmp_path, digits):
    spec = imported(tmp_path, "--neuron", "loihi_spiking_relu", "--calibrate", str(tmp_path / "digits.npz"))
    spec.write_text(spec.read_text().replace("    stack:\n", "    lint: {data: {file: digits.npz, key: test_x}, "
                                             "labels: test_y}\n    stack:\n"))
    # W113, the chip-cost note, speaks for the loihi options the import wrote (the samples' input range)
    assert [d.code for d in lint_spec(nspec.load(spec), Settings())] == ["W113"]
    assert "layer_input_range: 16" in spec.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("scale", ["200", "400", "1000"])
def test_w115_prediction_against_loihi(tmp_path, digits, scale):
    """Measured on loihi (397 images, 0.1 s each): losses 0.028, 0.146, 0.330; predicted 0.030, 0.179, 0.308."""
    spec = _lint_spec(tmp_path, scale)
    loss, _ = _predicted_loss(spec, digits)
    measured = digits["torch_accuracy"] - accuracy(spec, digits["test_x"], digits["test_y"], "loihi")
    assert abs(loss - measured) <= 0.25 * measured, (loss, measured)


@pytest.mark.slow
def test_trained_exported_imported_calibrated_on_loihi_within_3_points(tmp_path):
    """From scratch: train in PyTorch (seeded, about a second), export with torch.onnx, import with
    --neuron loihi_spiking_relu --calibrate, run every test image on loihi (measured: 0.977 against 0.970)."""
    pytest.importorskip("sklearn")
    import sys

    sys.path.insert(0, str(DATA))
    import make_digits_cnn as make

    net, want = make.train()
    make.export(net, tmp_path / "net.onnx")
    make.write_data(tmp_path / "digits.npz", want)
    d = dict(np.load(tmp_path / "digits.npz"))
    spec = tmp_path / "net.yaml"
    assert main(["import", str(tmp_path / "net.onnx"), "-o", str(spec), "--neuron", "loihi_spiking_relu",
                 "--calibrate", str(tmp_path / "digits.npz")]) == 0
    got = accuracy(spec, d["test_x"], d["test_y"], "loihi")
    assert got >= want - 0.03, (got, want)
    uniform = tmp_path / "uniform.yaml"
    assert main(["import", str(tmp_path / "net.onnx"), "-o", str(uniform), "--neuron", "loihi_spiking_relu",
                 "--scale-firing-rates", "400"]) == 0
    assert accuracy(uniform, d["test_x"], d["test_y"], "loihi") < want - 0.10  # what calibration repairs


def test_calibration_problems_are_located(tmp_path, digits):
    spec = imported(tmp_path, "--neuron", "loihi_spiking_relu", "--calibrate", str(tmp_path / "digits.npz"))
    text = spec.read_text()
    line = next(i for i, s in enumerate(text.splitlines(), 1) if "key: x" in s)
    for bad, code in ((text.replace("key: x", "key: nope"), "NS210"),      # no such array
                      (text.replace("key: x", "key: test_y"), "NS210"),    # not the stack's input shape
                      (text.replace("key: x", "key: x\n        rate: 1000"), "NS207")):  # saturates at 1/dt
        spec.write_text(bad)
        with pytest.raises(NSpecError) as e:
            nspec.load(spec)
        assert e.value.codes == [code]
        assert e.value.diagnostics[0].loc.line in (line, line + 1)
    spec.write_text(text.replace("file: digits.npz", "file: ../outside.npz"))
    with pytest.raises(NSpecError) as e:
        nspec.load(spec)
    assert e.value.codes == ["NS125"]


def test_lint_labels_must_fit_the_samples(tmp_path):
    spec = _lint_spec(tmp_path, "400")
    text = spec.read_text()
    for bad in (text.replace("labels: test_y", "labels: x"), text.replace("key: test_x", "key: x")):
        spec.write_text(bad)  # labels of another shape; 397 labels for 500 samples
        with pytest.raises(NSpecError) as e:
            nspec.load(spec)
        assert e.value.codes == ["NS210"]


def test_the_calibration_counts_in_the_memory_budget(tmp_path):
    from nspec import budget

    spec = imported(tmp_path, "--neuron", "loihi_spiking_relu", "--calibrate", str(tmp_path / "digits.npz"))
    ls = nspec.load(spec)
    est = budget.estimate_spec(ls)
    part = next(b for b, path, _ in est.transient if path == ("layers", "net", "scale_firing_rates"))
    assert part == 2 * 500 * (64 + 512 + 128 + 256 + 256 + 64 + 10) * 8  # samples x every layer's values, twice
    (found,) = budget.check_spec(ls, budget.Budget(memory=budget.BASE_BYTES + part // 2))
    assert found.code == "NS405" and found.path == "layers.net.scale_firing_rates"


def test_calibration_refuses_neurons_whose_output_depends_on_the_scale(tmp_path):
    spec = imported(tmp_path, "--neuron", "lif", "--calibrate", str(tmp_path / "digits.npz"))
    with pytest.raises(NSpecError) as e:
        nspec.compile(str(spec), "ref")
    assert e.value.codes == ["NS304"] and "lif" in str(e.value)


def test_a_scale_list_gives_each_neuron_layer_its_scale(tmp_path):
    spec = imported(tmp_path, "--neuron", "loihi_spiking_relu")
    text = spec.read_text().replace("    bias: true\n", "    scale_firing_rates: [10, 20, 30]\n    bias: true\n")
    spec.write_text(text)
    graph = nspec.compile(str(spec), "ref").graph
    assert [o.scale for o in graph.of_type(L.LayerNeuron)] == [10.0, 20.0, 30.0]
    spec.write_text(text.replace("[10, 20, 30]", "[10, 20]"))
    with pytest.raises(NSpecError) as e:
        nspec.load(spec)
    assert e.value.codes == ["NS212"]


def test_import_takes_either_a_scale_or_calibration_data(tmp_path):
    shutil.copy(DATA / "digits.npz", tmp_path / "digits.npz")
    with pytest.raises(SystemExit) as e:
        main(["import", str(DATA / "digits_cnn.onnx"), "-o", str(tmp_path / "s.yaml"), "--calibrate",
              str(tmp_path / "digits.npz"), "--scale-firing-rates", "400"])
    assert e.value.code == 2 and not (tmp_path / "s.yaml").exists()


def test_the_rate_curve_run_is_the_rate_mode_run(tmp_path, digits):
    """run_stack through the model's curves is what the ref target computes in rate mode."""
    spec = imported(tmp_path)
    graph = nspec.compile(str(spec), "ref").graph
    x = digits["test_x"][:5].astype(float)
    want, _ = run_stack(stack_ops(graph.ops, "net"), x.reshape(5, -1), ideal)
    sim = nspec.compile(str(spec), "ref").simulator()
    got = [np.asarray(sim.run(1e-3, {"x": s})["net"])[-1] for s in x]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
