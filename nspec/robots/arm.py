"""The adaptive arm: operational-space host controllers, the ``arm_reach`` task and the reaching experiment.

Notation (all from MuJoCo, on a copy of the model whose payload has no mass,
so the payload is the load the controllers do not know about):
q, dq joint angles and velocities (6); x, dx the hand site's position and
velocity (3); J = dx/dq the site's 3 x 6 position Jacobian; M(q) the joint-space
mass matrix; b(q, dq) = C(q, dq) dq + g(q) MuJoCo's bias force (Coriolis,
centrifugal and gravity, ``qfrc_bias``).

Operational-space control (Khatib 1987), position only:

    Mx      = (J M^-1 J^T)^-1                         task-space inertia (3 x 3; singular
                                                      directions, eigenvalues of J M^-1 J^T
                                                      below ``singular``, get no inertia)
    F       = kp (x* - x) + kv (dx* - dx)             desired task-space acceleration (PD)
    u_pd    = J^T Mx F                                the task-space PD as joint torques
    Jbar    = M^-1 J^T Mx                             dynamically consistent inverse of J
    N       = I - J^T Jbar^T                          null-space projector for torques
    u_null  = N M (-kn dq)                            null-space damping
    u       = u_pd + u_null + b(q, dq)                gravity and bias compensation

The PID variant adds an integrated task-space error, reset at the start of each
reach:  F = kp e + kv de + ki I,  I = sum over steps of e dt (clipped to
+-``i_max`` per axis), e = x* - x.

The adaptive controller is the PD controller plus a network: every control step
``u_adapt = simulator.step({q, dq, error: -u_pd})`` and u + u_adapt goes to the
motors. In the network u_adapt = d . a(sphere(q, dq)) and PES moves the
decoders d <- d - kappa dt / n a (x) error = d + kappa dt / n a (x) u_pd, so the
network learns the torque the PD part keeps having to supply (the payload).

The ``arm_reach`` task repeats one reach: the arm starts at rest at ``start``
(joint angles), the ideal path is the straight line from the hand's start
position p0 to ``target`` traversed with a minimum-jerk profile

    x*(t) = p0 + s(t/T) (target - p0),  s(r) = 10 r^3 - 15 r^4 + 6 r^5 (r <= 1), 1 after,

T = ``move_time``; a reach lasts ``reach_time`` >= T; then the arm is put back
at ``start`` (at rest) and the next reach begins; the network is not reset, so
learning is continuous. The error of a reach is the integrated distance of the
hand from the ideal path, E = sum over the reach's control steps of
||x(t) - x*(t)|| dt (metre seconds). :class:`ArmExperiment` normalises it:
100 (E - E_pd,0) / (E_pd,m - E_pd,m0), with E_pd,0 the PD controller's error
without the payload and E_pd,m with it (both deterministic, computed by the
same task beside the trial).
"""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path
from typing import Annotated, Any

import mujoco
import numpy as np
from pydantic import Field, model_validator

from .plugins import Params

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
JOINTS = ("j0", "j1", "j2", "j3", "j4", "j5")
MOTORS = ("m0", "m1", "m2", "m3", "m4", "m5")


class ArmNames(Params):
    site: str = "ee"
    payload: str = "payload"
    joints: list[str] = list(JOINTS)
    actuators: list[str] = list(MOTORS)

    @model_validator(mode="after")
    def _sizes(self):
        if len(self.joints) != len(self.actuators):
            raise ValueError(f"{len(self.joints)} joints but {len(self.actuators)} actuators")
        return self


def _names(p: ArmNames):
    return ([("site", "site", p.site), ("payload", "body", p.payload)]
            + [("joints", "joint", j) for j in p.joints] + [("actuators", "actuator", a) for a in p.actuators])


def projection_from_limits(model: mujoco.MjModel, joints=JOINTS, velocity_scale: float = 3.0):
    """(means, scales) of the hypersphere projection of (q, dq) from the MJCF's joint limits.

    A limited joint [lo, hi] gets mean (lo + hi) / 2 and scale (hi - lo) / 2; an
    unlimited hinge mean 0 and scale pi; velocities mean 0 and ``velocity_scale``.
    """
    means, scales = [], []
    for name in joints:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        lo, hi = model.jnt_range[j]
        if model.jnt_limited[j]:
            means.append(float((lo + hi) / 2))
            scales.append(float((hi - lo) / 2))
        else:
            means.append(0.0)
            scales.append(math.pi)
    n = len(joints)
    return means + [0.0] * n, scales + [float(velocity_scale)] * n


class ArmDynamics:
    """Kinematics and dynamics of the arm from a copy of the model with a massless payload."""

    def __init__(self, model: mujoco.MjModel, p: ArmNames):
        self.model = copy.deepcopy(model)
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, p.payload)
        self.model.body_mass[body] = 0.0  # the payload is the unmodelled load
        self.model.body_inertia[body] = 0.0
        self.data = mujoco.MjData(self.model)
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, p.site)
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in p.joints]
        self.qpos = np.array([model.jnt_qposadr[j] for j in ids])
        self.dof = np.array([model.jnt_dofadr[j] for j in ids])
        self.act = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in p.actuators])
        nv = self.model.nv
        self.jacp = np.zeros((3, nv))
        self.M = np.zeros((nv, nv))
        self.MinvJT = np.zeros((3, nv))
        self.eye = np.eye(len(ids))

    def update(self, data: mujoco.MjData) -> None:
        """Copy the robot's state and compute positions, the mass matrix, J and the bias forces."""
        d = self.data
        d.qpos[:] = data.qpos
        d.qvel[:] = data.qvel
        mujoco.mj_fwdPosition(self.model, d)
        mujoco.mj_fwdVelocity(self.model, d)
        mujoco.mj_jacSite(self.model, d, self.jacp, None, self.site)
        mujoco.mj_fullM(self.model, d, self.M)
        mujoco.mj_solveM(self.model, d, self.MinvJT, self.jacp)  # rows of (M^-1 J^T)^T

    @property
    def x(self) -> np.ndarray:
        return self.data.site_xpos[self.site]

    def dx(self) -> np.ndarray:
        return self.jacp @ self.data.qvel


class OSCPD:
    """Operational-space PD control of the hand position with gravity/bias compensation and null-space damping.

    u = J^T Mx (kp (x* - x) + kv (dx* - dx)) + N M (-kn dq) + b(q, dq), with
    Mx = (J M^-1 J^T)^-1, N = I - J^T (M^-1 J^T Mx)^T; everything from a copy of
    the model without the payload (see the module docstring). The setpoint
    (x*, dx*) comes from the task's ``setpoint(world)``; without a task it holds
    the hand where it was when the controller first ran. ``last_pd`` is u_pd =
    J^T Mx F of the last step, the adaptive network's training signal.
    """

    class Params(ArmNames):
        kp: Positive = 100.0  # 1/s^2
        kv: NonNegative = 20.0  # 1/s; 2 sqrt(kp) is critical damping
        kn: NonNegative = 10.0  # 1/s, null-space damping
        singular: Positive = 1e-3  # eigenvalues of J M^-1 J^T below this get no task-space inertia

    names = staticmethod(_names)

    def __init__(self, params: Params, model: mujoco.MjModel):
        self.p = params
        self.dyn = ArmDynamics(model, params)
        self.last_pd = np.zeros(len(params.joints))
        self.hold: np.ndarray | None = None

    def reset(self) -> None:
        self.hold = None

    def task_force(self, e: np.ndarray, de: np.ndarray, dt: float) -> np.ndarray:
        return self.p.kp * e + self.p.kv * de

    def torques(self, world, task=None) -> np.ndarray:
        """The joint torques u (one per joint, in the order of ``joints``)."""
        dyn = self.dyn
        dyn.update(world.data)
        if task is not None and hasattr(task, "setpoint"):
            target, dtarget = task.setpoint(world)
        else:
            if self.hold is None:
                self.hold = dyn.x.copy()
            target, dtarget = self.hold, np.zeros(3)
        e = target - dyn.x
        de = dtarget - dyn.dx()
        J = dyn.jacp[:, dyn.dof]
        MinvJT = dyn.MinvJT[:, dyn.dof].T  # (n, 3)
        w, V = np.linalg.eigh(J @ MinvJT)  # J M^-1 J^T
        inv = np.where(w > self.p.singular, 1.0 / np.maximum(w, self.p.singular), 0.0)
        Mx = (V * inv) @ V.T
        F = self.task_force(e, de, world.dt)
        u_pd = J.T @ (Mx @ F)
        M = dyn.M[np.ix_(dyn.dof, dyn.dof)]
        N = dyn.eye - J.T @ (MinvJT @ Mx).T
        dq = world.data.qvel[dyn.dof]
        u_null = N @ (M @ (-self.p.kn * dq))
        self.last_pd = u_pd
        return u_pd + u_null + dyn.data.qfrc_bias[dyn.dof]

    def control(self, world, task=None) -> dict[str, float]:
        u = self.torques(world, task)
        return {a: float(v) for a, v in zip(self.p.actuators, u)}


class OSCPID(OSCPD):
    """The operational-space PD controller plus an integrated task-space error.

    F = kp e + kv de + ki I with e = x* - x and I = sum_steps e dt, each axis
    clipped to +-i_max; u = J^T Mx F + N M (-kn dq) + b(q, dq) as in
    :class:`OSCPD`. I restarts at zero at every new reach of the task (and on
    ``reset()``).
    """

    class Params(OSCPD.Params):
        ki: NonNegative = 200.0  # 1/s^3
        i_max: Positive = 0.1  # m s

    def __init__(self, params: Params, model: mujoco.MjModel):
        super().__init__(params, model)
        self.integral = np.zeros(3)
        self._reach = None

    def reset(self) -> None:
        super().reset()
        self.integral[:] = 0.0

    def torques(self, world, task=None) -> np.ndarray:
        reach = getattr(task, "reach", None)
        if reach != self._reach:
            self.integral[:] = 0.0
            self._reach = reach
        return super().torques(world, task)

    def task_force(self, e: np.ndarray, de: np.ndarray, dt: float) -> np.ndarray:
        self.integral = np.clip(self.integral + e * dt, -self.p.i_max, self.p.i_max)
        return self.p.kp * e + self.p.kv * de + self.p.ki * self.integral


def min_jerk(r: float) -> tuple[float, float]:
    """s(r) = 10 r^3 - 15 r^4 + 6 r^5 on [0, 1] (1 after) and ds/dr."""
    if r >= 1.0:
        return 1.0, 0.0
    r = max(r, 0.0)
    return 10 * r**3 - 15 * r**4 + 6 * r**5, 30 * r**2 - 60 * r**3 + 30 * r**4


class ArmReach:
    """Repeated reaches from ``start`` to ``target`` along a straight minimum-jerk path (module docstring).

    Metrics: ``reaches`` (done), ``errors`` (E of each, m s), ``error_first``,
    ``error_last``, ``error_mean``.
    """

    METRICS = ("reaches", "error_first", "error_last", "error_mean")

    class Params(ArmNames):
        start: Annotated[list[float], Field(min_length=1)] = [-0.3, 0.7, 1.2, 0.0, 1.0, 0.0]
        target: Annotated[list[float], Field(min_length=3, max_length=3)] = [0.35, 0.3, 0.42]
        payload_mass: NonNegative = 0.9  # kg, set on the payload body at reset
        move_time: Positive = 1.0  # s, T of the minimum-jerk profile
        reach_time: Positive = 1.5  # s per reach
        reaches: Annotated[int, Field(ge=1)] = 50
        target_body: str = "target"
        adapt: bool = False  # whether the experiment adds the network's output (read by ArmExperiment)

        @model_validator(mode="after")
        def _check(self):
            if len(self.start) != len(self.joints):
                raise ValueError(f"start has {len(self.start)} angles for {len(self.joints)} joints")
            if self.reach_time < self.move_time:
                raise ValueError(f"reach_time ({self.reach_time:g}) is below move_time ({self.move_time:g})")
            return self

    @staticmethod
    def names(p):
        return _names(p) + [("target_body", "body", p.target_body)]

    def __init__(self, params: Params, model: mujoco.MjModel):
        self.p = params
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, params.site)
        self.payload = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, params.payload)
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in params.joints]
        self.qpos = np.array([model.jnt_qposadr[j] for j in ids])
        self.dof = np.array([model.jnt_dofadr[j] for j in ids])
        tb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, params.target_body)
        self.mocap = int(model.body_mocapid[tb])
        self.target = np.asarray(params.target, float)

    def reset(self, world, rng=None) -> None:
        world.model.body_mass[self.payload] = self.p.payload_mass
        self.reach = 0
        self.errors: list[float] = []
        self._place(world)

    def _place(self, world) -> None:
        d = world.data
        d.qpos[self.qpos] = self.p.start
        d.qvel[:] = 0.0
        d.mocap_pos[self.mocap] = self.target
        mujoco.mj_forward(world.model, d)
        self.t0 = world.time
        self.p0 = d.site_xpos[self.site].copy()
        self.error = 0.0

    def setpoint(self, world) -> tuple[np.ndarray, np.ndarray]:
        """(x*, dx*) of the ideal path at the current time."""
        T = self.p.move_time
        s, ds = min_jerk((world.time - self.t0) / T)
        delta = self.target - self.p0
        return self.p0 + s * delta, (ds / T) * delta

    def update(self, world) -> None:
        """After a physics step: integrate the distance from the path; start the next reach when due."""
        ideal, _ = self.setpoint(world)
        self.error += float(np.linalg.norm(world.data.site_xpos[self.site] - ideal)) * world.dt
        if world.time - self.t0 >= self.p.reach_time - 1e-9:
            self.errors.append(self.error)
            self.reach += 1
            if not self.done:
                self._place(world)

    @property
    def done(self) -> bool:
        return self.reach >= self.p.reaches

    def record(self, world) -> dict[str, np.ndarray]:
        return {"hand": world.data.site_xpos[self.site].copy(), "ideal": self.setpoint(world)[0]}

    def truth(self, world) -> np.ndarray:
        return self.setpoint(world)[0]

    def metrics(self, world=None) -> dict[str, Any]:
        e = self.errors
        return {"reaches": len(e), "errors": [round(x, 6) for x in e],
                "error_first": e[0] if e else None, "error_last": e[-1] if e else None,
                "error_mean": float(np.mean(e)) if e else None}


# --------------------------------------------------------------------------- the closed loop


def reach_loop(setup, sim=None, *, net_inputs=("q", "dq"), error_input="ctrl_error", output="u_adapt",
               host_projection: tuple[str, np.ndarray, np.ndarray] | None = None, error_gain: float = 1.0,
               timings: bool = True) -> dict[str, Any]:
    """Run the task's reaches with its controller; with ``sim`` add the network's output to the torques.

    Each control step: u = controller.torques(); with a network, u_adapt =
    sim.step({q, dq, error: -u_pd}) and u += u_adapt; the motors take u
    (clipped to their ctrl ranges); physics advances one dt; the task updates.
    With ``host_projection = (input, means, scales)`` the host projects (q, dq)
    onto the sphere itself (for targets without the ``input_projection``
    feature) and the network gets {input: to_sphere((q, dq)), error: -u_pd};
    that projection counts as network time. ``error_gain`` scales the error
    (with the learning rate scaled by its inverse PES learns the same on cpu;
    on loihi it keeps the x100-scaled, +-127-clipped chip error in range).
    Returns the task's metrics and, with ``timings``, the per-step wall times
    (microseconds) of the controller and of the network.
    """
    from ..nef.projection import to_sphere

    world, task, ctrl = setup.world, setup.task, setup.controller
    dyn = ctrl.dyn
    lo = world.model.actuator_ctrlrange[dyn.act, 0]
    hi = world.model.actuator_ctrlrange[dyn.act, 1]
    steps = int(round(task.p.reaches * task.p.reach_time / world.dt)) + task.p.reaches
    t_ctrl = np.zeros(steps)
    t_net = np.zeros(steps)
    d = world.data
    clock = time.perf_counter
    n = 0
    while not task.done and n < steps:
        a = clock()
        u = ctrl.torques(world, task)
        b = clock()
        if sim is not None:
            if host_projection is None:
                feed = {net_inputs[0]: d.qpos[dyn.qpos], net_inputs[1]: d.qvel[dyn.dof]}
            else:
                name, means, scales = host_projection
                feed = {name: to_sphere(np.concatenate([d.qpos[dyn.qpos], d.qvel[dyn.dof]]), means, scales)}
            feed[error_input] = -error_gain * ctrl.last_pd
            out = sim.step(feed)
            u = u + out[output]
        c = clock()
        d.ctrl[dyn.act] = np.clip(u, lo, hi)
        world.step()
        task.update(world)
        t_ctrl[n] = b - a
        t_net[n] = c - b
        n += 1
    out = task.metrics(world)
    out["steps"] = n
    if timings:
        out["ctrl_us"] = t_ctrl[:n] * 1e6
        out["net_us"] = t_net[:n] * 1e6
    return out


def setup_from_spec(loaded, overrides: dict | None = None, seed: int = 0):
    """A robot Setup from a checked spec; ``overrides`` replace task parameters (e.g. payload_mass)."""
    from ..schema import models as m
    from .loop import setup

    robot = loaded.spec.robot
    if overrides:
        task = m.Plugin(**{**robot.task.model_dump(), **overrides})
        robot = robot.model_copy(update={"task": task})
    return setup(robot, Path(loaded.base_dir) / robot.mjcf, loaded.spec.dt, seed, root=loaded.root)


def pd_baseline(loaded, payload_mass: float) -> float:
    """Reach error (m s) of the spec's reach with the PD controller (its gains; no network) at ``payload_mass``.

    PD control is deterministic and learns nothing, so one reach stands for all of them.
    """
    from .plugins import params_of

    s = setup_from_spec(loaded, {"payload_mass": float(payload_mass), "reaches": 1})
    pd = {k: v for k, v in params_of(loaded.spec.robot.controller).items() if k in OSCPD.Params.model_fields}
    s.controller = OSCPD(OSCPD.Params(**pd), s.model)
    return float(reach_loop(s, None, timings=False)["error_mean"])


class ArmExperiment:
    """The sweep task ``arm_reach``: the spec's reaches with its controller, the network added if ``adapt``.

    Reported (``{task: NAME}`` metrics): ``norm_first`` (normalised error of
    reach 1, %), ``norm_b1`` .. ``norm_b5`` (mean normalised error of reaches
    1-10, 11-20, ..., 41-50), ``norm_last`` (reach 50 or the last), ``error_mean``
    (m s), ``e_pd0``/``e_pd`` (the PD baselines), per-step latency of the
    controller plus network ``ctrl_us_median``/``ctrl_us_p99`` and of the
    network alone ``net_us_median``/``net_us_p99`` (physics excluded; the first
    ``warmup`` steps dropped), and ``net_share`` (median network / median total).

    Parameters: the names of the network's ``q``, ``dq``, ``error`` inputs and
    its ``output``; ``warmup``; ``error_gain`` (see :func:`reach_loop`); and ``host_projection: {input, means, scales}``
    for specs whose network takes the already projected 13-D state (targets
    without ``input_projection``, e.g. loihi).
    """

    METRICS = ("norm_first", "norm_b1", "norm_b2", "norm_b3", "norm_b4", "norm_b5", "norm_last", "error_mean",
               "e_pd0", "e_pd", "ctrl_us_median", "ctrl_us_p99", "net_us_median", "net_us_p99", "net_share")

    def __init__(self, params: dict[str, Any]):
        known = {"q", "dq", "error", "output", "warmup", "host_projection", "error_gain"}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(f"arm_reach has no parameter '{unknown[0]}' (parameters: {', '.join(sorted(known))})")
        self.q = str(params.get("q", "q"))
        self.dq = str(params.get("dq", "dq"))
        self.error = str(params.get("error", "ctrl_error"))
        self.output = str(params.get("output", "u_adapt"))
        self.warmup = int(params.get("warmup", 100))
        hp = params.get("host_projection")
        if hp is not None:
            if not isinstance(hp, dict) or set(hp) != {"input", "means", "scales"}:
                raise ValueError("arm_reach: host_projection is {input: NAME, means: [...], scales: [...]}")
            hp = (str(hp["input"]), np.asarray(hp["means"], float), np.asarray(hp["scales"], float))
        self.host_projection = hp
        self.error_gain = float(params.get("error_gain", 1.0))

    def run(self, sim, duration: float, loaded) -> tuple[dict, dict[str, float]]:
        robot = loaded.spec.robot
        if robot is None or robot.task is None or robot.task.type != "arm_reach" or robot.controller is None:
            raise ValueError("arm_reach needs a spec with robot.task {type: arm_reach} and a robot.controller")
        s = setup_from_spec(loaded, seed=loaded.spec.seed or 0)
        adapt = bool(s.task.p.adapt)
        res = reach_loop(s, sim if adapt else None, net_inputs=(self.q, self.dq), error_input=self.error,
                         output=self.output, host_projection=self.host_projection,
                         error_gain=self.error_gain)
        mass = s.task.p.payload_mass
        e0 = pd_baseline(loaded, 0.0)
        e1 = pd_baseline(loaded, mass)
        errors = np.asarray(res["errors"])
        norm = 100.0 * (errors - e0) / (e1 - e0)
        blocks = [float(np.mean(b)) for b in np.array_split(norm, 5)] if len(norm) >= 5 else [float(norm.mean())] * 5
        ctrl_us = (res["ctrl_us"] + res["net_us"])[self.warmup:]
        net_us = res["net_us"][self.warmup:]
        metrics = {"norm_first": float(norm[0]), **{f"norm_b{i + 1}": b for i, b in enumerate(blocks)},
                   "norm_last": float(norm[-1]), "error_mean": float(errors.mean()), "e_pd0": e0, "e_pd": e1,
                   "ctrl_us_median": float(np.median(ctrl_us)), "ctrl_us_p99": float(np.percentile(ctrl_us, 99)),
                   "net_us_median": float(np.median(net_us)) if adapt else 0.0,
                   "net_us_p99": float(np.percentile(net_us, 99)) if adapt else 0.0,
                   "net_share": float(np.median(net_us) / np.median(ctrl_us)) if adapt else 0.0,
                   "norm_errors": norm.tolist()}
        t = np.arange(1, len(norm) + 1, dtype=float)
        return {"t": t, "norm_error": norm}, metrics
