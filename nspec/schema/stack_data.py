"""Checks of what a layer stack reads besides its weights: the samples its scale is calibrated from
(``scale_firing_rates: {calibrate: ...}``) or its lint rules read (``lint: {data: ...}``), and a per-layer
list of scales. Each problem is a diagnostic at the spec line; the samples are read here once (within the
files' size limit) and their count is kept for the memory budget (nspec/budget.py)."""

from __future__ import annotations

import math

import numpy as np

from .. import files
from . import models as m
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
    if stack.lint is not None and stack.lint.data is not None:
        samples(checker, stack.lint.data, shapes[0], path + ("lint", "data"))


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
