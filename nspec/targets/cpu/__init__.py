"""The ``cpu`` target: numpy/numba, float64 by default; the reference semantics for every other target."""

from __future__ import annotations

import numpy as np

from .. import Capabilities, all_ops, op_table, rules_table
from .kernels import NEURON_KERNELS

OPS = op_table("cpu", all_ops())
from .synapses import SYNAPSE_KERNELS

CAPABILITIES = Capabilities(
    ops=OPS,
    neurons=NEURON_KERNELS,
    layer_neurons=NEURON_KERNELS,
    synapses=SYNAPSE_KERNELS,
    learning_rules=rules_table("cpu", ("pes",)),
    dtypes=("float64", "float32"),
    features=frozenset({"host_nodes", "input_projection", "full_weights"}),
)


def pipeline(options: dict) -> list[str]:
    return [
        "capabilities",  # every NS401: what the graph uses that the target has no entry for
        "seed",         # every ensemble and noise input gets its own seed, derived from its name
        "fold_linear",  # remove pass-through/sum nodes between linear maps
        "prune",        # drop what no probe or output depends on
        "nef_build",    # gains, biases, encoders; decoders and full weights
    ]


def simulator(graph, options: dict):
    from .engine import Simulator

    return Simulator(graph, dtype=np.dtype(options.get("dtype", "float64")))


def __getattr__(name: str):
    """``LAYER_KERNELS``: the layer-op table (nspec/targets/cpu/layers.py), imported on first use (numba)."""
    if name == "LAYER_KERNELS":
        from .layers import LAYER_KERNELS

        return LAYER_KERNELS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
