"""Deep layers: one op per layer of a layer stack, computed in the same step from its input.

Layer signals are flat, row-major, channels-last: an image signal of shape
(H, W, C) stores x[h, w, c] at position (h W + w) C + c. Kernels are held in
one internal layout whatever the weights file's layout (lowering converts):
conv kernels (kh, kw, in, out) (HWIO), dense kernels (in, out). Layers have
no synapse: a stack computes, within the step, from its input's current value.

Conv2D          y[i, j, o] = b[o] + sum_{p, q, c} xp[i sh + p, j sw + q, c] K[p, q, c, o]
                xp = x zero-padded by pads = (top, bottom, left, right)
                (valid: no padding; same: TensorFlow's rule, total
                max((out - 1) s + k - in, 0), the smaller half on top/left)
Dense           y[o] = b[o] + sum_i x[i] W[i, o]
AvgPool2D       y[i, j, c] = mean_{p < ph, q < pw} x[i sh + p, j sw + q, c]   (valid)
Reshape         y = x[index] with a new shape (flatten; selecting a stack's input)
LayerNeuron     y = G(s u) / s, G the neuron model stepped with dt (rate curve or
                spikes of height 1/dt), s = scale_firing_rates; a linear layer
                (neuron null) has no LayerNeuron op.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import Op, op
from .ensemble import Neuron


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class LayerOp(Op):
    """A layer of stack ``stack``: reads signal ``input``, writes signal ``output``."""

    input: str
    output: str
    stack: str = ""
    layer: int = 0  # index in the stack: weights-file keys layer{layer}.kernel / .bias; -1: its input

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.input,)

    @property
    def writes(self) -> tuple[str, ...]:
        return (self.output,)


@op
class Conv2D(LayerOp):
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    kernel: np.ndarray  # (kh, kw, in, out)
    strides: tuple[int, int] = (1, 1)
    pads: tuple[int, int, int, int] = (0, 0, 0, 0)  # top, bottom, left, right
    bias: np.ndarray | None = None  # (out,)


@op
class Dense(LayerOp):
    kernel: np.ndarray  # (in, out)
    bias: np.ndarray | None = None  # (out,)


@op
class AvgPool2D(LayerOp):
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    pool: tuple[int, int]
    strides: tuple[int, int]


@op
class Reshape(LayerOp):
    in_size: int
    out_shape: tuple[int, ...]
    index: tuple[int, ...] | None = None  # positions of the input to take, in order


@op
class LayerNeuron(LayerOp):
    size: int
    neuron: Neuron
    scale: float = 1.0  # scale_firing_rates
    seed: int = 0  # initial voltages U(0, 1) of spiking kinds come from this seed

    @property
    def updates(self) -> tuple[str, ...]:
        return (f"{self.output}.state",) if self.neuron.spiking else ()


LAYER_OPS = (Conv2D, Dense, AvgPool2D, Reshape, LayerNeuron)


def conv_pads(size: int, kernel: int, stride: int, padding: str) -> tuple[int, int, int]:
    """(out, before, after) along one axis for valid or same padding (TensorFlow's rule)."""
    if padding == "valid":
        return (size - kernel) // stride + 1, 0, 0
    out = -(-size // stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return out, total // 2, total - total // 2


def initial_voltage(o: LayerNeuron) -> np.ndarray:
    """Initial voltages of a spiking layer: U(0, 1) from the op's seed (zeros for rate kinds)."""
    if not o.neuron.spiking:
        return np.zeros(o.size)
    return np.random.default_rng(o.seed).uniform(0.0, 1.0, size=o.size)


__all__ = ["AvgPool2D", "Conv2D", "Dense", "LAYER_OPS", "LayerNeuron", "Reshape", "conv_pads", "initial_voltage"]
