"""NIR nodes as layers of a stack: one converter per node type (:data:`CONVERTERS`), and the reason for each
node type a layer stack cannot hold (:data:`NO_PLACE`).

A converter takes the walk's state (:class:`Walk`: the stack so far, the shape of the tensor
reaching the node, the factor to fold into the next weighted layer) and the node, checks the
node's fields (type, shape, finiteness: NS460-NS462 naming the node and field) and adds what
the node becomes. docs/nir.md has the mapping and its reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..diagnostics import Diagnostic, Severity
from ..ir.layers import conv_pads
from . import MAX_TENSOR_VALUES, problem
from . import fields as F
from .nir_dialects import Dialect, floor_params
from .stack import ImportedStack

NEURON_NODES = ("IF", "LIF")


@dataclass
class Walk:
    imp: ImportedStack
    path: str
    dialect: Dialect
    dt: float  # the file's dt (the dialect's): the factor of a weight that takes spikes
    shape: tuple[int, ...]  # channels first, as NIR's tensors
    factor: float = 1.0  # folded into the next weighted layer: a neuron's scale s, Scale, SumPool2d
    spikes: bool = False  # the next weighted layer takes spikes
    last: int | None = None  # the weighted layer a neuron node may follow
    after_neuron: bool = False
    neurons: list = field(default_factory=list)  # (layer index, neuron entry)
    scales: list = field(default_factory=list)  # [the stack's scale], once a spiking layer set it
    warnings: list = field(default_factory=list)
    spike_weights: int = 0  # how many weighted layers took spikes (for the note)

    def weights(self, name: str, node, attr: str = "weight") -> np.ndarray:
        """A node's weight times what the walk folds into it (the scale before it, the dialect's spike factor)."""
        w = array(self, name, node, attr) * self.factor
        if self.spikes:
            w = w * self.dialect.spike_weight(self.dt)
            self.spike_weights += 1
        self.factor, self.spikes, self.after_neuron = 1.0, False, False
        return w


def array(w: Walk, name: str, node, attr: str) -> np.ndarray:
    """Field ``attr`` of a node as a finite float array (NS462 naming the node and field)."""
    value = getattr(node, attr, None)
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise problem("NS462", f"node '{name}' of '{w.path}': field '{attr}' is not numbers") from None
    if a.size > MAX_TENSOR_VALUES:
        raise problem("NS460", f"node '{name}' of '{w.path}': field '{attr}' holds {a.size} values, over the limit")
    if not np.all(np.isfinite(a)):
        raise problem("NS462", f"node '{name}' of '{w.path}': field '{attr}' is not finite (NaN or inf)")
    return a


def uniform(w: Walk, name: str, node, attr: str, what: str) -> float:
    a = array(w, name, node, attr).reshape(-1)
    if a.size == 0 or not np.allclose(a, a[0], rtol=1e-6, atol=0):
        raise problem("NS462", f"node '{name}' of '{w.path}' has {what} ({attr}) that differ between neurons; an "
                      "nspec layer's neurons share their parameters")
    return float(a[0])


def _dense(w: Walk, name: str, node) -> None:
    kind = type(node).__name__
    k = w.weights(name, node)
    if k.ndim != 2 or len(w.shape) != 1 or k.shape[1] != w.shape[0]:
        raise problem("NS462", f"node '{name}' of '{w.path}' ({kind}, weight {list(k.shape)}) does not take its "
                      f"input of shape {list(w.shape)}", "a dense layer takes a flat input: Flatten first")
    bias = array(w, name, node, "bias").reshape(-1) if kind == "Affine" else None
    if bias is not None and bias.size != k.shape[0]:
        raise problem("NS462", f"node '{name}' of '{w.path}': field 'bias' has {bias.size} values for "
                      f"{k.shape[0]} outputs")
    w.last = w.imp.add({"type": "dense", "units": int(k.shape[0]), "neuron": None}, k, bias)
    w.shape = (int(k.shape[0]),)


def _ints(w: Walk, name: str, node, attr: str, n: int) -> list[int]:
    a = array(w, name, node, attr)
    if a.size not in (1, n) or np.any(a != np.round(a)) or np.any(a < 0):
        raise problem("NS462", f"node '{name}' of '{w.path}': field '{attr}' is {a.tolist()}; {n} whole numbers "
                      "(or one) expected")
    return [int(x) for x in np.broadcast_to(a.reshape(-1), (n,))]


def _pads(w: Walk, name: str, node, k, s) -> str:
    p = node.padding
    if isinstance(p, (str, bytes)):
        p = p.decode() if isinstance(p, bytes) else p
        if p in ("valid", "same"):
            return p
    pads = _ints(w, name, node, "padding", len(k))
    if not any(pads):
        return "valid"
    same = [conv_pads(w.shape[1 + d], k[d], s[d], "same") for d in range(len(k))]
    if all(b == a == pads[d] for d, (_, b, a) in enumerate(same)):
        return "same"
    raise problem("NS462", f"node '{name}' of '{w.path}' pads by {pads}; nspec pads none (valid) or as "
                  f"TensorFlow's same rule ({[b for _, b, _ in same]} before, {[a for _, _, a in same]} after)")


def _conv(w: Walk, name: str, node) -> None:
    kind = type(node).__name__
    nd = 2 if kind == "Conv2d" else 1
    raw = array(w, name, node, "weight")
    if raw.ndim != nd + 2 or len(w.shape) != nd + 1 or raw.shape[1] != w.shape[0]:
        raise problem("NS462", f"node '{name}' of '{w.path}' ({kind}, weight {list(raw.shape)}) does not take "
                      f"its input of shape {list(w.shape)}")
    if np.any(array(w, name, node, "dilation") != 1) or int(array(w, name, node, "groups")) != 1:
        raise problem("NS462", f"node '{name}' of '{w.path}' is dilated or grouped; nspec's convolutions are neither")
    k = list(raw.shape[2:])
    s = _ints(w, name, node, "stride", nd)
    padding = _pads(w, name, node, k, s)
    kern = w.weights(name, node)
    entry = {"type": f"conv{nd}d", "filters": int(kern.shape[0]),
             "kernel": (k[0] if len(set(k)) == 1 else k) if nd == 2 else k[0]}
    if any(x != 1 for x in s):
        entry["strides"] = (s[0] if len(set(s)) == 1 else s) if nd == 2 else s[0]
    if padding == "same":
        entry["padding"] = "same"
    entry["neuron"] = None
    bias = array(w, name, node, "bias").reshape(-1)
    if bias.size != kern.shape[0]:
        raise problem("NS462", f"node '{name}' of '{w.path}': field 'bias' has {bias.size} values for "
                      f"{kern.shape[0]} filters")
    meta = getattr(node, "metadata", None) or {}
    if meta.get("nspec_bias") == 0 and not np.any(bias):
        bias = None
    w.last = w.imp.add(entry, kern, bias)
    out = [conv_pads(w.shape[1 + d], k[d], s[d], padding)[0] for d in range(nd)]
    w.shape = (int(kern.shape[0]), *out)


def _pool(w: Walk, name: str, node) -> None:
    k = _ints(w, name, node, "kernel_size", 2)
    s = _ints(w, name, node, "stride", 2)
    if any(_ints(w, name, node, "padding", 2)) or len(w.shape) != 3 or min(k) < 1 or min(s) < 1:
        raise problem("NS462", f"node '{name}' of '{w.path}' pads, or pools what is not an image; nspec's "
                      "avg_pool2d pools (C, H, W) images without padding")
    w.imp.add({"type": "avg_pool2d", "pool": k[0] if k[0] == k[1] else k, "strides": s[0] if s[0] == s[1] else s})
    if type(node).__name__ == "SumPool2d":
        w.factor *= k[0] * k[1]
    w.shape, w.last = (w.shape[0], (w.shape[1] - k[0]) // s[0] + 1, (w.shape[2] - k[1]) // s[1] + 1), None


def _flatten(w: Walk, name: str, node) -> None:
    start = int(getattr(node, "start_dim", 0))
    end = int(getattr(node, "end_dim", -1))
    if len(w.shape) > 1 and (start % len(w.shape), end % len(w.shape)) != (0, len(w.shape) - 1):
        raise problem("NS462", f"node '{name}' of '{w.path}' flattens dimensions {start} to {end} of "
                      f"{list(w.shape)}; nspec's flatten flattens the whole tensor")
    w.imp.add({"type": "flatten"})
    w.shape, w.last = (math.prod(w.shape),), None


def _scale(w: Walk, name: str, node) -> None:
    k = uniform(w, name, node, "scale", "scale factors")
    # right after a neuron of scale s, Scale(1 / s) is nspec's own output convention: y = spikes / s
    w.factor = 1.0 if w.after_neuron and math.isclose(k * w.factor, 1.0, rel_tol=1e-12) else w.factor * k
    w.after_neuron = False


def _neuron_node(w: Walk, name: str, node) -> None:
    kind = type(node).__name__
    if w.last is None or w.imp.layers[w.last].get("neuron", 0) is not None:
        raise problem("NS462", f"node '{name}' of '{w.path}' ({kind}) does not follow a layer with weights; nspec "
                      "puts a layer's neurons right after its weights")
    neuron, s = neuron_entry(w, name, node)
    w.neurons.append((w.last, neuron))
    if not w.scales:
        w.scales.append(s)  # the stack's scale_firing_rates: the first spiking layer's
    ratio = s / w.scales[0]
    if ratio != 1:  # J = s u: this layer's weights and bias take s / (the stack's scale), exactly
        for key in (f"layer{w.last}.kernel", f"layer{w.last}.bias"):
            if key in w.imp.weights:
                w.imp.weights[key] = w.imp.weights[key] * ratio
    w.imp.layers[w.last]["neuron"] = neuron
    w.factor, w.spikes, w.after_neuron, w.last = w.scales[0], True, True, None


def _meta_value(v, at: str, key: str) -> float | None:
    """A neuron parameter nspec wrote into a node's metadata: a finite number, or -inf for a floor of none."""
    if key == "nspec_min_voltage" and isinstance(v, (int, float, np.floating)) and v == -math.inf:
        return None
    return F.real(v, at, key)


def neuron_entry(w: Walk, name: str, node) -> tuple[dict, float]:
    """(the spec's neuron, its scale s = r / v_threshold) for an IF or LIF node."""
    kind = type(node).__name__
    meta = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in (getattr(node, "metadata", None) or {}).items()}
    vth = uniform(w, name, node, "v_threshold", "thresholds")
    r = uniform(w, name, node, "r", "resistances")
    if vth <= 0 or r <= 0 or np.any(array(w, name, node, "v_reset") != 0):
        raise problem("NS462", f"node '{name}' of '{w.path}' ({kind}) has threshold {vth:g}, r {r:g} and a reset "
                      "other than 0; nspec's neurons need positive ones and reset to 0")
    if kind == "LIF" and np.any(array(w, name, node, "v_leak") != 0):
        raise problem("NS462", f"node '{name}' of '{w.path}' leaks toward v_leak != 0; nspec's lif leaks toward 0",
                      "fold v_leak into the bias of the layer before it")
    s = r / vth
    if "nspec_neuron" in meta:
        at = f"the metadata of node '{name}' of '{w.path}'"
        if not isinstance(meta["nspec_neuron"], str) or not meta["nspec_neuron"].isidentifier():
            raise F.bad(at, "nspec_neuron", meta["nspec_neuron"], "the name of an nspec neuron kind")
        neuron = {"type": meta["nspec_neuron"]}
        neuron.update({k[len("nspec_"):]: _meta_value(v, at, k) for k, v in meta.items()
                       if k.startswith("nspec_") and k not in ("nspec_neuron", "nspec_stack", "nspec_layer",
                                                               "nspec_scale", "nspec_bias", "nspec_ensemble")})
        return neuron, F.real(meta.get("nspec_scale", s), at, "nspec_scale", 0, strict=True)
    if kind == "IF":
        w.warnings.append(Diagnostic("NS466", f"IF node '{name}' becomes loihi_spiking_relu neurons: reset to 0 "
                                     "as NIR's IF, but the voltage held at 0 or above", severity=Severity.WARNING))
        return {"type": "loihi_spiking_relu"}, s
    tau = uniform(w, name, node, "tau", "time constants")
    if tau <= 0:
        raise problem("NS462", f"node '{name}' of '{w.path}': field 'tau' is {tau:g}; a time constant is positive")
    tau = w.dialect.tau_in(tau, w.dt)
    w.warnings.append(Diagnostic("NS466", f"LIF node '{name}' becomes lif neurons with tau_ref 0 (NIR has no "
                                 "refractory period), integrated exactly over each step", severity=Severity.WARNING))
    return {"type": "lif", "tau_rc": tau, "tau_ref": 0.0, **floor_params(w.dialect)}, s


CONVERTERS = {"Affine": _dense, "Linear": _dense, "Conv2d": _conv, "Conv1d": _conv, "AvgPool2d": _pool,
              "SumPool2d": _pool, "Flatten": _flatten, "Scale": _scale, "IF": _neuron_node, "LIF": _neuron_node}

NO_PLACE = {  # node types a layer stack cannot hold, and why
    "LI": "a leaky integrator is a synapse between layers, which a layer stack does not have",
    "CubaLIF": "a current-based LIF filters its input with a synapse before the neuron, which a layer stack's "
               "neurons do not",
    "CubaLI": "a current-based leaky integrator is two synapses in a row, which a layer stack does not have",
    "Integrator": "an integrator holds state between layers, which a layer stack does not have",
    "I": "an integrator holds state between layers, which a layer stack does not have",
    "Threshold": "a threshold without a membrane (a Heaviside of its input) is no nspec neuron",
    "Delay": "nspec has no delay line",
    "NIRGraph": "a subgraph is read only as snnTorch's RLeaky / RSynaptic",
}


def settle(w: Walk) -> None:
    """The stack's neuron (its layers' most common; the others keep theirs) and scale (its first spiking
    layer's)."""
    from collections import Counter

    imp = w.imp
    if not imp.layers:
        raise problem("NS463", f"a chain of '{w.path}' has no layers (only scales): nspec has no layer for it")
    if w.neurons:
        common = Counter(repr(n) for _, n in w.neurons).most_common(1)[0][0]
        imp.neuron = next(n for _, n in w.neurons if repr(n) == common)
        for i, n in w.neurons:
            if repr(n) == common:
                del imp.layers[i]["neuron"]
        imp.scale_firing_rates = w.scales[0]
