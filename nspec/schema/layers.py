"""The weights-file layout of a layer stack: which arrays it holds and their shapes.

Layer ``i`` of a stack stores ``layer{i}.kernel`` and, when it has a bias,
``layer{i}.bias`` (one value per output channel or unit). Each layer kind
declares its kernel's shape and its channels_first axes (nspec/kinds/layers/):

============  =======================  ======================
layer         channels_last            channels_first
============  =======================  ======================
conv2d        (kh, kw, in, filters)    (filters, in, kh, kw)
conv1d        (k, in, filters)         (filters, in, k)
dense         (in, units)              (units, in)
============  =======================  ======================
"""

from __future__ import annotations

from ..kinds.layers import LAYERS
from . import models as m


def has_bias(stack: m.LayerStack, layer: m.LayerBase) -> bool:
    return stack.bias if layer.bias is None else layer.bias


def layer_neuron(stack: m.LayerStack, layer):
    """The neuron after a layer: its own (null means linear), else the stack's; pools and flatten have none."""
    if not isinstance(layer, m.LayerBase):
        return None
    return layer.neuron if "neuron" in layer.model_fields_set else stack.neuron


def expected_weights(stack: m.LayerStack, shapes: list[tuple[int, ...]]) -> dict[str, tuple[int, ...]]:
    """Array name -> shape for every weight the stack needs; shapes[i] is layer i's input shape."""
    out: dict[str, tuple[int, ...]] = {}
    for i, layer in enumerate(stack.stack):
        kind = LAYERS[layer.type]
        kernel = kind.file_kernel_shape(layer, shapes[i], stack.layout)
        if kernel is None:
            continue
        out[f"layer{i}.kernel"] = kernel
        if has_bias(stack, layer):
            out[f"layer{i}.bias"] = (kind.kernel_shape(layer, shapes[i])[-1],)
    return out
