"""The ``cpu`` target: numpy/numba, float64 by default; the reference semantics for every other target."""

from __future__ import annotations

import numpy as np

from .. import Capabilities
from .synapses import SYNAPSE_KERNELS  # noqa: F401  (read by the capability check)

CAPABILITIES = Capabilities(
    neuron_types=frozenset({"lif", "lif_rate", "relu", "spiking_relu", "loihi_lif", "loihi_spiking_relu"}),
    learning_rules=frozenset({"pes"}),
    dtypes=("float64", "float32"),
    features=frozenset({"host_nodes", "input_projection", "full_weights"}),
)


def pipeline(options: dict) -> list[str]:
    return [
        "seed",         # every ensemble and noise input gets its own seed, derived from its name
        "fold_linear",  # remove pass-through/sum nodes between linear maps
        "prune",        # drop what no probe or output depends on
        "nef_build",    # gains, biases, encoders; decoders and full weights
    ]


def simulator(graph, options: dict):
    from .engine import Simulator

    return Simulator(graph, dtype=np.dtype(options.get("dtype", "float64")))
