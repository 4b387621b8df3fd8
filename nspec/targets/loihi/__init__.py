"""The ``loihi`` target: host/chip split, fixed point, core allocation, and an integer-exact emulator.

No chip is reachable, so ``simulator`` returns the emulator (:mod:`.emulator`),
which runs the chip part with the chip's integer arithmetic and the host part
on the ``cpu`` engine in the same step loop. Hardware limits and number
formats come from a profile file (:mod:`.profile`), selected under
``targets: loihi: profile:`` (shipped: ``loihi1``, ``loihi2``). The compile
output describes what would be loaded onto the board: ``board.json``,
``report.html`` and ``resources.json``; its report predicts the chip's energy
and time per step, which a run counts (:mod:`.energy`, ``cost.json``).
The chip's objects are a typed IR (:mod:`.chip`), verified (:mod:`.verify`)
and printed after every pass.
"""

from __future__ import annotations

from .. import Capabilities, all_ops, op_table, rules_table
from ..cpu import CAPABILITIES as HOST  # the host side runs on the cpu engine
from . import chip  # noqa: F401  (registers the chip IR's types with the artifact decoder)
from .passes.loihi_neurons import NEURON_KERNELS
from .split import host_ops
from .synapses import SYNAPSE_KERNELS

CAPABILITIES = Capabilities(
    ops=op_table("loihi", all_ops()),
    neurons=NEURON_KERNELS,  # on the chip; lif and spiking_relu run as their chip versions (pass loihi_neurons)
    layer_neurons=HOST.neurons,  # checked as the host's: the chip takes a layer's neurons or leaves it to the host
    synapses=SYNAPSE_KERNELS,
    learning_rules=rules_table("loihi", ("pes",)),
    dtypes=("int",),
    features=frozenset({"host_nodes", "full_weights", "input_projection"}),  # projections: on the host (split.py)
    placement=host_ops,  # what pass loihi_split put on the host is checked against the host's tables
    host=HOST,
)


# Where the loihi target differs from the float targets beyond what its quantisation bound allows (the compile
# report's "conformance" lines, :mod:`.bounds`), by design; bench/conformance.py and tests/test_conformance.py
# count a pair outside its bound under one of these, each with its own test.
DEVIATIONS = {
    "input-clip": "a host value goes to the chip as on/off spike rates rho (1 +- y / radius), clipped at +-1: a "
                  "value beyond an ensemble's radius reaches the chip as the radius, where cpu passes it on",
}


def pipeline(options: dict) -> list[str]:
    return [
        "seed",            # every ensemble and noise input gets its own seed, derived from its name
        "fold_linear",     # remove pass-through/sum nodes between linear maps
        "prune",           # drop what no probe or output depends on
        "loihi_split",     # placement: chip or host per object (on_host, strict, NS440); read the profile
        "capabilities",    # every NS401: kinds and ops the chip, or the host for what runs there, lacks
        "loihi_neurons",   # chip ensembles: lif -> loihi_lif, spiking_relu -> loihi_spiking_relu
        "nef_build",       # gains, biases, encoders; decoders solved with the Loihi rate curves
        "loihi_groups",    # compartment groups: ensembles, on/off inputs, decode neurons, readouts; float tables
        "loihi_blocks",    # split each group into blocks that fit one core
        "loihi_quantise",  # fixed point: block thresholds and biases, integer synapse tables, on-chip PES
        "loihi_allocate",  # pack blocks into cores and chips (first_fit or optimal)
    ]


def simulator(graph, options: dict):
    from .emulator import Emulator

    return Emulator(graph, seed=options.get("emulator_seed"))


def report(artifact) -> str:
    from .board import text_report

    return text_report(artifact.graph)


def artifact_files(artifact) -> dict:
    from .board import artifact_files as files

    return files(artifact.graph)


def __getattr__(name: str):
    """``LAYER_KERNELS``: cpu's layer-op table. Whatever layer the chip cannot run runs on the host's cpu engine
    (pass loihi_split, :mod:`.layers`), so a layer op is refused (NS401) only where the host lacks it."""
    if name == "LAYER_KERNELS":
        from ..cpu.layers import LAYER_KERNELS

        return LAYER_KERNELS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
