"""Training a layer stack in rate mode, then running the same weights spiking.

Task: locate a red blob in a 16x32 RGB image (synthetic, made here). conv 1x1 (3) ->
conv 4x4 stride 2 (8) -> flatten -> dense 64 -> dense 2, loihi_spiking_relu, scale 400,
no biases; 1000 training images, 12 epochs, RMSprop lr 2e-3, batch 64.

Measured (2 cores, torch 2.13 CPU, 1 thread): held-out RMSE 0.054 in rate mode; spiking on
`cpu` (each image shown 150 ms, output averaged over the last 100 ms) 0.068, i.e. a loss of
accuracy of +0.014 RMSE (spiking vs rate predictions differ by 0.042 RMSE). Asserted: rate
< 0.08, spiking < 0.10, spiking - rate < 0.04. `loihi`: to be measured when the loihi target
runs layers (another engineer's work). torch spiking (batched, float64) gives the cpu's
spiking outputs to 1e-6.
"""

import numpy as np
import pytest

import nspec
from nspec.cli import main

torch = pytest.importorskip("torch")
from nspec.targets.torch.engine import Simulator as TorchSimulator  # noqa: E402
from nspec.targets.torch.train import train  # noqa: E402

pytestmark = pytest.mark.torch
torch.set_num_threads(1)

H, W = 16, 32
SPEC = """
nspec: 1
name: blob
dt: 0.001
seed: 0
inputs:
  image: {host: [16, 32, 3]}
layers:
  vision:
    input: image
    weights: vision.npz
    layout: LAYOUT
    neuron: {type: loihi_spiking_relu}
    scale_firing_rates: 400
    bias: false
    stack:
      - {type: conv2d, filters: 3, kernel: 1}
      - {type: conv2d, filters: 8, kernel: 4, strides: 2}
      - {type: flatten}
      - {type: dense, units: 64}
      - {type: dense, units: 2, neuron: null}
outputs:
  xy: {dimensions: 2}
connections:
  - {from: vision, to: xy, synapse: null}
probes:
  xy: {of: vision}
"""


def images(n: int, seed: int):
    """(n, 16, 32, 3) images in [0, 1]: a red Gaussian blob (sigma 1.5 px) on a dim noisy background;
    targets (n, 2): the blob centre scaled to [-1, 1]."""
    rng = np.random.default_rng(seed)
    cx, cy = rng.uniform(2, W - 2, n), rng.uniform(2, H - 2, n)
    yy, xx = np.mgrid[0:H, 0:W]
    blob = np.exp(-((xx[None] - cx[:, None, None]) ** 2 + (yy[None] - cy[:, None, None]) ** 2) / (2 * 1.5**2))
    img = 0.1 + 0.05 * rng.standard_normal((n, H, W, 3))
    img[..., 0] += 0.9 * blob
    img[..., 1:] += 0.2 * blob[..., None]
    return np.clip(img, 0, 1), np.stack([2 * cx / W - 1, 2 * cy / H - 1], axis=1)


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("blob")
    (d / "blob.yaml").write_text(SPEC.replace("LAYOUT", "channels_last"))
    x, y = images(1000, 0)
    xv, yv = images(200, 1)
    np.savez(d / "data.npz", x=x, y=y, x_val=xv, y_val=yv)
    r = train(str(d / "blob.yaml"), str(d / "data.npz"), 12, lr=2e-3, progress=False)
    return d, r, xv, yv


def test_trains_in_rate_mode(trained):
    d, r, xv, yv = trained
    assert (d / "vision.npz").is_file() and r.plot is not None and r.plot.is_file()
    with np.load(d / "vision.npz") as w:
        assert {k: w[k].shape for k in w.files} == {"layer0.kernel": (1, 1, 3, 3), "layer1.kernel": (4, 4, 3, 8),
                                                   "layer3.kernel": (840, 64), "layer4.kernel": (64, 2)}
    assert r.val_rmse[-1] < 0.08 and r.val_rmse[-1] < 0.5 * r.val_rmse[0]
    assert set(r.rates) == {"vision:layer0:neuron", "vision:layer1:neuron", "vision:layer3:neuron"}


def test_same_weights_run_spiking_on_cpu_with_a_stated_loss(trained):
    d, r, xv, yv = trained
    art = nspec.compile(d / "blob.yaml")
    n = 50
    spiking = []
    for i in range(n):
        data = art.simulator().run(0.15, inputs={"image": xv[i].ravel()})
        spiking.append(data["xy"][50:].mean(axis=0))
    spiking = np.array(spiking)
    rate_sim = TorchSimulator(art.graph, batch=n, dtype="float64", layer_mode="rate")
    rate = rate_sim.step({"image": xv[:n].reshape(n, -1)})["xy"]
    assert rmse(rate, yv[:n]) < 0.08
    assert rmse(spiking, yv[:n]) < 0.10
    assert rmse(spiking, yv[:n]) - rmse(rate, yv[:n]) < 0.04
    # the torch target, spiking and batched over the images, gives the cpu's spiking outputs
    tsim = TorchSimulator(art.graph, batch=n, dtype="float64")
    batched = tsim.run(0.15, inputs={"image": xv[:n].reshape(n, -1)})["xy"][:, 50:].mean(axis=1)
    np.testing.assert_allclose(batched, spiking, atol=1e-6)


def test_cli_train_writes_channels_first_weights_and_run_reports_rates(tmp_path, capsys):
    (tmp_path / "blob.yaml").write_text(SPEC.replace("LAYOUT", "channels_first"))
    x, y = images(200, 2)
    np.savez(tmp_path / "data.npz", x=x, y=y)
    code = main(["train", str(tmp_path / "blob.yaml"), "--data", str(tmp_path / "data.npz"), "--epochs", "2",
                 "--optimizer", "adam", "--rate-reg", "150", "--quiet", "--threads", "1"])
    out = capsys.readouterr().out
    assert code == 0 and "held-out RMSE" in out and "mean rate vision:layer0:neuron" in out
    with np.load(tmp_path / "vision.npz") as w:
        assert w["layer1.kernel"].shape == (8, 3, 4, 4) and w["layer3.kernel"].shape == (64, 840)  # OIHW, (out, in)
    assert (tmp_path / "vision_loss.png").is_file()
    assert main(["run", str(tmp_path / "blob.yaml"), "--duration", "0.05", "--no-plots", "--quiet",
                 "-o", str(tmp_path / "out")]) == 0
    assert "mean firing rate per layer: vision:layer0:neuron" in capsys.readouterr().out


def test_bad_training_data_is_a_diagnostic(tmp_path):
    (tmp_path / "blob.yaml").write_text(SPEC.replace("LAYOUT", "channels_last"))
    np.savez(tmp_path / "data.npz", x=np.zeros((10, 5)), y=np.zeros((10, 2)))
    with pytest.raises(nspec.NSpecError) as e:
        train(str(tmp_path / "blob.yaml"), str(tmp_path / "data.npz"), 1, progress=False)
    assert e.value.codes == ["NS303"]
