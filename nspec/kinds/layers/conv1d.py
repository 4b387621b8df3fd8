"""The ``conv1d`` layer kind: a 1-D convolution of a (length, channels) sequence, channels_last.

    y[i, o] = b[o] + sum_{p, c} xp[i s + p, c] K[p, c, o]

xp is x zero-padded by pads = (before, after): none for ``padding: valid``;
for ``same`` TensorFlow's rule, a total of max((out - 1) s + k - in, 0), the
smaller half before. Kernel: internal (k, in, filters), also the
channels_last file layout; a channels_first file holds (filters, in, k)
(PyTorch's Conv1d weight).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ...ir import frozen_array
from ...ir.core import op
from ...ir.layers import WeightedLayerOp, conv_pads
from ...schema.models import LayerBase, PosInt
from .base import LAYERS, LayerKind, ShapeError, windows


class Conv1DLayer(LayerBase):
    type: Literal["conv1d"]
    filters: PosInt
    kernel: PosInt
    strides: PosInt = 1
    padding: Literal["valid", "same"] = "valid"


@op
class Conv1D(WeightedLayerOp):
    in_shape: tuple[int, int]  # (length, channels)
    out_shape: tuple[int, int]  # (out length, filters)
    stride: int = 1
    pads: tuple[int, int] = (0, 0)  # before, after


class Conv1DKind(LayerKind):
    name = "conv1d"
    model = Conv1DLayer
    op = Conv1D
    channels_first = (2, 1, 0)
    outputs = "filters"

    def infer(self, layer: Conv1DLayer, shape: tuple) -> tuple:
        if len(shape) != 2:
            raise ShapeError(f"conv1d needs a sequence (length, channels), got shape {list(shape)}",
                             "set input_shape on the stack, e.g. [length, channels]")
        out = conv_pads(shape[0], layer.kernel, layer.strides, layer.padding)[0]
        if out < 1:
            raise ShapeError(f"kernel {layer.kernel} does not fit the input of length {shape[0]}")
        return (out, layer.filters)

    def kernel_shape(self, layer: Conv1DLayer, shape: tuple) -> tuple:
        return (layer.kernel, shape[1], layer.filters)

    def lower(self, layer: Conv1DLayer, shape, out_shape, kernel, bias, /, **fields) -> Conv1D:
        _, before, after = conv_pads(shape[0], layer.kernel, layer.strides, layer.padding)
        return Conv1D(in_shape=tuple(shape), out_shape=tuple(out_shape), kernel=frozen_array(kernel),
                      stride=layer.strides, pads=(before, after), bias=bias, **fields)

    def forward(self, o: Conv1D, x: np.ndarray) -> np.ndarray:
        xp = np.pad(np.reshape(x, o.in_shape), (o.pads, (0, 0)))
        y = np.einsum("icp,pco->io", windows(xp, o.kernel.shape[:1], (o.stride,)), o.kernel)
        return (y if o.bias is None else y + o.bias).reshape(-1)


LAYERS.register(Conv1DKind())
