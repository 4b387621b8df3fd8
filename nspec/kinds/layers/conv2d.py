"""The ``conv2d`` layer kind: a 2-D convolution of an (height, width, channels) image.

    y[i, j, o] = b[o] + sum_{p, q, c} xp[i sh + p, j sw + q, c] K[p, q, c, o]

xp is x zero-padded by pads = (top, bottom, left, right): none for
``padding: valid``; for ``same`` TensorFlow's rule, a total of
max((out - 1) s + k - in, 0) per axis, the smaller half on top/left.
Kernel: internal (kh, kw, in, filters) (HWIO, also the channels_last file
layout); a channels_first file holds (filters, in, kh, kw) (OIHW, PyTorch's).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ...ir import frozen_array
from ...ir.core import op
from ...ir.layers import WeightedLayerOp, conv_pads
from ...schema.models import LayerBase, Pair, PosInt
from .base import LAYERS, LayerKind, ShapeError, pair, windows


class Conv2DLayer(LayerBase):
    type: Literal["conv2d"]
    filters: PosInt
    kernel: Pair
    strides: Pair = 1
    padding: Literal["valid", "same"] = "valid"


@op
class Conv2D(WeightedLayerOp):
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    strides: tuple[int, int] = (1, 1)
    pads: tuple[int, int, int, int] = (0, 0, 0, 0)  # top, bottom, left, right


def image(kind: str, shape: tuple) -> tuple[int, int, int]:
    """``shape`` as (height, width, channels), or the ShapeError of a layer that needs an image."""
    if len(shape) != 3:
        raise ShapeError(f"{kind} needs an image (height, width, channels), got shape {list(shape)}",
                         "set input_shape on the stack")
    return shape


def window_out(shape: tuple, kernel: tuple[int, int], strides: tuple[int, int], padding: str) -> tuple[int, int]:
    """(out height, out width) of a window sliding over an image; a ShapeError when it does not fit."""
    (h, w, _), (kh, kw) = shape, kernel
    oh, ow = conv_pads(h, kh, strides[0], padding)[0], conv_pads(w, kw, strides[1], padding)[0]
    if oh < 1 or ow < 1:
        raise ShapeError(f"kernel {kh}x{kw} does not fit the input of {h}x{w}")
    return oh, ow


class Conv2DKind(LayerKind):
    name = "conv2d"
    model = Conv2DLayer
    op = Conv2D
    channels_first = (3, 2, 0, 1)
    outputs = "filters"

    def infer(self, layer: Conv2DLayer, shape: tuple) -> tuple:
        return (*window_out(image(self.name, shape), pair(layer.kernel), pair(layer.strides), layer.padding),
                layer.filters)

    def kernel_shape(self, layer: Conv2DLayer, shape: tuple) -> tuple:
        return (*pair(layer.kernel), shape[2], layer.filters)

    def lower(self, layer: Conv2DLayer, shape, out_shape, kernel, bias, /, **fields) -> Conv2D:
        (kh, kw), (sh, sw) = pair(layer.kernel), pair(layer.strides)
        _, top, bottom = conv_pads(shape[0], kh, sh, layer.padding)
        _, left, right = conv_pads(shape[1], kw, sw, layer.padding)
        return Conv2D(in_shape=tuple(shape), out_shape=tuple(out_shape), kernel=frozen_array(kernel),
                      strides=(sh, sw), pads=(top, bottom, left, right), bias=bias, **fields)

    def forward(self, o: Conv2D, x: np.ndarray) -> np.ndarray:
        top, bottom, left, right = o.pads
        xp = np.pad(np.reshape(x, o.in_shape), ((top, bottom), (left, right), (0, 0)))
        y = np.einsum("ijcpq,pqco->ijo", windows(xp, o.kernel.shape[:2], o.strides), o.kernel)
        return (y if o.bias is None else y + o.bias).reshape(-1)


LAYERS.register(Conv2DKind())
