"""Targets: each declares its capabilities, its pass pipeline and how to simulate a built graph.

A target module exposes ``CAPABILITIES`` (a :class:`Capabilities`),
``pipeline(options) -> list[str]`` and ``simulator(graph, options)``; optionally
``report(artifact) -> str`` (appended to the artifact's text report) and
``artifact_files(artifact) -> dict[name, str | bytes]`` (extra files written
into the artifact directory, atomically with the rest).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

TARGETS = {"cpu": "nspec.targets.cpu", "torch": "nspec.targets.torch", "loihi": "nspec.targets.loihi"}


@dataclass(frozen=True)
class Capabilities:
    neuron_types: frozenset[str]
    learning_rules: frozenset[str]
    dtypes: tuple[str, ...]
    features: frozenset[str]  # e.g. "host_nodes", "input_projection", "full_weights"


def get(name: str) -> ModuleType:
    if name not in TARGETS:
        raise KeyError(name)
    return importlib.import_module(TARGETS[name])
