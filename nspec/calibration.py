"""Per-layer ``scale_firing_rates`` from data, and a stack run through its neurons' rate curves.

A neuron layer of a stack computes y = G(s u) / s (nspec/ir/layers.py). For a
scale-free curve (relu, spiking_relu: G(s u) / s = G(u)) the scale s changes
only how precisely spikes carry u, never the model; for Loihi's spiking ReLU,
G(J) = 1 / (dt ceil(1 / (J dt))) snaps to 1/(k dt) and saturates at 1/dt, so s
decides how much of each layer lands in the curve's coarse top (docs/calibration.md).

:func:`calibrated_scales` chooses, for each neuron layer l, s_l = rate / a_l with
a_l the ``percentile`` of the layer's positive activations on the samples, the
network run through its model curves (the activation-percentile normalisation
of Rueckauer et al. 2017, "Conversion of continuous-valued deep networks to
efficient event-driven networks", which nspec's scale form expresses without
touching the weights: the output is divided by s again).

:func:`run_stack` runs a stack's layer ops on samples with a given curve per
neuron layer: the model's (``ideal``) or the one the chip's kind fires at
(``chip_curve``); the lint's W115 compares the two.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from .ir import layers as L
from .kinds.layers import forward
from .kinds.neurons import NEURONS

DEFAULT_RATE_DT = 0.4  # the percentile's rate times dt: 400 Hz at dt = 1 ms (docs/calibration.md)
Curve = Callable[[L.LayerNeuron, np.ndarray], np.ndarray]  # (neuron op, u) -> the layer's output y


def stack_ops(ops: Sequence, stack: str) -> list:
    """The layer ops of ``stack`` in order, from its first layer (its input selection, layer -1, left out)."""
    return [o for o in ops if isinstance(o, L.LAYER_OPS) and o.stack == stack and o.layer >= 0]


def model_curve(o: L.LayerNeuron) -> Callable[[np.ndarray], np.ndarray]:
    """The rate curve the layer's kind stands for, before any chip snapping (Hz at current J)."""
    kind = NEURONS[o.neuron.kind]
    curve = kind.unsnapped or kind.rates
    return lambda J: curve(np.asarray(J, float), o.neuron.params(), None)


def scale_free(o: L.LayerNeuron) -> bool:
    """Whether G(s u) / s = G(u) for the layer's model curve (relu-like kinds): then a scale is only precision."""
    u = np.array([-1.0, 0.0, 0.3, 1.0, 7.0])
    g = model_curve(o)
    return bool(np.allclose(g(1e3 * u) / 1e3, g(u), rtol=1e-9, atol=1e-12))


def ideal(o: L.LayerNeuron, u: np.ndarray) -> np.ndarray:
    """The model's output of the layer, G(s u) / s with G its kind's curve before any chip snapping (for a
    scale-free kind, G(u))."""
    return model_curve(o)(o.scale * np.asarray(u, float)) / o.scale


def chip_curve(dt: float, kind: str | None = None) -> Curve:
    """y = G(s u) / s with G the rate curve of ``kind`` (default: the layer's own), as a long run's mean gives."""
    def curve(o: L.LayerNeuron, u: np.ndarray) -> np.ndarray:
        k = kind or o.neuron.kind
        return NEURONS[k].rates(o.scale * np.asarray(u, float), o.neuron.params(), dt) / o.scale
    return curve


def run_stack(ops: Sequence, samples: np.ndarray, curve: Curve) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(outputs (n, out), each neuron op's input u (n, size)) of the stack's ``ops`` on flat ``samples``."""
    outs, currents = [], {o.name: [] for o in ops if isinstance(o, L.LayerNeuron)}
    for x in np.asarray(samples, float):
        sig = {ops[0].input: x}
        for o in ops:
            u = sig[o.input]
            if isinstance(o, L.LayerNeuron):
                currents[o.name].append(u)
                sig[o.output] = curve(o, u)
            else:
                sig[o.output] = forward(o, u)
        outs.append(sig[ops[-1].output])
    return np.asarray(outs), {k: np.asarray(v) for k, v in currents.items()}


def calibrated_scales(ops: Sequence, samples: np.ndarray, percentile: float, rate: float) -> dict[str, float]:
    """Neuron op name -> s = rate / (the percentile of the layer's positive activations on ``samples``).

    A layer silent on every sample gives a ValueError naming it (its scale cannot be read from the data)."""
    for o in ops:
        if isinstance(o, L.LayerNeuron) and not scale_free(o):
            raise ValueError(f"layer {o.layer} has {o.neuron.kind} neurons, whose output depends on the scale; "
                             "calibration is for relu-like neurons (relu, spiking_relu, loihi_spiking_relu)")
    _, currents = run_stack(ops, samples, ideal)
    scales = {}
    for o in ops:
        if not isinstance(o, L.LayerNeuron):
            continue
        a = ideal(o, currents[o.name])
        active = a[a > 0]
        if active.size == 0:
            raise ValueError(f"layer {o.layer} is silent on all {len(samples)} samples")
        scales[o.name] = float(rate / np.percentile(active, percentile))
    return scales


__all__ = ["DEFAULT_RATE_DT", "calibrated_scales", "chip_curve", "ideal", "model_curve", "run_stack", "scale_free", "stack_ops"]
