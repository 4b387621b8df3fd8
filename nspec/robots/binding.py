"""Binding a spec's robot sensors and actuators to an MJCF model by name.

Each sensor becomes a reader ``world -> flat float array`` and each actuator a
writer ``(data, values)`` that clips to the actuator's ctrl range. Every name is
looked up once, here; a name the model lacks is an NS501 diagnostic at the spec
line with a did-you-mean note, a reading whose size differs from what the spec
declares is NS204.

Sensor readings:

- ``{joint: J, quantity: qpos|qvel}``: one value per hinge or slide joint;
- ``{sensor: S, dimensions: D}``: MuJoCo sensors' ``sensordata``, concatenated;
- ``{body: B, quantity: xpos|xquat|xvelp, frame: F}``: a body's position,
  orientation (w, x, y, z) or linear velocity, in the world frame or in body F's
  frame (position relative to F's origin, all expressed in F's axes);
- ``{cameras: [C...], size: [h, w]}``: RGB images of each camera, tiled side by
  side into one (h, w * n, 3) image with row 0 at the top, values in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import mujoco
import numpy as np

from ..diagnostics import Diagnostic, SourceLoc, did_you_mean, one_of
from ..schema import models as m
from . import model as mjcf

Locate = Callable[[tuple], "SourceLoc | None"]

QPOS_SIZE = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4,
             int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}
QVEL_SIZE = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3,
             int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}


# --------------------------------------------------------------------------- readers and writers


@dataclass(frozen=True)
class JointReader:
    field: str  # "qpos" or "qvel"
    index: np.ndarray

    def __call__(self, world) -> np.ndarray:
        return getattr(world.data, self.field)[self.index].copy()


@dataclass(frozen=True)
class SensorReader:
    index: np.ndarray

    def __call__(self, world) -> np.ndarray:
        return world.data.sensordata[self.index].copy()


@dataclass(frozen=True)
class BodyReader:
    body: int
    quantity: str  # xpos, xquat, xvelp
    frame: int | None  # a body id, or None for the world frame

    def __call__(self, world) -> np.ndarray:
        d = world.data
        if self.quantity == "xpos":
            v = d.xpos[self.body]
            if self.frame is not None:
                v = d.xmat[self.frame].reshape(3, 3).T @ (v - d.xpos[self.frame])
        elif self.quantity == "xquat":
            v = d.xquat[self.body]
            if self.frame is not None:
                inv = np.empty(4)
                mujoco.mju_negQuat(inv, d.xquat[self.frame])
                out = np.empty(4)
                mujoco.mju_mulQuat(out, inv, v)
                v = out
        else:
            vel = np.empty(6)
            mujoco.mj_objectVelocity(world.model, d, mujoco.mjtObj.mjOBJ_BODY, self.body, vel, 0)
            v = vel[3:]
            if self.frame is not None:
                v = d.xmat[self.frame].reshape(3, 3).T @ v
        return np.array(v, dtype=float)


@dataclass(frozen=True)
class CameraReader:
    """The tiled camera images; with ``fps``, rendered only when a new frame is due and held between.

    Frame k is rendered at the first network step n with n dt fps >= k (n = round(time / dt)),
    so the render times depend only on the step index, dt and fps; without fps, every step."""

    cameras: tuple[int, ...]
    size: tuple[int, int]
    fps: float | None = None

    def __call__(self, world) -> np.ndarray:
        if self.fps is None:
            return self.fresh(world)
        k = frame_index(world.time, world.dt, self.fps)
        return world.held((self.cameras, self.size), k, lambda: self.fresh(world))

    def fresh(self, world) -> np.ndarray:
        """The images rendered now, whatever the frame rate: flat float32 in [0, 1]."""
        return world.render(self.cameras, self.size).astype(np.float32).ravel() / 255.0

    def image(self, world) -> np.ndarray:
        """The tiled uint8 image, (h, w * n, 3), rendered now."""
        return world.render(self.cameras, self.size)


def frame_index(time: float, dt: float, fps: float) -> int:
    """The camera frame showing at network step round(time / dt): floor(n dt fps), to 1e-9."""
    n = int(round(time / dt))
    return int(np.floor(n * dt * fps + 1e-9))


@dataclass(frozen=True)
class ActuatorWriter:
    index: np.ndarray
    low: np.ndarray  # -inf where the actuator has no ctrl range
    high: np.ndarray

    def __call__(self, data, value) -> None:
        data.ctrl[self.index] = np.clip(value, self.low, self.high)


@dataclass
class Bindings:
    sensors: dict[str, Any]
    actuators: dict[str, ActuatorWriter]

    def read(self, world, names=None) -> dict[str, np.ndarray]:
        return {n: self.sensors[n](world) for n in (self.sensors if names is None else names)}


# --------------------------------------------------------------------------- binding


class _Binder:
    def __init__(self, model: mujoco.MjModel, locate: Locate | None):
        self.model = model
        self.locate = locate or (lambda path: None)
        self.diags: list[Diagnostic] = []

    def err(self, code: str, msg: str, path: tuple, *notes: str | None) -> None:
        self.diags.append(Diagnostic(code, msg, self.locate(path), ".".join(str(p) for p in path),
                                     tuple(n for n in notes if n)))

    def lookup(self, kind: str, name: str, path: tuple) -> int:
        i = mjcf.find(self.model, kind, name)
        if i < 0:
            options = mjcf.names(self.model, kind)
            self.err("NS501", f"the MJCF has no {kind} named '{name}'", path,
                     did_you_mean(name, options), one_of(options) if len(options) <= 12 else None)
        return i

    def names_of(self, value, path: tuple) -> list[tuple[str, tuple]]:
        if isinstance(value, (list, tuple)):
            return [(v, path + (i,)) for i, v in enumerate(value)]
        return [(value, path)]

    def joint(self, name: str, s: m.JointSensor, path: tuple) -> JointReader | None:
        index = []
        for jn, p in self.names_of(s.joint, path + ("joint",)):
            j = self.lookup("joint", jn, p)
            if j < 0:
                continue
            kind = int(self.model.jnt_type[j])
            n = (QPOS_SIZE if s.quantity == "qpos" else QVEL_SIZE)[kind]
            if n != 1:
                self.err("NS204", f"joint '{jn}' is a {mujoco.mjtJoint(kind).name[6:].lower()} joint with {n} "
                         f"{s.quantity} values; a joint sensor reads one value per hinge or slide joint", p,
                         "read the body it moves instead: {body: NAME, quantity: xpos}")
                continue
            adr = self.model.jnt_qposadr[j] if s.quantity == "qpos" else self.model.jnt_dofadr[j]
            index.append(int(adr))
        return JointReader(s.quantity, np.array(index, dtype=int)) if len(index) == self._count(s.joint) else None

    @staticmethod
    def _count(value) -> int:
        return len(value) if isinstance(value, (list, tuple)) else 1

    def sensor(self, name: str, s: m.MujocoSensor, path: tuple) -> SensorReader | None:
        index: list[int] = []
        found = 0
        for sn, p in self.names_of(s.sensor, path + ("sensor",)):
            i = self.lookup("sensor", sn, p)
            if i < 0:
                continue
            found += 1
            adr, dim = int(self.model.sensor_adr[i]), int(self.model.sensor_dim[i])
            index.extend(range(adr, adr + dim))
        if found != self._count(s.sensor):
            return None
        declared = s.dimensions if s.dimensions is not None else self._count(s.sensor)
        if len(index) != declared:
            where = path + ("dimensions",) if s.dimensions is not None else path + ("sensor",)
            self.err("NS204", f"sensors.{name} reads {len(index)} value(s) from the MJCF but declares {declared}",
                     where, f"write dimensions: {len(index)}")
            return None
        return SensorReader(np.array(index, dtype=int))

    def body(self, name: str, s: m.BodySensor, path: tuple) -> BodyReader | None:
        b = self.lookup("body", s.body, path + ("body",))
        f = self.lookup("body", s.frame, path + ("frame",)) if s.frame is not None else None
        if b < 0 or (f is not None and f < 0):
            return None
        return BodyReader(b, s.quantity, f)

    def cameras(self, name: str, s: m.CameraSensor, path: tuple) -> CameraReader | None:
        ids = [self.lookup("camera", c, p) for c, p in self.names_of(s.cameras, path + ("cameras",))]
        if any(i < 0 for i in ids):
            return None
        return CameraReader(tuple(ids), tuple(s.size), s.fps)

    def actuator(self, name: str, a: m.Actuator, path: tuple) -> ActuatorWriter | None:
        ids = [self.lookup("actuator", n, p) for n, p in self.names_of(a.actuator, path + ("actuator",))]
        if any(i < 0 for i in ids):
            return None
        ids_a = np.array(ids, dtype=int)
        limited = self.model.actuator_ctrllimited[ids_a].astype(bool)
        rng = self.model.actuator_ctrlrange[ids_a]
        return ActuatorWriter(ids_a, np.where(limited, rng[:, 0], -np.inf), np.where(limited, rng[:, 1], np.inf))


READERS = {m.JointSensor: "joint", m.MujocoSensor: "sensor", m.BodySensor: "body", m.CameraSensor: "cameras"}


def bind(robot: m.Robot, model: mujoco.MjModel, locate: Locate | None = None) -> tuple[Bindings | None,
                                                                                        list[Diagnostic]]:
    """Readers for every sensor and writers for every actuator; None and diagnostics on unknown names."""
    b = _Binder(model, locate)
    sensors, actuators = {}, {}
    for name, s in robot.sensors.items():
        path = ("robot", "sensors", name)
        r = getattr(b, READERS[type(s)])(name, s, path)
        if r is not None:
            sensors[name] = r
    for name, a in robot.actuators.items():
        w = b.actuator(name, a, ("robot", "actuators", name))
        if w is not None:
            actuators[name] = w
    if b.diags:
        return None, b.diags
    return Bindings(sensors, actuators), []


def check_spec(loaded) -> list[Diagnostic]:
    """Everything about a loaded spec's robot block that needs the MJCF (see nspec.robots.check)."""
    from . import plugins

    robot = loaded.spec.robot
    model, diags = mjcf.load(loaded.base_dir / robot.mjcf, loaded.loc(("robot", "mjcf")), root=loaded.root)
    if model is None:
        return diags
    locate = loaded.loc
    _, diags = bind(robot, model, locate)
    return diags + plugins.check(robot, model, locate)
