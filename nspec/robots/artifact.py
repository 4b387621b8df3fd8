"""What an artifact carries for its robot: the MJCF (and files it names) and the robot block.

In the artifact directory the model lives under ``robot/`` and the manifest's
``robot`` entry holds ``mjcf`` (its path inside the artifact), ``block`` (the
spec's robot block: sensors, actuators, substeps, task and controller with
their parameters) and ``seed``; ``nspec run DIR`` needs nothing else.
"""

from __future__ import annotations

import os
import posixpath
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from ..diagnostics import Diagnostic, NSpecError
from ..files import FileProblem
from ..schema import models as m
from .mjcf_files import gather

FOLDER = "robot"


@dataclass
class RobotSection:
    manifest: dict
    mjcf_path: Path  # where the model is read from now (the spec's folder, or the artifact's)
    files: dict[str, bytes] = field(default_factory=dict)  # artifact-relative path -> content

    @property
    def robot(self) -> m.Robot:
        return m.Robot.model_validate(self.manifest["block"])

    @property
    def seed(self) -> int:
        return int(self.manifest.get("seed", 0))


def from_spec(loaded) -> RobotSection | None:
    """The section for a checked spec (None without a robot); raises NSpecError on robot errors."""
    from . import check

    robot = loaded.spec.robot
    if robot is None:
        return None
    diags = [d for d in check(loaded) if d.is_error]
    if diags:
        raise NSpecError(diags, {loaded.source.file: loaded.source.text})
    try:
        found = gather(robot.mjcf, loaded.base_dir, loaded.root)
    except FileProblem as e:  # check() read the same files; this meets only one that changed since
        raise NSpecError([Diagnostic(e.code or "NS500", f"MJCF: {e.message}", loaded.loc(("robot", "mjcf")),
                                     "robot.mjcf", e.notes)]) from None
    src = found.main
    files = {f"{FOLDER}/{src.name}": found.xml.encode("utf-8")}
    for ref, path in found.paths.items():
        if not path.is_relative_to(src.parent) or PurePosixPath(ref).is_absolute() or ".." in PurePosixPath(ref).parts:
            raise NSpecError([Diagnostic(
                "NS500", f"'{ref}' (named by {src.name}) is not inside the MJCF's folder, so the artifact cannot "
                "carry it", loaded.loc(("robot", "mjcf")), "robot.mjcf",
                ("keep the files an MJCF names in its folder or below, named by relative paths",))])
        files[f"{FOLDER}/{posixpath.normpath(ref)}"] = found.assets[ref]  # the name the copied MJCF uses
    manifest = {"mjcf": f"{FOLDER}/{src.name}", "block": robot.model_dump(mode="json"),
                "seed": loaded.spec.seed}
    return RobotSection(manifest, src, files)


def _no_links(directory: Path) -> None:
    """Everything under robot/ (what MuJoCo reads: the model, its includes, meshes) is a plain file or folder."""
    from ..artifact_manifest import problem

    for root, dirs, files in os.walk(directory / FOLDER):
        for name in dirs + files:
            p = Path(root, name)
            if p.is_symlink() or not (p.is_dir() or p.is_file()):
                raise problem(directory, str(p.relative_to(directory)), "is a link or a special file; "
                              "an artifact holds plain files only", "robot")


def from_artifact(directory: Path, manifest: dict) -> RobotSection:
    """The robot section of an artifact: its model must be a regular file under robot/, its block valid."""
    from pydantic import ValidationError

    from ..artifact_manifest import problem, regular_file

    directory = Path(directory)
    rel = PurePosixPath(manifest["mjcf"])
    if rel.is_absolute() or ".." in rel.parts or rel.parts[:1] != (FOLDER,):
        raise problem(directory, "manifest.json", f"names the robot model {str(rel)[:80]!r}, which is not "
                      f"a path under {FOLDER}/", "robot.mjcf")
    path = regular_file(directory, str(rel), 256 << 20)
    _no_links(directory)
    try:
        m.Robot.model_validate(manifest["block"])
    except ValidationError as e:
        key = ".".join(["robot.block", *(str(p) for p in e.errors()[0]["loc"])])
        raise problem(directory, "manifest.json", e.errors()[0]["msg"], key) from None
    return RobotSection(manifest, path)
