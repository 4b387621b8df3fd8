"""The ``torch`` target: the built graph as a torch module running B independent copies (CPU or CUDA).

Same passes as ``cpu``; same step semantics (tested against ``cpu``: 1e-5 in
rate mode at float64, a stated tolerance when spiking). torch is imported only
when a simulator is made, so nspec without torch still validates and compiles.
Options: ``batch`` (B), ``device``, ``dtype`` (float32 default, float64),
``layer_mode`` (spiking | rate).

Unsupported: nothing in the IR today. Host functions (nodes, connection
functions) run on the host CPU with numpy each step, so on CUDA they cost a
device round trip per step.
"""

from __future__ import annotations

from .. import Capabilities
from .synapses import SYNAPSE_KERNELS  # noqa: F401  (read by the capability check)
from ..cpu import pipeline  # noqa: F401 - the same built graph as cpu

CAPABILITIES = Capabilities(
    neuron_types=frozenset({"lif", "lif_rate", "relu", "spiking_relu", "loihi_lif", "loihi_spiking_relu"}),
    learning_rules=frozenset({"pes"}),
    dtypes=("float32", "float64"),
    features=frozenset({"host_nodes", "input_projection", "full_weights", "layers", "batch", "cuda"}),
)




def require_torch():
    """Import torch, or raise an NS401 diagnostic saying how to get it."""
    try:
        import torch
    except ImportError:
        from ...diagnostics import Diagnostic, NSpecError

        raise NSpecError([Diagnostic("NS401", "the torch target needs the torch package: "
                                              "pip install 'nspec-neuro[torch]'")]) from None
    return torch


def simulator(graph, options: dict):
    require_torch()
    from .engine import Simulator

    return Simulator(graph, batch=options.get("batch", 1), device=options.get("device", "cpu"),
                     dtype=options.get("dtype", "float32"), layer_mode=options.get("layer_mode", "spiking"))
