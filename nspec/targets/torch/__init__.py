"""The ``torch`` target: the built graph as a torch module running B independent copies (CPU or CUDA).

Same passes as ``cpu``; same step semantics (tested against ``cpu``: 1e-5 in
rate mode at float64, a stated tolerance when spiking). torch is imported only
when a simulator is made, so nspec without torch still validates and compiles.
Options: ``batch`` (B), ``device``, ``dtype`` (float32 default, float64),
``layer_mode`` (spiking | rate), ``compile`` (the step compiled ahead of time
once, see engine.py), ``threads`` (torch's CPU threads while a step runs, 1).

Unsupported: nothing in the IR today. Host functions (nodes, connection
functions) run on the host CPU with numpy each step, so on CUDA they cost a
device round trip per step.
"""

from __future__ import annotations

from .. import Capabilities, all_ops, op_table, rules_table
from .synapses import SYNAPSE_KERNELS
from ..cpu import pipeline  # noqa: F401 - the same built graph as cpu
from .neurons import NEURON_KERNELS

CAPABILITIES = Capabilities(
    ops=op_table("torch", all_ops()),
    neurons=NEURON_KERNELS,
    layer_neurons=NEURON_KERNELS,
    synapses=SYNAPSE_KERNELS,
    learning_rules=rules_table("torch", ("pes",)),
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


def check_device(name) -> str:
    """``name`` if torch can run on it here (``cpu``, ``cuda``, ``cuda:N`` of a present GPU, ``mps`` where
    available); else NS431 naming the devices there are, never torch's own error."""
    torch = require_torch()
    from ...diagnostics import Diagnostic, NSpecError

    here = ["cpu"] + [f"cuda:{i}" for i in range(torch.cuda.device_count() if torch.cuda.is_available() else 0)]
    mps = getattr(torch.backends, "mps", None)
    if mps is not None and mps.is_available():
        here.append("mps")
    try:
        dev = torch.device(name) if isinstance(name, str) else None
    except (RuntimeError, ValueError, TypeError):
        dev = None
    ok = dev is not None and (dev.type == "cpu" or (dev.type == "cuda" and (
        f"cuda:{dev.index or 0}" in here)) or (dev.type == "mps" and "mps" in here))
    if not ok:
        raise NSpecError([Diagnostic("NS431", f"target 'torch' option 'device' cannot be {name!r}: it is not a "
                                              "device torch can run on here", notes=(f"valid here: {', '.join(here)}",))])
    return name


def simulator(graph, options: dict):
    require_torch()
    from .engine import Simulator

    return Simulator(graph, batch=options.get("batch", 1), device=check_device(options.get("device", "cpu")),
                     dtype=options.get("dtype", "float32"), layer_mode=options.get("layer_mode", "spiking"),
                     compile=options.get("compile", False), threads=options.get("threads", 1))


def __getattr__(name: str):
    """``LAYER_KERNELS``: the layer-op table (nspec/targets/torch/layers.py), imported on first use (torch)."""
    if name == "LAYER_KERNELS":
        from .layers import LAYER_KERNELS

        return LAYER_KERNELS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
