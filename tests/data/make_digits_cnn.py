"""Train the plain-ReLU digits CNN of tests/interchange/test_calibration.py in PyTorch and export it to ONNX.

    PYTHONPATH=. python tests/data/make_digits_cnn.py     # writes tests/data/digits_cnn.onnx and digits.npz

scikit-learn's bundled digits set (load_digits: 1797 8x8 images, pixels 0..16, as it gives them), shuffled
with seed 0: 1400 to train, 397 to test. The net, conv 3x3 (8, same) - ReLU - avg pool 2 - conv 3x3 (16,
same) - ReLU - flatten - dense 64 - ReLU - dense 10, is trained with Adam (lr 3e-3, batch 64, 10 epochs,
torch.manual_seed(0), one thread: about a second). digits.npz holds ``x``: the first 500 training images
(the calibration samples, (500, 8, 8, 1), channels-last as the stack takes them), ``test_x`` and ``test_y``
(the 397 test images and labels) and ``torch_accuracy``, PyTorch's accuracy on them.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def data():
    """(train images, train labels, test images, test labels): (n, 8, 8) float32 pixels 0..16, shuffled."""
    from sklearn.datasets import load_digits

    d = load_digits()
    order = np.random.default_rng(0).permutation(len(d.images))
    x, y = d.images[order].astype(np.float32), d.target[order]
    return x[:1400], y[:1400], x[1400:], y[1400:]


def train(epochs: int = 10):
    """The trained net and its test accuracy."""
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(0)
    nn = torch.nn
    xtr, ytr, xte, yte = data()
    net = nn.Sequential(nn.Conv2d(1, 8, 3, padding=1), nn.ReLU(), nn.AvgPool2d(2), nn.Conv2d(8, 16, 3, padding=1),
                        nn.ReLU(), nn.Flatten(), nn.Linear(256, 64), nn.ReLU(), nn.Linear(64, 10))
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    xt, yt = torch.tensor(xtr[:, None]), torch.tensor(ytr)
    for _ in range(epochs):
        order = torch.randperm(len(xt))
        for i in range(0, len(xt), 64):
            b = order[i:i + 64]
            opt.zero_grad()
            nn.functional.cross_entropy(net(xt[b]), yt[b]).backward()
            opt.step()
    with torch.no_grad():
        accuracy = float((net(torch.tensor(xte[:, None])).argmax(1).numpy() == yte).mean())
    return net, accuracy


def export(net, path) -> None:
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch's note on its TorchScript-based exporter
        torch.onnx.export(net, (torch.zeros(1, 1, 8, 8),), str(path), dynamo=False)


def write_data(path, accuracy: float) -> None:
    xtr, _, xte, yte = data()
    np.savez_compressed(path, x=xtr[:500, :, :, None].astype(np.uint8), test_x=xte[:, :, :, None].astype(np.uint8),
                        test_y=yte.astype(np.uint8), torch_accuracy=np.float64(accuracy))


def main() -> int:
    net, accuracy = train()
    export(net, HERE / "digits_cnn.onnx")
    write_data(HERE / "digits.npz", accuracy)
    print(f"wrote {HERE / 'digits_cnn.onnx'} and digits.npz; PyTorch's test accuracy {accuracy:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
