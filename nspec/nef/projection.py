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

import numpy as np


def to_sphere(x, means, scales) -> np.ndarray:
    """Map x (B, D) [or (D,)] to unit vectors y (B, D+1) [or (D+1,)]; see module doc."""
    x = np.asarray(x, float)
    single = x.ndim == 1
    x = np.atleast_2d(x)
    z = np.clip((x - np.asarray(means, float)) / np.asarray(scales, float), -1.0, 1.0)
    theta = 0.5 * np.pi * (z + 1.0)
    B, D = x.shape
    y = np.empty((B, D + 1))
    prod = np.ones(B)
    for k in range(D):
        y[:, k] = prod * np.cos(theta[:, k])
        prod = prod * np.sin(theta[:, k])
    y[:, D] = prod
    return y[0] if single else y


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
