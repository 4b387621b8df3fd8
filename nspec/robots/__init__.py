"""Robots: MuJoCo models bound to specs, tasks, host controllers and the closed loop.

``robot:`` in a spec names an MJCF file (relative to the spec), the sensors and
actuators the network sees, a task (moves targets, ends trials, records
metrics) and optionally a host controller. This package checks all of it
against the MJCF (:func:`check`, called by ``nspec validate`` and by
compilation), and runs it closed-loop with any target's ``Simulator.step()``
(:mod:`nspec.robots.loop`).

Modules: ``model`` (loading MJCF), ``binding`` (names -> indices, did-you-mean
diagnostics), ``camera`` (offscreen rendering), ``world`` (physics sub-steps,
instability), ``plugins`` (the task and controller registry), ``rover`` (the
rover task and its ideal controller), ``loop`` (the closed loop), ``artifact``
(what an artifact carries for its robot), ``cli`` (``nspec run`` for robot
specs, ``nspec dataset``), ``plots`` and ``video``.

The ``mujoco`` package is imported only by the modules that need it. Offscreen
rendering uses EGL unless ``MUJOCO_GL`` says otherwise; the choice has to be
made before mujoco is first imported, so it is made here, and the renderer
falls back to OSMesa when EGL cannot start (:mod:`nspec.robots.camera`).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from ..diagnostics import Diagnostic, Severity  # noqa: E402

__all__ = ["check", "available"]


def available() -> bool:
    """Whether the mujoco package can be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def check(loaded) -> list[Diagnostic]:
    """Check a loaded spec's robot block against its MJCF; [] without a robot block.

    Every name (joints, sensors, bodies, cameras, actuators, task and controller
    types and their parameters) is looked up, with did-you-mean notes at the
    spec line. Without the mujoco package the result is a single warning.
    """
    robot = loaded.spec.robot
    if robot is None:
        return []
    if not available():
        return [Diagnostic("NS500", "the robot block cannot be checked: the mujoco package is not installed",
                           loaded.loc(("robot", "mjcf")), "robot.mjcf", ("pip install 'nspec-neuro[mujoco]'",),
                           Severity.WARNING)]
    from .binding import check_spec

    return check_spec(loaded)
