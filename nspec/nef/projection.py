"""Hypersphere input projection (D -> D+1) for adaptive-control ensembles.

Forward, for x: (B, D):
    z = clip((x - means) / scales, -1, 1),   theta_i = pi * (z_i + 1) / 2  in [0, pi]
    y_0 = cos theta_0
    y_k = (prod_{j<k} sin theta_j) * cos theta_k      for 0 < k < D
    y_D =  prod_{j<D} sin theta_j
so |y| = 1 and y_D >= 0.  Inverse (exact on the open domain |z| < 1):
    theta_k = atan2(|y_{k+1:}|, y_k),   z = 2 theta / pi - 1,   x = means + scales * z.
"""

from __future__ import annotations

import math

import numpy as np


def project(x, means, scales, xp=np):
    """The forward map on the last axis, (..., D) -> (..., D+1), over the array module ``xp``.

    The one definition: numpy (:func:`to_sphere`) and the torch engine (``xp=torch``)
    call it; the cpu engine's numba kernel (``nspec.targets.cpu.kernels.project``) is
    tested against it."""
    z = xp.clip((x - means) / scales, -1.0, 1.0)
    theta = 0.5 * math.pi * (z + 1.0)
    cols, prod = [], xp.ones_like(theta[..., 0])
    for k in range(theta.shape[-1]):
        cols.append(prod * xp.cos(theta[..., k]))
        prod = prod * xp.sin(theta[..., k])
    cols.append(prod)
    return xp.stack(cols, -1)


def to_sphere(x, means, scales) -> np.ndarray:
    """Map x (B, D) [or (D,)] to unit vectors y (B, D+1) [or (D+1,)]; see module doc."""
    return project(np.asarray(x, float), np.asarray(means, float), np.asarray(scales, float))


def from_sphere(y, means, scales) -> np.ndarray:
    """Inverse of :func:`to_sphere`: y (B, D+1) [or (D+1,)] -> x (B, D) [or (D,)]."""
    y = np.asarray(y, float)
    single = y.ndim == 1
    y = np.atleast_2d(y)
    # tail[:, k] = |y[:, k+1:]|, accumulated from the end
    tail = np.sqrt(np.cumsum((y[:, :0:-1] ** 2), axis=1)[:, ::-1])
    theta = np.arctan2(tail, y[:, :-1])
    x = np.asarray(means, float) + np.asarray(scales, float) * (2.0 * theta / np.pi - 1.0)
    return x[0] if single else x
