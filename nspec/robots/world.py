"""A MuJoCo model and its state, stepped ``substeps`` times per network step, watched for instability.

The physics time step is ``dt / substeps`` (the spec's dt and the robot's
``substeps``); the MJCF's own ``timestep`` is replaced. After every network
step the state is checked: MuJoCo's own warnings for bad positions,
velocities or accelerations (it resets the state when it sees them), a
non-finite value, or a speed above ``max_speed`` stop the run with an NS503
error that names the time and the body.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..diagnostics import Diagnostic, NSpecError
from .camera import Cameras

BAD = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
MAX_SPEED = 1e3  # generalised velocity (m/s or rad/s) beyond which a state counts as exploded


class World:
    def __init__(self, model: mujoco.MjModel, dt: float, substeps: int = 1, max_speed: float = MAX_SPEED):
        self.model = model
        self.model.opt.timestep = dt / substeps
        self.data = mujoco.MjData(model)
        self.dt = dt
        self.substeps = substeps
        self.max_speed = max_speed
        self._cameras: Cameras | None = None
        self._held: dict = {}  # camera frames held between renders: key -> (frame index, value)
        mujoco.mj_forward(model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def body_name(self, i: int) -> str:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, int(i)) or f"body {i}"

    def reset(self) -> None:
        self._held.clear()
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    def step(self) -> None:
        """One network step of physics: ``substeps`` MuJoCo steps, then the stability check."""
        d = self.data
        before = [d.warning[w].number for w in BAD]
        t0 = d.time
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, d)
        for w, n in zip(BAD, before):
            if d.warning[w].number > n:
                self._unstable(t0, w, int(d.warning[w].lastinfo))
        speed = np.abs(d.qvel)
        if not np.all(np.isfinite(d.qpos)) or not np.all(np.isfinite(speed)) or speed.max(initial=0) > self.max_speed:
            bad = np.where(np.isfinite(speed), speed, np.inf)
            self._unstable(d.time, None, int(np.argmax(bad)) if bad.size else 0)

    def _unstable(self, t: float, warning, index: int) -> None:
        m = self.model
        if warning == mujoco.mjtWarning.mjWARN_BADQPOS:
            joint = int(np.searchsorted(m.jnt_qposadr, index, side="right") - 1) if m.njnt else -1
            body = int(m.jnt_bodyid[joint]) if joint >= 0 else 0
        else:
            body = int(m.dof_bodyid[index]) if m.nv and 0 <= index < m.nv else 0
        what = {None: f"a speed above {self.max_speed:g} or a non-finite state",
                mujoco.mjtWarning.mjWARN_BADQPOS: "non-finite or huge positions",
                mujoco.mjtWarning.mjWARN_BADQVEL: "non-finite or huge velocities",
                mujoco.mjtWarning.mjWARN_BADQACC: "non-finite or huge accelerations"}[warning]
        raise NSpecError([Diagnostic(
            "NS503", f"simulation unstable at t = {t:.4f} s: body '{self.body_name(body)}' has {what}",
            path="robot", notes=(f"physics time step {self.model.opt.timestep:g} s "
                                 f"({self.substeps} sub-step(s) per network step); raise robot.substeps, "
                                 "or add damping or armature to the joints that move",))])

    def render(self, cameras, size) -> np.ndarray:
        if self._cameras is None:
            self._cameras = Cameras(self.model)
        return self._cameras.render(self.data, cameras, size)

    def held(self, key, frame: int, render):
        """The value held under ``key`` for this frame index; ``render()`` when the frame is new."""
        hit = self._held.get(key)
        if hit is None or hit[0] != frame:
            hit = self._held[key] = (frame, render())
        return hit[1]

    def close(self) -> None:
        if self._cameras is not None:
            self._cameras.close()
            self._cameras = None
