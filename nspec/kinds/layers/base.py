"""What a layer kind declares, and the registry of them.

A layer kind is one :class:`LayerKind` instance, registered in :data:`LAYERS`
by the module that defines it (one module per kind in this package). It
declares:

- ``name``: the spec's ``type:``; ``model``: its pydantic spec model (a
  ``LayerBase`` when the layer has weights and a neuron);
- ``op``: the IR op class it lowers to (``nspec/ir/layers.py`` holds the
  shared ones, a kind module may define its own with ``@op``);
- ``infer(layer, shape)``: the output shape for an input shape, or a
  :class:`ShapeError` saying why the input does not fit (check reports it
  as NS212 at the layer's spec line);
- ``kernel_shape(layer, shape)``: for a layer with weights, the kernel in the
  internal layout (the last axis is the layer's output channels or units,
  and the bias has that length, set by the spec field ``outputs``);
  ``channels_first``: the axes that take the internal kernel to a
  channels_first file's kernel (``kernel.transpose``);
- ``lower(layer, shape, out_shape, kernel, bias, /, **fields)``: the IR op;
- ``forward(op, x)``: the plain numpy statement of what the op computes
  (``x`` and the result flat, row-major, channels-last).

Every kind module in this package is imported by :func:`load_kinds`, which
the spec models call when they build the layer union; nothing lists kinds.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any, ClassVar

import numpy as np

from .. import Registry


class ShapeError(ValueError):
    """A layer cannot take an input of this shape: the message, and a note saying what would fit."""

    def __init__(self, message: str, note: str | None = None) -> None:
        super().__init__(message)
        self.note = note


class LayerKind:
    """One layer kind. Subclasses set the class attributes and override what their kind needs."""

    name: ClassVar[str]
    model: ClassVar[type]
    op: ClassVar[type]
    channels_first: ClassVar[tuple[int, ...] | None] = None  # internal -> channels_first file kernel axes
    outputs: ClassVar[str | None] = None  # the spec field that sets a weighted layer's outputs (units, filters)

    def infer(self, layer: Any, shape: tuple[int, ...]) -> tuple[int, ...]:
        raise NotImplementedError

    def kernel_shape(self, layer: Any, shape: tuple[int, ...]) -> tuple[int, ...] | None:
        """The kernel in the internal layout for input ``shape``; None for a layer without weights."""
        return None

    def lower(self, layer: Any, shape: tuple, out_shape: tuple, kernel: np.ndarray | None,
              bias: np.ndarray | None, /, **fields: Any):
        raise NotImplementedError

    def forward(self, o: Any, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # -- weight layouts, from the declarations above -----------------------------------------
    def file_kernel_shape(self, layer: Any, shape: tuple[int, ...], layout: str) -> tuple[int, ...] | None:
        k = self.kernel_shape(layer, shape)
        if k is None or layout == "channels_last":
            return k
        return tuple(k[a] for a in self.channels_first)

    def to_internal(self, kernel: np.ndarray, layout: str) -> np.ndarray:
        """A weights file's kernel (in ``layout``) -> the internal layout."""
        return kernel if layout == "channels_last" else kernel.transpose(np.argsort(self.channels_first))

    def to_file(self, kernel: np.ndarray, layout: str) -> np.ndarray:
        """The internal kernel -> a weights file's kernel in ``layout`` (inverse of to_internal)."""
        return kernel if layout == "channels_last" else kernel.transpose(self.channels_first)


LAYERS: Registry[LayerKind] = Registry("layer")


def load_kinds() -> Registry[LayerKind]:
    """Import every kind module of this package (each registers its kind); the registry, in name order."""
    package = importlib.import_module(__package__)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        if info.name != "base":
            importlib.import_module(f"{__package__}.{info.name}")
    return LAYERS


def pair(v: Any) -> tuple[int, int]:
    """A spec's ``k`` or ``[kh, kw]`` as (kh, kw)."""
    return (v, v) if isinstance(v, int) else (int(v[0]), int(v[1]))


def windows(x: np.ndarray, kernel: tuple[int, ...], strides: tuple[int, ...]) -> np.ndarray:
    """x (*spatial, C) -> (*out, C, *kernel): every window of a valid sliding kernel, strided."""
    axes = tuple(range(len(kernel)))
    w = np.lib.stride_tricks.sliding_window_view(x, kernel, axis=axes)
    return w[tuple(slice(None, None, s) for s in strides)]


__all__ = ["LAYERS", "LayerKind", "ShapeError", "load_kinds", "pair", "windows"]
