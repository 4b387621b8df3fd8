"""Reading the files a spec, an experiment or a command line names: confined, bounded, quiet.

This module is the only way nspec reads such a file. It guarantees that:

- a name resolves relative to the file that names it, and after resolving
  symlinks lies inside the project root (:func:`project_root`, or the folder
  given with ``--root``), else NS125;
- only regular files are read: a FIFO, a device or a directory is refused
  before anything can block on it (NS126);
- the size is checked against a cap before reading and the read stops at the cap
  (NS105);
- ``.npy`` and ``.npz`` files are judged by their headers (shape, dtype, the
  zip's declared sizes) before any data is decompressed, and every array read is
  finite;
- nothing here echoes a file's content: a problem is a :class:`FileProblem`
  naming the file and what is wrong with it, which the caller reports at the
  spec line that named the file.

It knows no other part of nspec; callers turn a :class:`FileProblem` into a
diagnostic with ``problem.code or`` their own kind-specific code.
"""

from __future__ import annotations

import io
import math
import os
import stat
import struct
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numpy.lib import format as npformat

MARKERS = ("pyproject.toml", "nspec.toml", ".git")
MAX_TEXT_BYTES = 8 * 1024 * 1024  # a profile, an MJCF, a config file
MAX_ARRAY_BYTES = 1024 * 1024 * 1024  # the declared (uncompressed) data of one .npy/.npz file
_NPY_MAGIC, _ZIP_MAGIC = b"\x93NUMPY", b"PK\x03\x04"
_EMPTY_ZIP = b"PK\x05\x06"


class FileProblem(Exception):
    """Why a file could not be used. ``code`` is set for generic problems (NS100, NS105, NS125,
    NS126); None means the file is missing or not what it should be, for the caller's kind code.
    ``field`` names the spec field at fault when it is not the file name (e.g. ``key``)."""

    def __init__(self, code: str | None, message: str, notes: tuple[str, ...] = (), field: str | None = None):
        super().__init__(message)
        self.code, self.message, self.notes, self.field = code, message, tuple(notes), field


# --------------------------------------------------------------------------- where


def project_root(start: str | os.PathLike) -> Path:
    """The nearest folder at or above ``start`` holding pyproject.toml, nspec.toml or .git, else ``start``."""
    here = Path(start).resolve()
    for d in (here, *here.parents):
        if any(os.path.lexists(d / m) for m in MARKERS):
            return d
    return here


def resolve(name: str | os.PathLike, base: str | os.PathLike, root: str | os.PathLike) -> Path:
    """``name`` relative to folder ``base``, symlinks resolved; NS125 unless it lies inside ``root``."""
    root_path = Path(root).resolve()
    try:
        path = (Path(base) / os.fsdecode(name)).resolve()
    except (OSError, RuntimeError, ValueError) as e:  # a symlink loop, a NUL byte
        raise FileProblem("NS100", f"cannot resolve '{os.fsdecode(name)}': {e}") from None
    if not path.is_relative_to(root_path):
        raise FileProblem("NS125", f"'{os.fsdecode(name)}' is outside the project root {root_path}",
                          ("files a spec names must lie inside the project root (the nearest folder with "
                           "pyproject.toml, nspec.toml or .git); give another with --root DIR",))
    return path


# --------------------------------------------------------------------------- bytes


def _open(path: Path, limit: int | None) -> tuple[int, int]:
    """An fd open on a regular file of at most ``limit`` bytes (None: any size), and its size."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise FileProblem(None, f"'{path}' does not exist",
                          ("a path is relative to the folder of the file that names it",)) from None
    except IsADirectoryError:
        raise FileProblem("NS126", f"'{path}' is a directory, not a regular file") from None
    except OSError as e:
        raise FileProblem("NS100", f"cannot read '{path}': {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a socket")
            raise FileProblem("NS126", f"'{path}' is {kind}, not a regular file")
        if limit is not None and st.st_size > limit:
            raise FileProblem("NS105", f"'{path}' is {st.st_size} bytes; the limit is {limit}")
    except BaseException:
        os.close(fd)
        raise
    return fd, st.st_size


def read_bytes(path: str | os.PathLike, limit: int = MAX_TEXT_BYTES) -> bytes:
    """The content of a regular file of at most ``limit`` bytes (checked before and while reading)."""
    path = Path(path)
    fd, _ = _open(path, limit)
    with os.fdopen(fd, "rb") as f:
        data = f.read(limit + 1)  # a file that grows while read
    if len(data) > limit:
        raise FileProblem("NS105", f"'{path}' is over {limit} bytes; the limit is {limit}")
    return data


def read_text(path: str | os.PathLike, limit: int = MAX_TEXT_BYTES) -> str:
    """A regular file's text (UTF-8); a file that is not text is a FileProblem without its content."""
    try:
        return read_bytes(path, limit).decode("utf-8")
    except UnicodeDecodeError as e:
        raise FileProblem(None, f"'{path}' is not UTF-8 text (byte {e.start})") from None


# --------------------------------------------------------------------------- arrays


def _header(f, where: str, size: int, limit: int) -> tuple[tuple[int, ...], bool, np.dtype]:
    """Shape, Fortran order and dtype of the .npy stream ``f`` of ``size`` bytes, all checked."""
    try:
        version = npformat.read_magic(f)
        with warnings.catch_warnings():  # numpy's note on Python 2 headers
            warnings.simplefilter("ignore")
            if version == (1, 0):
                shape, fortran, dtype = npformat.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = npformat.read_array_header_2_0(f)
            else:
                raise FileProblem(None, f"{where} is a .npy of version {version}, which nspec does not read",
                                  ("save it with numpy.save",))
    except FileProblem:
        raise
    except Exception as e:  # numpy parses the header with ast/tokenize: any failure means it is not a .npy
        raise FileProblem(None, f"{where} is not a valid .npy array ({type(e).__name__})") from None
    if any(n < 0 for n in shape):
        raise FileProblem(None, f"{where} declares the shape {list(shape)}")
    if dtype.hasobject or dtype.kind not in "biuf" or dtype.fields:
        raise FileProblem(None, f"{where} holds values of type {dtype}; numbers are expected")
    count = math.prod(shape)
    nbytes = count * dtype.itemsize
    if count * max(dtype.itemsize, 8) > limit:  # what it takes as read, and as float64
        raise FileProblem("NS105", f"{where} declares shape {list(shape)} ({count} values of {dtype.itemsize} "
                          f"bytes); the limit is {limit} bytes")
    if nbytes > size - f.tell():
        raise FileProblem(None, f"{where} declares shape {list(shape)} ({nbytes} bytes) but holds "
                          f"{max(size - f.tell(), 0)} bytes of data: it is truncated")
    return shape, fortran, dtype


def _array(f, where: str, size: int, limit: int, as_float: bool = True) -> np.ndarray:
    shape, fortran, dtype = _header(f, where, size, limit)
    nbytes = math.prod(shape) * dtype.itemsize
    data = f.read(nbytes)
    if len(data) != nbytes:
        raise FileProblem(None, f"{where} is truncated")
    a = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    a = np.array(a, dtype=np.float64 if as_float else dtype)
    if a.dtype.kind != "f":
        return a
    bad = ~np.isfinite(a)
    if bad.any():
        index = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), a.shape))
        raise FileProblem(None, f"{where} holds {a[index]} at index {list(index)}",
                          ("every value must be finite",))
    return a


def read_arrays(path: str | os.PathLike, limit: int | None = None,
                as_float: bool = True) -> np.ndarray | dict[str, np.ndarray]:
    """A .npy file's array, or a .npz file's arrays by key; headers and declared sizes are checked first.
    ``limit``: bytes of (uncompressed) data, default :data:`MAX_ARRAY_BYTES`. Arrays come as float64,
    or in their stored (numeric) dtype with ``as_float=False``; float values must be finite."""
    path = Path(path)
    limit = MAX_ARRAY_BYTES if limit is None else limit
    fd, size = _open(path, limit)
    with os.fdopen(fd, "rb") as f:
        magic = f.read(6)
        f.seek(0)
        if magic.startswith(_NPY_MAGIC):
            return _array(f, f"'{path}'", size, limit, as_float)
        if not magic.startswith((_ZIP_MAGIC, _EMPTY_ZIP)):
            raise FileProblem(None, f"'{path}' is neither a .npy nor a .npz file",
                              ("save arrays with numpy.save or numpy.savez",))
        try:
            return _members(zipfile.ZipFile(f), path, limit, as_float)
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError, ValueError,
                OverflowError, struct.error) as e:
            raise FileProblem(None, f"'{path}' is not a valid .npz archive ({type(e).__name__})",
                              ("it may be truncated; save it again with numpy.savez",)) from None


def _members(z: zipfile.ZipFile, path: Path, limit: int, as_float: bool) -> dict[str, np.ndarray]:
    infos = z.infolist()
    declared = sum(i.file_size for i in infos)
    if declared > limit:
        raise FileProblem("NS105", f"'{path}' declares {declared} bytes of arrays; the limit is {limit}")
    out: dict[str, np.ndarray] = {}
    for info in infos:
        key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
        with z.open(info) as member:
            out[key] = _array(io.BufferedReader(member), f"array '{key}' in '{path}'", info.file_size, limit,
                              as_float)
        limit = max(limit - out[key].nbytes, 0)  # the limit holds for all arrays together
    return out


def read_npz(path: str | os.PathLike, limit: int | None = None, as_float: bool = True) -> dict[str, np.ndarray]:
    """The arrays of a .npz file; a .npy file is a FileProblem (arrays by name are expected)."""
    arrays = read_arrays(path, limit, as_float)
    if isinstance(arrays, np.ndarray):
        raise FileProblem(None, f"'{path}' is a .npy file holding one array; a .npz archive of named arrays "
                          "is expected", ("save it with numpy.savez(file, name=array, ...)",))
    return arrays


def read_array(path: str | os.PathLike, key: str | None, limit: int | None = None) -> np.ndarray:
    """One array: a .npy file's (no key), or key ``key`` of a .npz file (optional if it holds one)."""
    arrays = read_arrays(path, limit)
    if isinstance(arrays, np.ndarray):
        if key is not None:
            raise FileProblem(None, f"'{path}' is a .npy file holding one array, without keys",
                              ("drop the key, or name a .npz file",), field="key")
        return arrays
    keys = sorted(arrays)
    if key is None and len(keys) == 1:
        return arrays[keys[0]]
    if key not in arrays:
        what = f"has no array '{key}'" if key is not None else f"holds {len(keys)} arrays; say which with key:"
        raise FileProblem(None, f"'{path}' {what}", ("valid: " + (", ".join(keys) or "none, the archive is empty"),),
                          field="key")
    return arrays[key]
