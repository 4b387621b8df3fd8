"""Deep layers: one op per layer of a layer stack, computed in the same step from its input.

Layer signals are flat, row-major, channels-last: an image signal of shape
(H, W, C) stores x[h, w, c] at position (h W + w) C + c. Kernels are held in
one internal layout whatever the weights file's layout (lowering converts):
conv kernels (*kernel, in, out), dense kernels (in, out). Layers have no
synapse: a stack computes, within the step, from its input's current value.

The op of each layer kind is defined with its kind (nspec/kinds/layers/, each
op's equation in its docstring); this module holds what they share:

LayerOp         a layer of a stack: reads ``input``, writes ``output``
WeightedLayerOp a LayerOp with a kernel (internal layout) and an optional bias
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


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class WeightedLayerOp(LayerOp):
    """A layer with weights: ``kernel`` in the internal layout (last axis: outputs), ``bias`` (out,) or None."""

    kernel: np.ndarray
    bias: np.ndarray | None = None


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


LAYER_OPS = (LayerOp,)  # every layer op, the kinds' included (isinstance(o, LAYER_OPS))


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


__all__ = ["LAYER_OPS", "LayerNeuron", "LayerOp", "Reshape", "WeightedLayerOp", "conv_pads", "initial_voltage"]
