"""The ``flatten`` layer kind: the input as a flat vector (no computation: storage is flat row-major).

    y = x           (lowered to a Reshape; the stack's input selection is a Reshape too: y = x[index])

Its output is the channels-last flattening of its input. A channels_first
weights file sees the channel-first flattening instead (PyTorch's flatten of
(C, *spatial)), so the rows of the next layer's kernel are permuted into the
internal order: :func:`file_order`.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from ...ir.layers import Reshape
from ...schema.models import Base
from .base import LAYERS, LayerKind


class FlattenLayer(Base):
    type: Literal["flatten"]


def file_order(shape: tuple, layout: str) -> np.ndarray | None:
    """Internal position -> position in a channels_first file's flattening of ``shape``; None if the same.

    For (H, W, C): position (h W + w) C + c holds file position (c H + h) W + w; (L, C) likewise."""
    if layout != "channels_first" or len(shape) < 2:
        return None
    *spatial, c = shape
    return np.arange(math.prod(shape)).reshape(c, *spatial).transpose(*range(1, len(shape)), 0).ravel()


class FlattenKind(LayerKind):
    name = "flatten"
    model = FlattenLayer
    op = Reshape

    def infer(self, layer: FlattenLayer, shape: tuple) -> tuple:
        return (math.prod(shape),)

    def lower(self, layer: FlattenLayer, shape, out_shape, kernel, bias, /, **fields) -> Reshape:
        return Reshape(in_size=math.prod(shape), out_shape=tuple(out_shape), **fields)

    def forward(self, o: Reshape, x: np.ndarray) -> np.ndarray:
        return np.asarray(x)[list(o.index)] if o.index is not None else np.array(x)


LAYERS.register(FlattenKind())
