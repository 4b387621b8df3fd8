"""The registry of named tasks and host controllers, and the checks of their parameters.

A spec names them as ``task: {type: NAME, ...}`` and ``controller: {type: NAME,
...}``; the keys beside ``type`` are the plugin's parameters. The registries
map names to "module:Class" and import only what is used.

A plugin class has ``Params``, a pydantic model of its parameters (unknown
keys are errors), and ``names(params) -> [(param, kind, name)]``, the MJCF
objects it needs (checked at validate time like the spec's own names). It is
built as ``Class(params, model)``.

Tasks: ``reset(world, rng)``, ``update(world)`` after every network step (move
targets, count), ``done`` (the trial ended), ``metrics() -> dict``,
``record(world) -> dict`` (per-step values for plots), ``truth(world) ->
ndarray`` (what a perception network should output, for datasets) and,
optionally, ``reference(world) -> {actuator: value}`` (an ideal command to
compare the controller with).

Controllers: ``control(world, task) -> {MJCF actuator name: value}``.
"""

from __future__ import annotations

import importlib
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from ..diagnostics import Diagnostic, did_you_mean, one_of
from . import model as mjcf

TASKS: dict[str, str] = {
    "rover_target": "nspec.robots.rover:RoverTarget",
    "arm_reach": "nspec.robots.arm:ArmReach",
}
CONTROLLERS: dict[str, str] = {
    "ideal_rover": "nspec.robots.rover:IdealRover",
    "osc_pd": "nspec.robots.arm:OSCPD",
    "osc_pid": "nspec.robots.arm:OSCPID",
}
REGISTRIES = {"task": TASKS, "controller": CONTROLLERS}


class Params(BaseModel):
    """Base of plugin parameter models: frozen, unknown keys rejected, inf and NaN rejected (NS218)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def register(kind: str, name: str, target: str) -> None:
    """Register a task or controller class as "module:Class" under ``name``."""
    REGISTRIES[kind][name] = target


def get(kind: str, name: str) -> type:
    module, _, attr = REGISTRIES[kind][name].partition(":")
    return getattr(importlib.import_module(module), attr)


def params_of(plugin) -> dict[str, Any]:
    """A spec Plugin block's parameters (everything beside ``type``)."""
    return {k: v for k, v in plugin.model_dump().items() if k != "type"}


def check(robot, model, locate) -> list[Diagnostic]:
    """Task and controller types, parameters and the MJCF names they use."""
    out: list[Diagnostic] = []
    for kind in ("task", "controller"):
        plugin = getattr(robot, kind)
        if plugin is None:
            continue
        base = ("robot", kind)
        registry = REGISTRIES[kind]
        if plugin.type not in registry:
            out.append(Diagnostic("NS502", f"unknown {kind} '{plugin.type}'", locate(base + ("type",)),
                                  f"robot.{kind}.type",
                                  tuple(n for n in (did_you_mean(plugin.type, registry), one_of(registry)) if n)))
            continue
        cls = get(kind, plugin.type)
        params, diags = parse(cls, plugin, locate, base)
        out.extend(diags)
        if params is None:
            continue
        for field, obj_kind, name in cls.names(params):
            if mjcf.find(model, obj_kind, name) < 0:
                options = mjcf.names(model, obj_kind)
                out.append(Diagnostic("NS501", f"{kind} '{plugin.type}': the MJCF has no {obj_kind} named '{name}'",
                                      locate(base + (field,)), f"robot.{kind}.{field}",
                                      tuple(n for n in (did_you_mean(name, options),) if n)))
    return out


def parse(cls, plugin, locate=lambda p: None, base=("robot", "task")) -> tuple[Any, list[Diagnostic]]:
    """The plugin's Params, or None and located diagnostics (NS110 unknown key, NS112 wrong value)."""
    raw = params_of(plugin)
    try:
        return cls.Params(**raw), []
    except ValidationError as e:
        out = []
        fields = sorted(cls.Params.model_fields)
        for err in e.errors():
            key = err["loc"][0] if err["loc"] else None
            path = base + ((key,) if key is not None else ())
            dotted = ".".join(str(p) for p in path)
            if err["type"] == "extra_forbidden":
                out.append(Diagnostic("NS110", f"unknown parameter '{key}' of {plugin.type}", locate(path), dotted,
                                      tuple(n for n in (did_you_mean(str(key), fields), one_of(fields)) if n)))
            else:
                code = "NS218" if err["type"] == "finite_number" else "NS112"
                out.append(Diagnostic(code, f"{plugin.type}.{key}: {err['msg']}", locate(path), dotted))
        return None, out
