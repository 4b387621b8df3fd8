"""What an artifact carries for its robot: the MJCF (and files it names) and the robot block.

In the artifact directory the model lives under ``robot/`` and the manifest's
``robot`` entry holds ``mjcf`` (its path inside the artifact), ``block`` (the
spec's robot block: sensors, actuators, substeps, task and controller with
their parameters) and ``seed``; ``nspec run DIR`` needs nothing else.
"""

from __future__ import annotations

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
        files[f"{FOLDER}/{path.relative_to(src.parent).as_posix()}"] = found.assets[ref]
    manifest = {"mjcf": f"{FOLDER}/{src.name}", "block": robot.model_dump(mode="json"),
                "seed": loaded.spec.seed}
    return RobotSection(manifest, src, files)


def from_artifact(directory: Path, manifest: dict) -> RobotSection:
    path = Path(directory) / manifest["mjcf"]
    if not path.is_file():
        raise NSpecError([Diagnostic("NS302", f"{directory} names the robot model {manifest['mjcf']} but lacks it",
                                     notes=("compile the spec again",))])
    return RobotSection(manifest, path)
