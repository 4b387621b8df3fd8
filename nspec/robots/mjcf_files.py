"""The files of an MJCF model, read through :mod:`nspec.files` before MuJoCo sees any of them.

:func:`gather` resolves the MJCF and every file it names (includes, meshes,
textures, height fields, skins, models), each confined to the project root and
read as a regular file of bounded size, and returns their bytes. MuJoCo then
compiles the model from those bytes (``MjModel.from_xml_string`` with the files
as assets), so it opens nothing on disk itself: no FIFO can block it, no path
can lead it outside the root. A file that is not XML is named, never quoted.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from .. import files

MAX_MJCF_BYTES = 64 * 1024 * 1024  # one XML file
MAX_ASSET_BYTES = 256 * 1024 * 1024  # one mesh, texture, ...
MAX_FILES = 1000
MAX_TOTAL_BYTES = 1024 * 1024 * 1024  # everything a model names, together
_ASSET_DIR = {"mesh": "meshdir", "hfield": "meshdir", "skin": "meshdir", "texture": "texturedir"}
_CUBE_FACES = ("fileright", "fileleft", "fileup", "filedown", "filefront", "fileback")


@dataclass
class ModelFiles:
    main: Path  # the MJCF, resolved
    xml: str  # its text
    assets: dict[str, bytes] = field(default_factory=dict)  # name as the MJCF writes it -> content
    paths: dict[str, Path] = field(default_factory=dict)  # the same names -> the files, resolved


def _parse(path: Path, data: bytes) -> ET.Element:
    if b"<!ENTITY" in data or b"<!DOCTYPE" in data:
        raise files.FileProblem(None, f"'{path}' declares a DOCTYPE or entities, which MJCF does not use")
    try:
        tree = ET.fromstring(data)
    except ET.ParseError as e:
        line, col = e.position
        raise files.FileProblem(None, f"'{path}' is not an XML file (syntax error at line {line}, column {col + 1})",
                                ("robot.mjcf names a MuJoCo MJCF model",)) from None
    if tree.tag != "mujoco":  # other XML is not quoted back through MuJoCo's messages either
        raise files.FileProblem(None, f"'{path}' is XML but not an MJCF model (its root element is not <mujoco>)")
    return tree


def _names(root: ET.Element) -> list[tuple[str, str]]:
    """(tag, file name) of every file the element tree names, with the compiler's asset folders applied."""
    compiler = root.find("compiler")
    dirs = {k: compiler.get(k) if compiler is not None else None for k in ("assetdir", "meshdir", "texturedir")}
    out = []
    for el in root.iter():
        attrs = ("file",) + (_CUBE_FACES if el.tag == "texture" else ())
        for a in attrs:
            f = el.get(a)
            if not f:
                continue
            folder = None if el.tag == "include" or os.path.isabs(f) else \
                dirs.get(_ASSET_DIR.get(el.tag, "")) or dirs["assetdir"]
            out.append((el.tag, str(PurePosixPath(folder, f)) if folder else f))
    return out


def gather(name: str, base: Path, root: Path) -> ModelFiles:
    """The MJCF ``name`` (relative to ``base``) and the files it names; FileProblem on the first bad one."""
    main = files.resolve(name, base, root)
    data = files.read_bytes(main, MAX_MJCF_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise files.FileProblem(None, f"'{main}' is not UTF-8 text, so not an MJCF file") from None
    out = ModelFiles(main, text)
    read: dict[Path, bytes] = {main: data}  # each file once, however many names lead to it
    total = len(data)
    todo = [(main, _parse(main, data))]
    while todo:
        where, tree = todo.pop()
        for tag, ref in _names(tree):
            if ref in out.assets:
                continue
            if len(out.assets) >= MAX_FILES:
                raise files.FileProblem(None, f"'{main}' names more than {MAX_FILES} files")
            path = files.resolve(ref, main.parent, root)  # MuJoCo: every name is relative to the main model
            if path not in read:
                try:
                    read[path] = files.read_bytes(path, MAX_MJCF_BYTES if tag == "include" else MAX_ASSET_BYTES)
                except files.FileProblem as e:
                    raise files.FileProblem(e.code, f"{e.message} (named by '{where.name}')", e.notes) from None
                total += len(read[path])
                if total > MAX_TOTAL_BYTES:
                    raise files.FileProblem("NS105", f"the files '{main}' names hold over {MAX_TOTAL_BYTES} "
                                            "bytes together")
                if tag == "include":
                    todo.append((path, _parse(path, read[path])))
            out.assets[ref], out.paths[ref] = read[path], path
    return out
