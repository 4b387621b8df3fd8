"""nspec's intermediate representation: frozen ops over named signals."""

from .connection import Connection, Solver, Synapse
from .core import OP_TYPES, Graph, Op, Signal, frozen_array, op_fields
from .ensemble import Dist, Ensemble, Neuron, Projection
from .io import Sink, Source
from .learning import PES
from . import layers  # noqa: F401  (registers the layer ops)
from .node import Node
from .probe import Probe

__all__ = [
    "OP_TYPES", "Connection", "Dist", "Ensemble", "Graph", "Neuron", "Node", "Op", "PES", "Probe",
    "Projection", "Signal", "Sink", "Solver", "Source", "Synapse", "frozen_array", "op_fields",
]
