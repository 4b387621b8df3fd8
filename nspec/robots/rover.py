"""The rover system: the ``rover_target`` task and the ``ideal_rover`` host controller.

Rover frame (specs/rover/rover.xml): x to the right, y forward, z up. With the
target at (x*, y*) in that frame and the steering hinge at q, the control law is

    u_accel = k_a min(||(x*, y*)||, 1)        u_steer = k_p (arctan2(-x*, y*) - q)

both saturated to the actuators' [-1, 1] (the "saturating gains" of the ideal
law): the paper's law (``law: paper``). It has no answer for a target inside the
rover's smallest turning circle: turning at full lock keeps a target's distance d from
the turn's centre, so one with d below the full-lock radius less the reach distance is
never reached, and the rover orbits it. ``law: turning_circle`` gates the steering angle
with

    h = (1 + tanh((d / rho - 1) / w)) / 2,   d = ||(|x*|, y*) - (c_x, c_y)||

d measured from the centre (c_x, c_y) of the full-lock turn on the target's side:
u_steer = k_p (h arctan2(-x*, y*) - q). Far from that centre h -> 1 (the paper's law);
near it h -> 0 and the rover drives straight on, which carries the target backwards,
out of the orbit circle, after which the rover turns back and reaches it. As k_p
saturates the motor, the rover goes straight only where h |arctan2| k_p < 1. u_accel
is the paper's. Both are smooth functions of (q, x*, y*) (specs/rover/README.md).

``rover_target`` warps the target whenever the rover's centre comes
within ``reach_distance`` of it, to a spot ``min_distance`` to ``max_distance``
from the rover in a uniformly random direction (optionally redrawn until it lies
within ``arena`` of the origin), and records targets reached, the time to each,
and the path length.
"""

from __future__ import annotations

from typing import Annotated, Literal

import mujoco
import numpy as np
from pydantic import Field, model_validator

from .plugins import Params

Positive = Annotated[float, Field(gt=0)]


# specs/rover/rover.xml turns at full lock about (+-0.41, -0.14) in the rover frame, radius 0.43 m
# (measured). With reach 0.2 m, a target with d < 0.43 - 0.2 = 0.23 m from that centre is orbited;
# rho = 0.55, w = 0.5 put the edge of the straight zone (h |arctan2| k_p = 1 at |arctan2| = 1.5,
# k_p = 10) at d = 0.22 m, with a transition 0.28 m wide that 4096 neurons decode
TURNING_CIRCLE = (0.41, -0.14, 0.55)
GATE_WIDTH = 0.5


def circle_gate(x: float, y: float, circle: tuple[float, float, float], width: float) -> float:
    """h = (1 + tanh((d / rho - 1) / width)) / 2: 0 at the full-lock centre on the target's side, 1 far away."""
    cx, cy, rho = circle
    return float(0.5 * (1.0 + np.tanh((np.hypot(abs(x) - cx, y - cy) / rho - 1.0) / width)))


def ideal_law(x: float, y: float, q: float, k_a: float, k_p: float,
              circle: tuple[float, float, float] | None = None, width: float = GATE_WIDTH) -> tuple[float, float]:
    """(u_steer, u_accel) from the target (x, y) in the rover frame and the steering angle q, saturated.

    With ``circle`` (the turning_circle law) the steering angle is gated by :func:`circle_gate`."""
    u_accel = k_a * min(float(np.hypot(x, y)), 1.0)
    gate = 1.0 if circle is None else circle_gate(x, y, circle, width)
    u_steer = k_p * (gate * float(np.arctan2(-x, y)) - q)
    return float(np.clip(u_steer, -1, 1)), float(np.clip(u_accel, -1, 1))


class LawParams(Params):
    """The law's gains and which law: the paper's, or the turning_circle extension."""

    k_a: float = 1.0
    k_p: float = 10.0
    law: Literal["paper", "turning_circle"] = "paper"
    circle: tuple[float, float, Positive] = TURNING_CIRCLE  # turning_circle: centre x, y and rho (m)
    width: Positive = GATE_WIDTH  # turning_circle: the gate's width, in units of rho

    def command(self, x: float, y: float, q: float) -> tuple[float, float]:
        return ideal_law(x, y, q, self.k_a, self.k_p, self.circle if self.law == "turning_circle" else None,
                         self.width)


class _Rover:
    """Ground truth shared by the task and the controller."""

    def __init__(self, p, model: mujoco.MjModel):
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, p.body)
        self.target = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, p.target)
        self.mocap = int(model.body_mocapid[self.target])
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, p.steering_joint)
        self.q_adr = int(model.jnt_qposadr[j])

    def target_rel(self, world) -> np.ndarray:
        """The target's (x, y) in the rover frame."""
        d = world.data
        rel = d.xmat[self.body].reshape(3, 3).T @ (d.mocap_pos[self.mocap] - d.xpos[self.body])
        return rel[:2].copy()

    def steering(self, world) -> float:
        return float(world.data.qpos[self.q_adr])


class RoverNames(Params):
    body: str = "chassis"
    target: str = "target"
    steering_joint: str = "steering_wheel"
    steer_actuator: str = "steer"
    drive_actuator: str = "drive"


def _names(p: RoverNames):
    return [("body", "body", p.body), ("target", "body", p.target), ("steering_joint", "joint", p.steering_joint),
            ("steer_actuator", "actuator", p.steer_actuator), ("drive_actuator", "actuator", p.drive_actuator)]


class IdealRover:
    """The control law from ground truth: the reference, and the driver while recording data."""

    class Params(RoverNames, LawParams):
        pass

    names = staticmethod(_names)

    def __init__(self, params: Params, model: mujoco.MjModel):
        self.p = params
        self.rover = _Rover(params, model)

    def control(self, world, task=None) -> dict[str, float]:
        x, y = self.rover.target_rel(world)
        steer, accel = self.p.command(x, y, self.rover.steering(world))
        return {self.p.steer_actuator: steer, self.p.drive_actuator: accel}


class RoverTarget:
    """Drive to a red sphere that warps away when reached."""

    METRICS = ("targets_reached", "mean_time_to_target", "path_length", "final_distance", "first_target_closed")

    class Params(RoverNames, LawParams):  # the law's parameters: the reference drawn beside the commands
        reach_distance: Positive = 0.2
        min_distance: Positive = 1.0
        max_distance: Positive = 2.5
        arena: Positive | None = None  # keep targets within this radius of the origin
        max_targets: Annotated[int, Field(ge=1)] | None = None  # the trial ends after this many
        seed: int | None = None  # of the target sequence; the spec's seed by default

        @model_validator(mode="after")
        def _order(self):
            if self.min_distance > self.max_distance:
                raise ValueError(f"min_distance ({self.min_distance:g}) is above max_distance "
                                 f"({self.max_distance:g})")
            return self

    names = staticmethod(_names)

    def __init__(self, params: Params, model: mujoco.MjModel):
        self.p = params
        self.rover = _Rover(params, model)

    # -- the trial ---------------------------------------------------------------------
    def reset(self, world, rng: np.random.Generator) -> None:
        self.rng = np.random.default_rng(self.p.seed) if self.p.seed is not None else rng
        self.reach_times: list[float] = []
        self.targets: list[tuple[float, float, float]] = []  # (time placed, x, y)
        self.path_length = 0.0
        self.last_xy = self.xy(world)
        self._warp(world)
        self.first_distance = float(np.hypot(*self.target_rel(world)))
        self.first_closest = self.first_distance

    def xy(self, world) -> np.ndarray:
        return world.data.xpos[self.rover.body][:2].copy()

    def target_rel(self, world) -> np.ndarray:
        return self.rover.target_rel(world)

    def _warp(self, world) -> None:
        here = self.xy(world)
        for _ in range(1000):
            angle = self.rng.uniform(0.0, 2.0 * np.pi)
            r = self.rng.uniform(self.p.min_distance, self.p.max_distance)
            spot = here + r * np.array([np.cos(angle), np.sin(angle)])
            if self.p.arena is None or np.hypot(*spot) <= self.p.arena:
                break
        d = world.data
        d.mocap_pos[self.rover.mocap][:2] = spot
        mujoco.mj_kinematics(world.model, d)
        self.targets.append((world.time, float(spot[0]), float(spot[1])))

    def update(self, world) -> None:
        xy = self.xy(world)
        self.path_length += float(np.hypot(*(xy - self.last_xy)))
        self.last_xy = xy
        distance = float(np.hypot(*(world.data.mocap_pos[self.rover.mocap][:2] - xy)))
        if not self.reach_times:
            self.first_closest = min(self.first_closest, distance)
        if distance < self.p.reach_distance:
            self.reach_times.append(world.time)
            self._warp(world)

    @property
    def done(self) -> bool:
        return self.p.max_targets is not None and len(self.reach_times) >= self.p.max_targets

    # -- what it reports -----------------------------------------------------------------
    def truth(self, world) -> np.ndarray:
        """The target's (x, y) in the rover frame, what the vision net should see."""
        return self.target_rel(world)

    def reference(self, world) -> dict[str, float]:
        x, y = self.target_rel(world)
        steer, accel = self.p.command(x, y, self.rover.steering(world))
        return {self.p.steer_actuator: steer, self.p.drive_actuator: accel}

    def record(self, world) -> dict[str, np.ndarray]:
        d = world.data
        return {"rover_xy": self.xy(world), "target_xy": d.mocap_pos[self.rover.mocap][:2].copy(),
                "target_rel": self.target_rel(world)}

    def metrics(self, world) -> dict:
        starts = [t for t, _, _ in self.targets[:len(self.reach_times)]]
        times = [b - a for a, b in zip(starts, self.reach_times)]
        final = float(np.hypot(*self.target_rel(world)))
        closed = 1.0 if self.reach_times else (self.first_distance - self.first_closest) / self.first_distance
        return {
            "targets_reached": len(self.reach_times),
            "reach_times": [round(t, 4) for t in self.reach_times],
            "time_to_target": [round(t, 4) for t in times],
            "mean_time_to_target": float(np.mean(times)) if times else None,
            "path_length": round(self.path_length, 4),
            "final_distance": round(final, 4),
            "first_target_distance": round(self.first_distance, 4),
            "first_target_closed": round(float(closed), 4),
            "targets": [[round(t, 4), round(x, 4), round(y, 4)] for t, x, y in self.targets],
        }
