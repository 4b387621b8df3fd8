"""Content-addressed on-disk decoder cache.

key = sha256 over SOLVER_VERSION and every named input, in sorted name order:
arrays by dtype, shape and bytes; scalars, strings and None by type and repr;
dicts, lists and tuples recursively.  Entries are ``<root>/<key[:2]>/<key>.npy``,
written to a temp file in the same directory and moved in with os.replace, so a
reader sees either nothing or a whole file.  An unreadable file is a miss and
is removed.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..outputs import file_mode
from .solvers import SolveInfo, solve_lstsq

SOLVER_VERSION = "nspec-nef-solver-1"  # bump when solver numerics change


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


class DecoderCache:
    """Decoder arrays on disk under ``root`` (default :func:`default_root`)."""

    def __init__(self, root=None):
        self.root = Path(root) if root is not None else default_root()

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
        return self.root / key[:2] / f"{key}.npy"

    def get(self, key: str) -> np.ndarray | None:
        """The stored array, or None on a miss (a corrupt file is removed)."""
        p = self.path(key)
        try:
            with open(p, "rb") as f:
                return np.load(f, allow_pickle=False)
        except FileNotFoundError:
            return None
        except Exception:  # truncated / corrupt / not an .npy file
            p.unlink(missing_ok=True)
            return None

    def put(self, key: str, array) -> Path:
        """Store array atomically (temp file + fsync + os.replace)."""
        p = self.path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{key[:8]}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.save(f, np.asarray(array), allow_pickle=False)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, file_mode())  # the user's umask, not mkstemp's 0600
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return p


def cached_solve(cache: DecoderCache | None, A_fn: Callable[[], np.ndarray], Y,
                 reg: float = 0.1, method: str = "cholesky",
                 **key_parts) -> tuple[np.ndarray, SolveInfo]:
    """Decoders for solve_lstsq(A_fn(), Y, reg, method), via the cache.

    ``key_parts`` must determine A_fn() completely (e.g. kind, params, dt,
    gain, bias, encoders, radius, eval_points); Y, reg and method are added to
    the key here.  On a hit A_fn is never called and info.rmse is NaN,
    info.cached True.  ``cache=None`` solves without caching.
    """
    if cache is None:
        return solve_lstsq(A_fn(), Y, reg=reg, method=method)
    Y = np.asarray(Y)
    key = cache.key(Y=Y, reg=reg, method=method, **key_parts)
    D = cache.get(key)
    k = 1 if Y.ndim == 1 else Y.shape[1]
    if D is not None:
        return D, SolveInfo(np.full(k, np.nan), method, "cache", 0.0, 0, cached=True)
    D, info = solve_lstsq(A_fn(), Y, reg=reg, method=method)
    cache.put(key, D)
    return D, info
