"""Loading an MJCF model, with MJCF problems reported as NS500 at the spec line."""

from __future__ import annotations

from pathlib import Path

import mujoco

from ..diagnostics import Diagnostic, SourceLoc

OBJECTS = {
    "joint": mujoco.mjtObj.mjOBJ_JOINT,
    "sensor": mujoco.mjtObj.mjOBJ_SENSOR,
    "body": mujoco.mjtObj.mjOBJ_BODY,
    "camera": mujoco.mjtObj.mjOBJ_CAMERA,
    "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "site": mujoco.mjtObj.mjOBJ_SITE,
    "geom": mujoco.mjtObj.mjOBJ_GEOM,
    "tendon": mujoco.mjtObj.mjOBJ_TENDON,
}
COUNTS = {"joint": "njnt", "sensor": "nsensor", "body": "nbody", "camera": "ncam", "actuator": "nu",
          "site": "nsite", "geom": "ngeom", "tendon": "ntendon"}


def load(path: Path, loc: SourceLoc | None = None, where: str = "robot.mjcf") -> tuple[mujoco.MjModel | None,
                                                                                          list[Diagnostic]]:
    """The compiled model, or None and an NS500 diagnostic saying why."""
    if not path.is_file():
        return None, [Diagnostic("NS500", f"MJCF file '{path}' not found", loc, where,
                                 ("the path is relative to the spec file",))]
    try:
        return mujoco.MjModel.from_xml_path(str(path)), []
    except ValueError as e:  # MuJoCo's parse and compile errors
        text = " ".join(str(e).split())
        return None, [Diagnostic("NS500", f"MuJoCo cannot load '{path.name}': {text}", loc, where)]


def names(model: mujoco.MjModel, kind: str) -> list[str]:
    """Every named object of one kind, in index order."""
    return [n for i in range(getattr(model, COUNTS[kind]))
            if (n := mujoco.mj_id2name(model, OBJECTS[kind], i))]


def find(model: mujoco.MjModel, kind: str, name: str) -> int:
    """The index of a named object, or -1."""
    return mujoco.mj_name2id(model, OBJECTS[kind], name)
