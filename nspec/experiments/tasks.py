"""Tasks: registered, named drivers of a trial that report task metrics.

Without a task a trial runs ``simulator.run(duration)``. With ``task: {type: NAME,
...}`` in the experiment, the task's class drives the simulator (a host loop, a
MuJoCo robot) and returns the probe data and its own metrics, which the
experiment reads with ``{task: METRIC}``. Robot tasks register here as they are
written; the map is name -> "module:attribute", imported only when used.

A task class has ``METRICS`` (the names it reports), is built with the task's
parameters (the keys beside ``type``) and has
``run(simulator, duration, spec) -> (probe data dict with "t", metrics dict)``.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

TASKS: dict[str, str] = {
    "host_adapt": "nspec.experiments.host_tasks:HostAdapt",
    "arm_reach": "nspec.robots.arm:ArmExperiment",  # the adaptive arm's reaches (specs/arm/README.md)
}


class Task(Protocol):
    METRICS: tuple[str, ...]

    def __init__(self, params: dict[str, Any]) -> None: ...

    def run(self, simulator, duration: float, spec) -> tuple[dict, dict[str, float]]: ...


def register(name: str, target: str) -> None:
    """Register a task class by "module:attribute" (lazy) under ``name``."""
    TASKS[name] = target


def get(name: str) -> type:
    if name not in TASKS:
        raise KeyError(name)
    module, _, attr = TASKS[name].partition(":")
    return getattr(importlib.import_module(module), attr)
