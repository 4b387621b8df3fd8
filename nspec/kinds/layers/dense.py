"""The ``dense`` layer kind: a fully connected layer on a flat input.

    y[o] = b[o] + sum_i x[i] W[i, o]

Kernel: internal (in, units), also the channels_last file layout; a
channels_first file holds (units, in), PyTorch's. (Right after a flatten of
an image, a channels_first file's rows follow the image flattened channel
first, as PyTorch's flatten gives; lowering permutes them, see flatten.py.)
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ...ir import frozen_array
from ...ir.core import op
from ...ir.layers import WeightedLayerOp
from ...schema.models import LayerBase, PosInt
from .base import LAYERS, LayerKind, ShapeError


class DenseLayer(LayerBase):
    type: Literal["dense"]
    units: PosInt


@op
class Dense(WeightedLayerOp):
    pass


class DenseKind(LayerKind):
    name = "dense"
    model = DenseLayer
    op = Dense
    channels_first = (1, 0)
    outputs = "units"

    def infer(self, layer: DenseLayer, shape: tuple) -> tuple:
        if len(shape) != 1:
            raise ShapeError(f"dense needs a flat input, got shape {list(shape)}", "add {type: flatten} before it")
        return (layer.units,)

    def kernel_shape(self, layer: DenseLayer, shape: tuple) -> tuple:
        return (shape[0], layer.units)

    def lower(self, layer: DenseLayer, shape, out_shape, kernel, bias, /, **fields) -> Dense:
        return Dense(kernel=frozen_array(kernel), bias=bias, **fields)

    def forward(self, o: Dense, x: np.ndarray) -> np.ndarray:
        y = np.asarray(x) @ o.kernel
        return y if o.bias is None else y + o.bias


LAYERS.register(DenseKind())
