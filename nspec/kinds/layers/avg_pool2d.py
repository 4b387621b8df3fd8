"""The ``avg_pool2d`` layer kind: the mean over each window of an image, per channel (valid, no padding).

    y[i, j, c] = mean_{p < ph, q < pw} x[i sh + p, j sw + q, c]

strides default to the pool size. No weights and no neuron.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ...ir.core import op
from ...ir.layers import LayerOp
from ...schema.models import Base, Pair
from .base import LAYERS, LayerKind, pair, windows
from .conv2d import image, window_out


class AvgPool2DLayer(Base):
    type: Literal["avg_pool2d"]
    pool: Pair
    strides: Pair | None = None


@op
class AvgPool2D(LayerOp):
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    pool: tuple[int, int]
    strides: tuple[int, int]


def _strides(layer: AvgPool2DLayer) -> tuple[int, int]:
    return pair(layer.strides) if layer.strides is not None else pair(layer.pool)


class AvgPool2DKind(LayerKind):
    name = "avg_pool2d"
    model = AvgPool2DLayer
    op = AvgPool2D

    def infer(self, layer: AvgPool2DLayer, shape: tuple) -> tuple:
        h_w_c = image(self.name, shape)
        return (*window_out(h_w_c, pair(layer.pool), _strides(layer), "valid"), h_w_c[2])

    def lower(self, layer: AvgPool2DLayer, shape, out_shape, kernel, bias, /, **fields) -> AvgPool2D:
        return AvgPool2D(in_shape=tuple(shape), out_shape=tuple(out_shape), pool=pair(layer.pool),
                         strides=_strides(layer), **fields)

    def forward(self, o: AvgPool2D, x: np.ndarray) -> np.ndarray:
        w = windows(np.reshape(x, o.in_shape), o.pool, o.strides)
        return w.mean(axis=(3, 4)).reshape(-1)


LAYERS.register(AvgPool2DKind())
