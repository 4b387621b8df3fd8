"""Loading an MJCF model, with MJCF problems reported as NS500 at the spec line."""

from __future__ import annotations

from pathlib import Path

import mujoco

from .. import files
from ..diagnostics import Diagnostic, SourceLoc
from .mjcf_files import gather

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


def load(path: Path, loc: SourceLoc | None = None, where: str = "robot.mjcf",
         root: Path | None = None) -> tuple[mujoco.MjModel | None, list[Diagnostic]]:
    """The compiled model, or None and an NS500 diagnostic saying why (NS125, NS126 for a file outside
    ``root``, default the MJCF's folder, or not a regular file). MuJoCo compiles it from the bytes
    :func:`~.mjcf_files.gather` read; it opens no file itself."""
    path = Path(path)
    try:
        found = gather(str(path), Path.cwd(), root if root is not None else path.parent)
    except files.FileProblem as e:
        return None, [Diagnostic(e.code or "NS500", f"MJCF: {e.message}", loc, where, e.notes)]
    try:
        return mujoco.MjModel.from_xml_string(found.xml, found.assets), []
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
