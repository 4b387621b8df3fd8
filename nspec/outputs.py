"""The one way nspec writes files.

What this module guarantees to every caller:

- **Atomic.** A file is written to a temporary file beside it and renamed into
  place (:func:`write_file`); a directory (a compile artifact) is built in a
  temporary directory beside it and renamed into place (:func:`replace_dir`).
  A reader never sees half a file.
- **Confined.** Inside an output directory (:class:`OutputDir`) every path is a
  normalised relative path (no ``..``, not absolute), and no directory on the
  way is a symlink, so nothing is written outside the directory. A name that
  becomes a file name (a probe's PNG) must match the name grammar. A symlink
  at the final name is replaced, never written through.
- **Nothing nspec did not make is replaced.** ``compile -o DIR`` replaces DIR
  only when it is missing, empty or an nspec artifact (:func:`artifact_dest`);
  ``run -o DIR`` writes only into a missing or empty directory or one an
  earlier run wrote, recognised by its :data:`RUN_MARKER` (:func:`run_dir`),
  and deletes only files that marker lists; a run never writes the same file
  twice (``--save-learned probes.npz`` cannot replace the run's probes). A file
  is recognised as nspec's by nspec's own mark in it (:data:`NPZ`: the zip
  comment :data:`NPZ_MARK` that :func:`npz_bytes` writes), never by its format:
  any zip is not an nspec ``.npz``.
- **The user's umask.** Files get ``0o666 & ~umask``, directories
  ``0o777 & ~umask``, as ``open`` and ``mkdir`` would give them (temporary
  files and directories would otherwise stay 0600/0700).

Every refusal or failure is an :class:`NSpecError` (NS120-NS123) naming the
path; nothing is touched before it is raised.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import tempfile
from pathlib import Path, PurePosixPath
from typing import BinaryIO, Callable, Iterable

from .diagnostics import Diagnostic, NSpecError

RUN_MARKER = ".nspec-run.json"  # lists what ``nspec run`` wrote into its output directory
Content = bytes | str | Callable[[BinaryIO], None]


def fail(code: str, message: str, *notes: str) -> NSpecError:
    return NSpecError([Diagnostic(code, message, notes=tuple(n for n in notes if n))])


# --------------------------------------------------------------------------- modes


def umask() -> int:
    """The process umask, read without changing it where /proc allows."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def file_mode() -> int:
    return 0o666 & ~umask()


def dir_mode() -> int:
    return 0o777 & ~umask()


# --------------------------------------------------------------------------- files


def looks_like(*magics: bytes) -> Callable[[bytes], bool]:
    """A test of a file's first bytes: whether it starts like a file of this kind that nspec writes."""
    return lambda head: head.startswith(magics)


FIGURE = looks_like(b"\x89PNG", b"%PDF", b"<?xml", b"<svg")  # png, pdf, svg
NPZ_MARK = b"written by nspec"  # the zip comment of every .npz nspec writes as a named file


def npz_bytes(arrays: dict, compressed: bool = False) -> bytes:
    """``arrays`` as an .npz archive carrying nspec's mark (its zip comment), which :data:`NPZ` recognises."""
    import io
    import zipfile

    import numpy as np

    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    with zipfile.ZipFile(buf, "a") as z:
        z.comment = NPZ_MARK
    return buf.getvalue()


def NPZ(path: Path) -> bool:
    """Whether ``path`` is an .npz nspec wrote: its zip's end record carries :data:`NPZ_MARK` as the comment."""
    tail = _tail(path, 22 + len(NPZ_MARK))
    return len(tail) == 22 + len(NPZ_MARK) and tail.startswith(b"PK\x05\x06") and tail.endswith(NPZ_MARK) \
        and int.from_bytes(tail[20:22], "little") == len(NPZ_MARK)


NPZ.by_path = True  # write_file hands it the path, not the first bytes
SCHEMA = looks_like(b'{\n  "$schema": "https://json-schema.org/')


def write_file(path: str | os.PathLike, content: Content, *, sync: bool = False,
               replaces: Callable[[bytes], bool] | None = None) -> Path:
    """Write ``content`` (bytes, text, or a function writing to a binary file) to ``path`` atomically.

    Missing parent directories are created. ``path`` itself may not be a folder or a device
    (NS120); a symlink there is replaced, not followed. ``replaces``: for a file the user named, a
    test of an existing file's first bytes (e.g. :data:`FIGURE`), or of its path when the test has
    ``by_path`` set (:data:`NPZ`); a file that fails it is not one nspec wrote, and is refused (NS120),
    never overwritten. Raises NS123 when the file cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_symlink() and not path.is_file():  # a folder, a device, a FIFO
        raise fail("NS120", f"will not write {path}: it is {'a folder' if path.is_dir() else 'not a regular file'}",
                   "give the path of a file to write")
    if replaces is not None and path.is_file() and not path.is_symlink() and not ours(path, replaces):
        raise fail("NS120", f"will not replace {path}: it is not a file of the kind nspec writes there",
                   "give a new file name, or remove the file first")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _cannot_write(path, e) from None
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(content):
                content(f)
            else:
                f.write(content.encode("utf-8") if isinstance(content, str) else content)
            if sync:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise _cannot_write(path, e) from None
        raise
    return path


def ours(path: Path, test: Callable) -> bool:
    """Whether the existing file ``path`` passes ``test`` (of its first bytes, or of its path if ``by_path``)."""
    return bool(test(path) if getattr(test, "by_path", False) else test(_head(path)))


def _head(path: Path, n: int = 64) -> bytes:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as f:
            return f.read(n)
    except OSError:
        return b""


def _tail(path: Path, n: int) -> bytes:
    """The last ``n`` bytes of a regular file (b"" for anything else)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < n or not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                return b""
            f.seek(size - n)
            return f.read(n)
    except OSError:
        return b""


def _resolve(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError) as e:  # a symlink loop
        raise fail("NS123", f"cannot resolve {path}: {e}", "remove the symlink loop") from None


def _entries(d: Path) -> list[Path]:
    try:
        return list(d.iterdir())
    except OSError as e:
        raise _cannot_write(d, e) from None


def refuse_inputs(path: str | os.PathLike, inputs: Iterable[str | os.PathLike]) -> None:
    """NS120 if ``path`` (a file about to be written) is one of the files the command reads."""
    target = _resolve(Path(path))
    for p in inputs:
        if p and _resolve(Path(p)) == target:
            raise fail("NS120", f"will not write {path}: it is the input {p}", "give another output file name")


def _cannot_write(path: Path, e: OSError) -> NSpecError:
    why = "a file stands where a folder must be" if isinstance(e, (FileExistsError, NotADirectoryError)) \
        else e.strerror or str(e)
    return fail("NS123", f"cannot write {path}: {why}",
                "check that the folder exists or can be made, is writable, and has space")


# --------------------------------------------------------------------------- confined directories


class OutputDir:
    """A directory nspec writes into; every path written is checked to lie under it."""

    def __init__(self, root: str | os.PathLike):
        self.root = _resolve(Path(root))
        self.written: list[str] = []

    def path(self, rel: str | os.PathLike, make: bool = True) -> Path:
        """``root/rel`` after checking that it stays under root (NS121, NS122); makes parent folders."""
        parts = PurePosixPath(os.fspath(rel)).parts
        if not parts or PurePosixPath(os.fspath(rel)).is_absolute() or any(
                p in ("", ".", "..") or "\0" in p or "\\" in p for p in parts) or os.fspath(rel).endswith("/"):
            raise fail("NS121", f"'{rel}' cannot be written under {self.root}: not a plain relative file path",
                       "file names inside an output folder are relative, without '..'")
        here = self.root
        for part in parts[:-1]:
            here = here / part
            if here.is_symlink() or (here.exists() and not here.is_dir()):
                raise fail("NS122", f"{here} is a symlink or not a folder; nspec does not write through it",
                           "remove it, or write to another output folder")
            if make and not here.exists():
                try:
                    here.mkdir(mode=dir_mode())
                except OSError as e:
                    raise _cannot_write(here, e) from None
        if not _resolve(here).is_relative_to(self.root):  # the walk above ensures it; say so
            raise fail("NS122", f"{here} lies outside {self.root}", "write to another output folder")
        return here / parts[-1]

    def write(self, rel: str | os.PathLike, content: Content) -> Path:
        p = write_file(self.path(rel), content)
        self.written.append(PurePosixPath(os.fspath(rel)).as_posix())
        return p


def file_name(name: str, suffix: str) -> str:
    """``name + suffix`` for a name from a spec or artifact that becomes a file name (NS121 if not a name)."""
    from .schema.models import NAME_RE

    if not NAME_RE.fullmatch(name):
        raise fail("NS121", f"'{name}' is not a valid name, so it cannot become a file name",
                   "names start with a letter or _ and hold only letters, digits and _")
    return name + suffix


# --------------------------------------------------------------------------- compile artifacts


def is_nspec_artifact(d: Path) -> bool:
    """Whether ``d`` holds an nspec manifest (a regular file with format_version and nspec_version)."""
    m = d / "manifest.json"
    if m.is_symlink() or not m.is_file() or m.stat().st_size > 256 * 2 ** 20:
        return False
    try:
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "format_version" in data and "nspec_version" in data


def _protected(dest: Path, keep: Iterable[Path]) -> str | None:
    """Why ``dest`` may not be replaced, or None."""
    cwd = Path.cwd().resolve()
    for p in (cwd, *keep):
        if p == dest or dest in p.parents:
            return "it is the current folder" if p == dest == cwd else f"it is {p}" if p == dest else \
                "it holds the current folder" if p == cwd else f"it holds {p}"
    if dest.is_symlink():
        return "it is a symlink"
    if dest.exists() and not dest.is_dir():
        return "it is a file, not a folder" if dest.is_file() else "it is not a folder"
    if dest.is_dir() and _entries(dest) and not is_nspec_artifact(dest):
        return "it is a folder with files in it and not an nspec artifact"
    return None


def artifact_dest(directory: str | os.PathLike, keep: Iterable[str | os.PathLike] = ()) -> Path:
    """The resolved destination of an artifact; NS120 unless it is missing, empty or an nspec artifact.

    ``keep``: paths that must survive (the spec); a destination holding one of them, or the
    current folder, is refused.
    """
    given = Path(directory)
    dest = _resolve(given.parent) / given.name if given.is_symlink() else _resolve(given)
    why = _protected(dest, [_resolve(Path(k)) for k in keep])
    if why:
        raise fail("NS120", f"will not replace {dest}: {why}",
                   "compile -o replaces only a missing or empty folder or an earlier nspec artifact; "
                   "give a new folder name")
    return dest


def replace_dir(dest: Path, build: Callable[[OutputDir], None]) -> Path:
    """Build a directory with ``build(OutputDir(tmp))`` beside ``dest`` and rename it into place.

    ``dest`` must have passed :func:`artifact_dest`. An existing ``dest`` is moved aside and
    deleted only once the new one is in place; on failure the temporary directory is removed
    and ``dest`` is left as it was.
    """
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.new-", dir=dest.parent))
        os.chmod(tmp, dir_mode())
    except OSError as e:
        raise _cannot_write(dest, e) from None
    old = None
    try:
        build(OutputDir(tmp))
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
            os.replace(dest, old / "previous")
        os.replace(tmp, dest)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            if (old / "previous").exists() and not dest.exists():
                os.replace(old / "previous", dest)
            shutil.rmtree(old, ignore_errors=True)
        if isinstance(e, OSError):
            raise _cannot_write(dest, e) from None
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return dest


# --------------------------------------------------------------------------- run outputs


class RunDir(OutputDir):
    """The output folder of ``nspec run``; its marker lists every file written so far."""

    def write(self, rel: str | os.PathLike, content: Content) -> Path:
        """Write ``rel`` once: a second file of the same name in one run (``--save-learned probes.npz``) is
        NS120, so that no output of the run replaces another."""
        self.refuse_taken(rel)
        p = super().write(rel, content)
        self._mark()
        return p

    def refuse_taken(self, rel: str | os.PathLike, what: str = "") -> None:
        """NS120 if this run has written ``rel`` already (or it is the run's marker)."""
        name = PurePosixPath(os.fspath(rel)).as_posix()
        if name in self.written or name == RUN_MARKER:
            raise fail("NS120", f"will not write {what or name} over {self.root / name}: this run wrote it",
                       "give another file name")

    def _mark(self) -> None:
        from . import __version__

        write_file(self.root / RUN_MARKER, json.dumps({"nspec_version": __version__, "files": self.written}) + "\n")


def _marked_files(d: Path) -> list[str] | None:
    """The files an earlier run listed in ``d``'s marker, or None if ``d`` has no valid marker."""
    m = d / RUN_MARKER
    if m.is_symlink() or not m.is_file() or m.stat().st_size > 2 ** 20:
        return None
    try:
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    return [f for f in files if isinstance(f, str)] if isinstance(files, list) else None


def _earlier_run(d: Path) -> bool:
    """A run's output, known by the marker the run left (never guessed from file names)."""
    return _marked_files(d) is not None


def claim_dir(directory: str | os.PathLike, recognised: Callable[[Path], bool], what: str,
              make: bool = True) -> Path:
    """``directory`` resolved and made, if it is missing, empty or ``recognised`` as nspec's (NS120 otherwise)."""
    d = _resolve(Path(directory))
    if d.exists() and not d.is_dir():
        raise fail("NS120", f"will not write {what} to {d}: it is not a folder",
                   "give a new folder name with -o")
    if d.is_dir() and _entries(d) and not recognised(d):
        raise fail("NS120", f"will not write {what} into {d}: it holds files nspec did not write",
                   f"{what} goes into a missing or empty folder or one nspec wrote it to before; "
                   "give a new folder name with -o")
    try:
        if make:
            d.mkdir(mode=dir_mode(), parents=True, exist_ok=True)
    except OSError as e:
        raise _cannot_write(d, e) from None
    return d


def check_run_dir(directory: str | os.PathLike) -> None:
    """NS120 now, before a long compile or run, if :func:`run_dir` would refuse ``directory``."""
    claim_dir(directory, _earlier_run, "run output", make=False)


def run_dir(directory: str | os.PathLike) -> RunDir:
    """Claim ``directory`` for a run: missing, empty, or an earlier run's output (NS120 otherwise).

    The files an earlier run listed in its marker are deleted (so no stale plot is left);
    nothing else is.
    """
    out = RunDir(claim_dir(directory, _earlier_run, "run output"))
    for rel in _marked_files(out.root) or ():
        try:
            p = out.path(rel, make=False)
        except NSpecError:
            continue
        if p.is_symlink() or p.is_file():
            p.unlink(missing_ok=True)
    out._mark()
    return out
