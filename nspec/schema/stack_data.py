"""Checks of what a layer stack reads besides its weights: the samples its scale is calibrated from
(``scale_firing_rates: {calibrate: ...}``) or its lint rules read (``lint: {data: ...}``), a per-layer
list of scales; and references to its hidden layers (``net.layer1``, in probes). Each problem is a diagnostic at the spec line; the samples are read here once (within the
files' size limit) and their count is kept for the memory budget (nspec/budget.py)."""

from __future__ import annotations

import math

import numpy as np

from .. import files
from . import models as m
from ..kinds.neurons import NEURONS
from .layers import layer_neuron


def check_stack_data(checker, name: str, stack: m.LayerStack, shapes: list[tuple], path: tuple) -> None:
    sfr = stack.scale_firing_rates
    n_neurons = sum(layer_neuron(stack, la) is not None for la in stack.stack)
    if isinstance(sfr, list) and len(sfr) != n_neurons:
        checker.err("NS212", f"scale_firing_rates lists {len(sfr)} scales; the stack has {n_neurons} layers "
                    "with a neuron", path + ("scale_firing_rates",),
                    "one positive number per layer with a neuron, in stack order; or one number for all")
    if isinstance(sfr, m.Calibrate):
        rate = sfr.calibrate.rate
        if rate is not None and rate * checker.spec.dt >= 1.0:
            checker.err("NS207", f"calibrate.rate {rate:g} Hz reaches 1/dt = {1 / checker.spec.dt:g} Hz, where the "
                        "chip's spiking ReLU saturates", path + ("scale_firing_rates", "calibrate", "rate"),
                        f"valid: below {1 / checker.spec.dt:g} Hz; the default is {0.4 / checker.spec.dt:g} Hz (0.4 / dt)")
        n = samples(checker, sfr.calibrate, shapes[0], path + ("scale_firing_rates", "calibrate"))
        if n is not None:
            checker.facts.samples[name] = n
    lint = stack.lint
    n = samples(checker, lint.data, shapes[0], path + ("lint", "data")) if lint and lint.data else \
        checker.facts.samples.get(name)
    if lint is not None and lint.labels is not None:
        data = lint.data or (sfr.calibrate if isinstance(sfr, m.Calibrate) else None)
        if data is None:
            checker.err("NS212", "lint.labels names labels of samples, and the stack names none",
                        path + ("lint", "labels"), "add lint: {data: {file: DATA.npz, key: x}}, or calibrate")
        elif n is not None:
            y = checker.read(lambda f: files.read_array(f, lint.labels), data.file, path + ("lint", "labels"))
            if y is not None and (y.ndim != 1 or len(y) != n):
                checker.err("NS210", f"'{lint.labels}' in '{data.file}' has shape {list(y.shape)}; the labels of "
                            f"{n} samples are ({n},)", path + ("lint", "labels"))


def samples(checker, data: m.SampleData, shape: tuple, path: tuple) -> int | None:
    """The number of samples in ``data``, or None after reporting why they do not fit the stack's input."""
    a = checker.read(lambda f: files.read_array(f, data.key), data.file, path + ("file",))
    if a is None:
        return None
    size = math.prod(shape)
    want = f"(n, {', '.join(map(str, shape))}) or (n, {size})"
    if a.ndim < 2 or len(a) == 0 or math.prod(a.shape[1:]) != size or (a.ndim > 2 and tuple(a.shape[1:]) != shape):
        checker.err("NS210", f"'{data.key}' in '{data.file}' has shape {list(a.shape)}; samples of the stack's "
                    f"input are {want}", path + ("key",))
        return None
    if not np.all(np.isfinite(a)):
        checker.err("NS218", f"'{data.key}' in '{data.file}' holds NaN or inf", path + ("key",))
        return None
    return int(len(a))


def resolve_layer(checker, text: str, name: str, path: tuple, layers_ok: bool):
    """(stack, selected positions) of ``stack.layerN[index]``, the output of layer N (probes only)."""
    from .check import index_length

    i, stack = m.layer_of(text), checker.spec.layers.get(name)
    if stack is None or not layers_ok:
        checker.err("NS245", f"'{text}' cannot be used here" if stack is not None else
                    f"'{name}' is not a layer stack, so it has no '.layer{i}'", path,
                    "'stack.layerN' names the output of layer N of a stack in a probe's 'of'")
        return None
    if name not in checker.facts.layer_shapes:
        return None  # its own definition already failed
    if i >= len(stack.stack):
        checker.err("NS203", f"'{name}' has layers 0 to {len(stack.stack) - 1}, not layer {i}", path)
        return None
    size = math.prod(checker.facts.layer_shapes[name][i + 1])
    _, index = m.parse_ref(text)
    picked = index_length(index, size)
    if picked is None:
        checker.err("NS203", f"index [{text.split('[', 1)[1]} is out of range for '{name}.layer{i}' of size {size}",
                    path)
        return None
    return name, picked


def check_layer_probe(checker, name: str, probe: m.Probe) -> None:
    """A hidden layer's probe: output, input (before its neuron), spikes of a spiking layer; no voltage."""
    target, _ = m.parse_ref(probe.of)
    stack = checker.spec.layers[target]
    neuron = layer_neuron(stack, stack.stack[m.layer_of(probe.of)])
    spiking = neuron is not None and NEURONS[neuron.type].spiking
    if probe.kind == "voltage" or (probe.kind == "spikes" and not spiking):
        checker.err("NS209", f"'{probe.kind}' probes of a layer need a spiking neuron layer; '{probe.of}' has "
                    + (f"{neuron.type} neurons" if neuron is not None else "no neuron"), ("probes", name, "kind"),
                    "valid for a layer: output, input" + (", spikes" if spiking else ""))
