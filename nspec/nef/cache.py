"""Content-addressed on-disk decoder cache.

key = sha256 over SOLVER_VERSION and every named input, in sorted name order:
arrays by dtype, shape and bytes; scalars, strings and None by type and repr;
dicts, lists and tuples recursively.  Entries are ``<root>/<key[:2]>/<key>.npz``
holding ``decoders`` and ``check`` (the 32 bytes of a sha256 over the key and the
decoders' dtype, shape and bytes); each is written through :mod:`nspec.outputs`
(a temp file in the same directory, fsync, rename), so a reader sees either
nothing or a whole file, and read through :mod:`nspec.files` (a regular file,
headers and sizes checked before any data is read).

The cache is untrusted: an entry that is unreadable, of another key, dtype or
shape, not finite or failing its checksum is a miss, re-solved and replaced
(only a regular file with the cache's own name is ever removed). A cache
directory that cannot be used (a file in its place, read-only, not creatable)
turns the cache off for the rest of the compile, with one NS305 warning in
:attr:`DecoderCache.warnings`; decoders are then solved without it.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
from pathlib import Path
from typing import Callable

import numpy as np

from .. import files
from ..diagnostics import Diagnostic, NSpecError, Severity
from ..outputs import write_file
from .solvers import SolveInfo, solve_lstsq

SOLVER_VERSION = "nspec-nef-solver-5"  # bump when decoder numerics change (tests/nef/test_solver_version.py catches it)
# 3: the float32 Gram matrix (refined in float64) from 512 unknowns instead of 1024
# 4: method "auto" (pcg from 1000 unknowns), the LIF period through log instead of log1p
# 5: pcg's sketch of rank n/32 in [16, 64], its float64 residual after each 1e-4 fall; 1-D tuning as an outer product
ENTRY_RE = re.compile(r"[0-9a-f]{64}\.npz")


def default_root() -> Path:
    """$NSPEC_CACHE_DIR, else ~/.cache/nspec/decoders."""
    env = os.environ.get("NSPEC_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "nspec" / "decoders"


def _feed(h, value) -> None:
    """Update hash h with a type-tagged, unambiguous encoding of value."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"nd|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    elif isinstance(value, dict):
        h.update(f"dict|{len(value)}|".encode())
        for k in sorted(value, key=str):
            _feed(h, str(k))
            _feed(h, value[k])
    elif isinstance(value, (list, tuple)):
        h.update(f"{type(value).__name__}|{len(value)}|".encode())
        for v in value:
            _feed(h, v)
    elif value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        r = repr(value).encode()
        h.update(f"{type(value).__name__}|{len(r)}|".encode() + r)
    else:
        raise TypeError(f"cannot hash a {type(value).__name__} into a cache key")


def checksum(key: str, decoders: np.ndarray) -> np.ndarray:
    """sha256 over the entry's key and the decoders' dtype, shape and bytes, as 32 uint8."""
    h = hashlib.sha256(key.encode())
    _feed(h, np.ascontiguousarray(decoders))
    return np.frombuffer(h.digest(), dtype=np.uint8)


class DecoderCache:
    """Decoder arrays on disk under ``root`` (default :func:`default_root`)."""

    def __init__(self, root=None):
        self.root = Path(root) if root is not None else default_root()
        self.usable = True
        self.warnings: list[Diagnostic] = []

    @staticmethod
    def key(**parts) -> str:
        """sha256 hex digest over SOLVER_VERSION and all named parts."""
        h = hashlib.sha256()
        _feed(h, SOLVER_VERSION)
        for name in sorted(parts):
            _feed(h, name)
            _feed(h, parts[name])
        return h.hexdigest()

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def get(self, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray | None:
        """The stored decoders (of ``shape``, if given), or None on a miss; a bad entry is removed."""
        if not self.usable:
            return None
        p = self.path(key)
        limit = None if shape is None else 8 * int(np.prod(shape)) + 4096  # the decoders, the checksum, headers
        try:
            if not stat.S_ISREG(os.lstat(p).st_mode):  # a link, a FIFO, a folder: not ours, never opened
                return None
            z = files.read_npz(p, limit, as_float=False)
            D, check = z["decoders"], z["check"]
        except OSError:  # missing, or a file where the cache's folder should be
            return None
        except (files.FileProblem, KeyError):  # unreadable, too large, not finite, other keys: a bad entry
            self._discard(p)
            return None
        good = (D.dtype == np.float64 and (shape is None or D.shape == tuple(shape))
                and np.array_equal(check, checksum(key, D)))
        if not good:
            self._discard(p)
            return None
        return D

    def _discard(self, p: Path) -> None:
        """Remove a bad entry: only a regular file named like one of ours, under the root."""
        try:
            if stat.S_ISREG(os.lstat(p).st_mode) and ENTRY_RE.fullmatch(p.name) and p.parent.parent == self.root:
                p.unlink()
        except OSError:
            pass

    def put(self, key: str, array) -> Path | None:
        """Store array atomically (temp file + fsync + os.replace); None if the cache is unusable."""
        if not self.usable:
            return None
        p = self.path(key)
        D = np.asarray(array, dtype=np.float64)
        try:
            write_file(p, lambda f: np.savez(f, decoders=D, check=checksum(key, D)), sync=True)
        except NSpecError as e:  # NS120/NS123: a file in the folder's place, read-only, no space
            self._unusable(e.diagnostics[0].message)
            return None
        return p

    def _unusable(self, why: str) -> None:
        self.usable = False
        self.warnings.append(Diagnostic(
            "NS305", f"the decoder cache {self.root} cannot be used ({why}); "
            "decoders are solved without it", severity=Severity.WARNING,
            notes=("set NSPEC_CACHE_DIR to a writable folder, or compile with --no-cache",)))


def cached_solve(cache: DecoderCache | None, A_fn: Callable[[], np.ndarray], Y,
                 reg: float = 0.1, method: str = "auto", n_neurons: int | None = None,
                 **key_parts) -> tuple[np.ndarray, SolveInfo]:
    """Decoders for solve_lstsq(A_fn(), Y, reg, method), via the cache.

    ``key_parts`` must determine A_fn() completely (e.g. kind, params, dt,
    gain, bias, encoders, radius, eval_points); Y, reg and method are added to
    the key here.  ``n_neurons`` (the columns of A), when given, is checked
    against a cached entry's shape.  On a hit A_fn is never called and
    info.rmse is NaN, info.cached True.  ``cache=None`` solves without caching.
    """
    if cache is None:
        return solve_lstsq(A_fn(), Y, reg=reg, method=method)
    Y = np.asarray(Y)
    D = cached(cache, Y, reg, method, n_neurons, **key_parts)
    k = 1 if Y.ndim == 1 else Y.shape[1]
    if D is not None:
        return D, SolveInfo(np.full(k, np.nan), method, "cache", 0.0, 0, cached=True)
    D, info = solve_lstsq(A_fn(), Y, reg=reg, method=method)
    cache.put(cache.key(Y=Y, reg=reg, method=method, **key_parts), D)
    return D, info


def cached(cache: DecoderCache | None, Y, reg: float = 0.1, method: str = "auto", n_neurons: int | None = None,
           **key_parts) -> np.ndarray | None:
    """The decoders :func:`cached_solve` would serve from the cache for these arguments, or None."""
    if cache is None:
        return None
    Y = np.asarray(Y)
    shape = None if n_neurons is None else (n_neurons, *Y.shape[1:])
    return cache.get(cache.key(Y=Y, reg=reg, method=method, **key_parts), shape)
