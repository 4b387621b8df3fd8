"""The weights-file layout of a layer stack: which arrays it holds and their shapes.

Layer ``i`` of a stack stores ``layer{i}.kernel`` and, when it has a bias,
``layer{i}.bias``. Kernels follow the stack's ``layout``:

============  =======================  ======================
layer         channels_last            channels_first
============  =======================  ======================
conv2d        (kh, kw, in, filters)    (filters, in, kh, kw)
dense         (in, units)              (units, in)
============  =======================  ======================
"""

from __future__ import annotations

from . import models as m


def has_bias(stack: m.LayerStack, layer: m.LayerBase) -> bool:
    return stack.bias if layer.bias is None else layer.bias


def layer_neuron(stack: m.LayerStack, layer):
    """The neuron after a layer: its own (null means linear), else the stack's; pools and flatten have none."""
    if not isinstance(layer, m.LayerBase):
        return None
    return layer.neuron if "neuron" in layer.model_fields_set else stack.neuron


def kernel_size(layer: m.Conv2D) -> tuple[int, int]:
    k = layer.kernel
    return (k, k) if isinstance(k, int) else tuple(k)


def expected_weights(stack: m.LayerStack, shapes: list[tuple[int, ...]]) -> dict[str, tuple[int, ...]]:
    """Array name -> shape for every weight the stack needs; shapes[i] is layer i's input shape."""
    out: dict[str, tuple[int, ...]] = {}
    last = stack.layout == "channels_last"
    for i, layer in enumerate(stack.stack):
        if isinstance(layer, m.Conv2D):
            kh, kw = kernel_size(layer)
            cin = shapes[i][2]
            out[f"layer{i}.kernel"] = (kh, kw, cin, layer.filters) if last else (layer.filters, cin, kh, kw)
            units = layer.filters
        elif isinstance(layer, m.Dense):
            fan_in = shapes[i][0]
            out[f"layer{i}.kernel"] = (fan_in, layer.units) if last else (layer.units, fan_in)
            units = layer.units
        else:
            continue
        if has_bias(stack, layer):
            out[f"layer{i}.bias"] = (units,)
    return out
