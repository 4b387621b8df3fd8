"""The ``ref`` target: the executable definition of nspec's semantics, in plain float64 numpy.

One readable numpy function per op class (nspec/targets/ref/engine.py), run in
the documented step order; neurons step through their kind's own reference
step. It is slow and meant to be read and tested against: ``cpu`` (numba),
``torch`` and the loihi target's host side are tested against it on the same
built graphs, each with a stated tolerance. Same passes as ``cpu``.

Capabilities: every op class the engine has a step for, every registered neuron,
synapse and layer kind (their reference steps), PES; float64 only.
"""

from __future__ import annotations

from .. import Capabilities, rules_table
from ..cpu import pipeline  # noqa: F401 - the same built graph as cpu
from .engine import NEURON_STEPS, STEPS, SYNAPSE_STEPS

CAPABILITIES = Capabilities(
    ops=STEPS,
    neurons=NEURON_STEPS,
    layer_neurons=NEURON_STEPS,
    synapses=SYNAPSE_STEPS,
    learning_rules=rules_table("ref", ("pes",)),
    dtypes=("float64",),
    features=frozenset({"host_nodes", "input_projection", "full_weights"}),
)


def simulator(graph, options: dict):
    from .engine import Simulator

    return Simulator(graph)
