"""Layer ops on torch tensors of shape (B, size), flat channels-last as in the IR (nspec/ir/layers.py).

Kernels stay in the IR's internal layout (HWIO, (in, out)) and are permuted
for torch's NCHW convolution inside the call, so a trained kernel is saved
back without conversion. ``LayerStack`` is one stack's ops as an
``nn.Module`` in rate mode (differentiable rate curves, see neurons.py), used
for training and for rate-mode inference.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ...ir import layers as L
from . import neurons as N


def conv2d(x: torch.Tensor, o: L.Conv2D, kernel: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    H, W, C = o.in_shape
    img = x.reshape(-1, H, W, C).permute(0, 3, 1, 2)
    top, bottom, left, right = o.pads
    if any(o.pads):
        img = F.pad(img, (left, right, top, bottom))
    y = F.conv2d(img, kernel.permute(3, 2, 0, 1), bias, stride=o.strides)
    return y.permute(0, 2, 3, 1).reshape(x.shape[0], -1)


def dense(x: torch.Tensor, kernel: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    y = x @ kernel
    return y + bias if bias is not None else y


def avg_pool2d(x: torch.Tensor, o: L.AvgPool2D) -> torch.Tensor:
    H, W, C = o.in_shape
    img = x.reshape(-1, H, W, C).permute(0, 3, 1, 2)
    y = F.avg_pool2d(img, o.pool, o.strides)
    return y.permute(0, 2, 3, 1).reshape(x.shape[0], -1)


def reshape(x: torch.Tensor, o: L.Reshape) -> torch.Tensor:
    return x[:, list(o.index)] if o.index is not None else x


def neuron_rate(x: torch.Tensor, o: L.LayerNeuron, dt: float, surrogate: bool = False) -> tuple:
    """(y = G(s x) / s, G(s x) in Hz) with G the rate curve of the layer's neuron kind."""
    r = N.rate(o.neuron.kind, o.scale * x, o.neuron.params(), dt, surrogate=surrogate)
    return r / o.scale, r


class LayerStack(torch.nn.Module):
    """The layer ops of one stack, in order, as a rate-mode module: forward(x (B, in)) -> (B, out).

    Parameters are named ``layer{i}_kernel`` / ``layer{i}_bias`` (internal layout); ``rates``
    after a forward holds each neuron layer's G(s x) in Hz, for rate regularisation.
    """

    def __init__(self, ops: list, dt: float, dtype=torch.float32, device="cpu", surrogate: bool = True):
        super().__init__()
        self.layer_ops = list(ops)
        self.dt = dt
        self.surrogate = surrogate
        self.weights = torch.nn.ParameterDict()
        for o in self.layer_ops:
            if isinstance(o, (L.Conv2D, L.Dense)):
                self.weights[f"layer{o.layer}_kernel"] = torch.nn.Parameter(
                    torch.as_tensor(np.array(o.kernel), dtype=dtype, device=device))
                if o.bias is not None:
                    self.weights[f"layer{o.layer}_bias"] = torch.nn.Parameter(
                        torch.as_tensor(np.array(o.bias), dtype=dtype, device=device))
        self.rates: list[torch.Tensor] = []

    def _wb(self, o):
        return self.weights[f"layer{o.layer}_kernel"], self.weights[f"layer{o.layer}_bias"] \
            if f"layer{o.layer}_bias" in self.weights else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.rates = []
        for o in self.layer_ops:
            if isinstance(o, L.Conv2D):
                x = conv2d(x, o, *self._wb(o))
            elif isinstance(o, L.Dense):
                x = dense(x, *self._wb(o))
            elif isinstance(o, L.AvgPool2D):
                x = avg_pool2d(x, o)
            elif isinstance(o, L.Reshape):
                x = reshape(x, o)
            else:
                x, r = neuron_rate(x, o, self.dt, self.surrogate)
                self.rates.append(r)
        return x

    def kernels(self) -> dict[str, "object"]:
        """Weights-file keys (layer{i}.kernel / .bias) -> numpy arrays in the internal layout."""
        return {k.replace("_", "."): v.detach().cpu().double().numpy() for k, v in self.weights.items()}
