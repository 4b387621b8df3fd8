"""Sampling for NEF parameters and evaluation points (numpy ``Generator`` based).

``method="random"``: plain Monte Carlo (normalised Gaussians; ball radius u**(1/d)).
``method="scattered"``: a scrambled Sobol sequence (scipy.stats.qmc, seeded from
``rng``) pushed through a measure-preserving map of the unit cube onto the
sphere, so the points are uniform in distribution but low-discrepancy.

Sphere map (d >= 2, d - 1 cube coordinates u): for a uniform point on S^(k-1)
the first coordinate t has density ~ (1 - t^2)^((k-3)/2), i.e.
(t + 1)/2 ~ Beta((k-1)/2, (k-1)/2).  So t = 2*betaincinv(a, a, u) - 1 and the
rest is sqrt(1 - t^2) times a point on S^(k-2), recursively down to the circle
(cos 2*pi*u, sin 2*pi*u).  The ball adds one coordinate for the radius
r = u**(1/d).  In 1-D the surface is {-1, +1} and the ball is U(-1, 1).
"""

from __future__ import annotations

import numpy as np
from scipy import special
from scipy.stats import qmc

METHODS = ("scattered", "random")


def uniform(n: int, low: float, high: float, rng: np.random.Generator) -> np.ndarray:
    """n samples of U(low, high)."""
    return rng.uniform(low, high, size=n)


def triangular(n: int, left: float, mode: float, right: float,
               rng: np.random.Generator) -> np.ndarray:
    """n samples of the triangular distribution on [left, right] peaking at mode."""
    return rng.triangular(left, mode, right, size=n)


def choice(n: int, options, rng: np.random.Generator) -> np.ndarray:
    """n draws (with replacement) from 1-D values -> (n,) or rows of a 2-D array -> (n, d)."""
    options = np.asarray(options)
    if options.ndim not in (1, 2) or len(options) == 0:
        raise ValueError("choice: options must be a non-empty 1-D or 2-D array")
    return options[rng.integers(len(options), size=n)]


SOBOL_MAX_DIMENSIONS = 21201  # scipy's direction numbers; beyond them points are uniform random


def cube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """n scrambled-Sobol points in [0, 1)^d (a prefix of a 2^k-point sequence); uniform random points in
    more than :data:`SOBOL_MAX_DIMENSIONS` dimensions, where no Sobol sequence is defined."""
    if d > SOBOL_MAX_DIMENSIONS:
        return rng.random((n, d))
    seed = int(rng.integers(2**63))
    try:
        sampler = qmc.Sobol(d, scramble=True, rng=seed)
    except TypeError:  # scipy < 1.15
        sampler = qmc.Sobol(d, scramble=True, seed=seed)
    k = max(int(np.ceil(np.log2(max(n, 1)))), 0)
    return sampler.random_base2(k)[:n]


def _cube_to_sphere(u: np.ndarray) -> np.ndarray:
    """Measure-preserving map [0,1)^(d-1) -> S^(d-1) in R^d (d >= 2), see module doc."""
    n, d = u.shape[0], u.shape[1] + 1
    out = np.empty((n, d))
    scale = np.ones(n)
    for i in range(d - 2):
        a = (d - i - 1) / 2.0  # coordinate i of a point on S^(d-i-1)
        t = 2.0 * special.betaincinv(a, a, u[:, i]) - 1.0
        out[:, i] = scale * t
        scale = scale * np.sqrt(np.clip(1.0 - t * t, 0.0, None))
    phi = 2.0 * np.pi * u[:, -1]
    out[:, -2], out[:, -1] = scale * np.cos(phi), scale * np.sin(phi)
    return out


def _check(method: str, d: int):
    if method not in METHODS:
        raise ValueError(f"unknown sampling method {method!r}; expected one of {METHODS}")
    if d < 1:
        raise ValueError(f"dimension must be >= 1 (got {d})")


def sphere_surface(n: int, d: int, rng: np.random.Generator,
                   method: str = "scattered") -> np.ndarray:
    """(n, d) points on the unit sphere surface (unit-norm rows)."""
    _check(method, d)
    if method == "random":
        g = rng.standard_normal((n, d))
        norm = np.linalg.norm(g, axis=1, keepdims=True)
        bad = norm[:, 0] == 0
        g[bad], norm[bad] = 1.0, np.sqrt(d)
        return g / norm
    if d == 1:
        return np.where(cube(n, 1, rng) < 0.5, -1.0, 1.0)
    return _cube_to_sphere(cube(n, d - 1, rng))


def ball(n: int, d: int, rng: np.random.Generator, method: str = "scattered") -> np.ndarray:
    """(n, d) points uniformly filling the unit ball (radius r = u**(1/d))."""
    _check(method, d)
    if method == "random":
        return sphere_surface(n, d, rng, "random") * rng.uniform(size=(n, 1)) ** (1.0 / d)
    if d == 1:
        return 2.0 * cube(n, 1, rng) - 1.0
    u = cube(n, d, rng)
    return _cube_to_sphere(u[:, 1:]) * u[:, :1] ** (1.0 / d)


def n_eval_points(d: int, n_neurons: int) -> int:
    """Default number of eval points: max(clip(500*d, 750, 2500), 2*n_neurons)."""
    return int(max(np.clip(500 * d, 750, 2500), 2 * n_neurons))
