"""Layer ops on torch tensors of shape (B, size), flat channels-last as in the IR (nspec/ir/layers.py).

``LAYER_KERNELS`` maps each IR op class name to ``f(x, o, kernel, bias) -> y``
(kernel and bias None for an op without weights); an op with no entry is a
KeyError when a stack or an engine is planned, never run as something else.
LayerNeuron's entry is its rate curve (rate mode); the engine steps spiking
neurons itself (they have state). Kernels stay in the IR's internal layout
(HWIO, (in, out)) and are permuted for torch's NCHW convolution inside the
call, so a trained kernel is saved back without conversion. ``LayerStack``
is one stack's ops as an ``nn.Module`` in rate mode (differentiable rate
curves, see neurons.py), used for training and for rate-mode inference.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ...ir import layers as L
from ...kinds import Table
from . import neurons as N

LAYER_KERNELS: Table = Table("layer op", "torch")


def conv2d(x: torch.Tensor, o, kernel: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    H, W, C = o.in_shape
    img = x.reshape(-1, H, W, C).permute(0, 3, 1, 2)
    top, bottom, left, right = o.pads
    if any(o.pads):
        img = F.pad(img, (left, right, top, bottom))
    y = F.conv2d(img, kernel.permute(3, 2, 0, 1), bias, stride=o.strides)
    return y.permute(0, 2, 3, 1).reshape(x.shape[0], -1)


def conv1d(x: torch.Tensor, o, kernel: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    L, C = o.in_shape
    seq = x.reshape(-1, L, C).permute(0, 2, 1)
    if any(o.pads):
        seq = F.pad(seq, o.pads)
    y = F.conv1d(seq, kernel.permute(2, 1, 0), bias, stride=o.stride)
    return y.permute(0, 2, 1).reshape(x.shape[0], -1)


def dense(x: torch.Tensor, o, kernel: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    y = x @ kernel
    return y + bias if bias is not None else y


def avg_pool2d(x: torch.Tensor, o, kernel=None, bias=None) -> torch.Tensor:
    H, W, C = o.in_shape
    img = x.reshape(-1, H, W, C).permute(0, 3, 1, 2)
    y = F.avg_pool2d(img, o.pool, o.strides)
    return y.permute(0, 2, 3, 1).reshape(x.shape[0], -1)


def reshape(x: torch.Tensor, o: L.Reshape, kernel=None, bias=None) -> torch.Tensor:
    return x[:, list(o.index)] if o.index is not None else x


def neuron_rate(x: torch.Tensor, o: L.LayerNeuron, dt: float, surrogate: bool = False) -> tuple:
    """(y = G(s x) / s, G(s x) in Hz) with G the rate curve of the layer's neuron kind."""
    r = N.rate(o.neuron.kind, o.scale * x, o.neuron.params(), dt, surrogate=surrogate)
    return r / o.scale, r


LAYER_KERNELS.register("Conv2D", conv2d)
LAYER_KERNELS.register("Conv1D", conv1d)
LAYER_KERNELS.register("Dense", dense)
LAYER_KERNELS.register("AvgPool2D", avg_pool2d)
LAYER_KERNELS.register("Reshape", reshape)
LAYER_KERNELS.register("LayerNeuron", neuron_rate)  # (x, o, dt, surrogate) -> (y, rate)


class LayerStack(torch.nn.Module):
    """The layer ops of one stack, in order, as a rate-mode module: forward(x (B, in)) -> (B, out).

    Parameters are named ``layer{i}_kernel`` / ``layer{i}_bias`` (internal layout); ``rates``
    after a forward holds each neuron layer's G(s x) in Hz, for rate regularisation.
    """

    def __init__(self, ops: list, dt: float, dtype=torch.float32, device="cpu", surrogate: bool = True):
        super().__init__()
        self.layer_ops = list(ops)
        self.fns = [LAYER_KERNELS[type(o).__name__] for o in self.layer_ops]  # planned: KeyError for an unknown op
        self.dt = dt
        self.surrogate = surrogate
        self.weights = torch.nn.ParameterDict()
        for o in self.layer_ops:
            if isinstance(o, L.WeightedLayerOp):
                self.weights[f"layer{o.layer}_kernel"] = torch.nn.Parameter(
                    torch.as_tensor(np.array(o.kernel), dtype=dtype, device=device))
                if o.bias is not None:
                    self.weights[f"layer{o.layer}_bias"] = torch.nn.Parameter(
                        torch.as_tensor(np.array(o.bias), dtype=dtype, device=device))
        self.rates: list[torch.Tensor] = []

    def _wb(self, o):
        if not isinstance(o, L.WeightedLayerOp):
            return None, None
        return self.weights[f"layer{o.layer}_kernel"], self.weights[f"layer{o.layer}_bias"] \
            if f"layer{o.layer}_bias" in self.weights else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.rates = []
        for o, fn in zip(self.layer_ops, self.fns):
            if isinstance(o, L.LayerNeuron):
                x, r = fn(x, o, self.dt, self.surrogate)
                self.rates.append(r)
            else:
                x = fn(x, o, *self._wb(o))
        return x

    def kernels(self) -> dict[str, "object"]:
        """Weights-file keys (layer{i}.kernel / .bias) -> numpy arrays in the internal layout."""
        return {k.replace("_", "."): v.detach().cpu().double().numpy() for k, v in self.weights.items()}
