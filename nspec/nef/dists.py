"""Sampling for NEF parameters and evaluation points (numpy ``Generator`` based).

``method="random"``: plain Monte Carlo (normalised Gaussians; ball radius u**(1/d)).
``method="scattered"``: a scrambled Sobol sequence (the points of
``scipy.stats.qmc.Sobol(d, scramble=True, rng=seed)``, seeded from ``rng``) pushed
through a measure-preserving map of the unit cube onto the sphere, so the points
are uniform in distribution but low-discrepancy.

The Sobol points are generated here, with numpy, from scipy's own direction
numbers (Joe and Kuo's table, read from scipy's data file) and the same
scrambling draws, bit for bit (tests/test_dists.py compares them): importing
``scipy.stats`` takes most of a second, longer than a small model's whole build.
Without scipy's table the generator falls back to ``scipy.stats.qmc``.

Sphere map (d >= 2, d - 1 cube coordinates u): for a uniform point on S^(k-1)
the first coordinate t has density ~ (1 - t^2)^((k-3)/2), i.e.
(t + 1)/2 ~ Beta((k-1)/2, (k-1)/2).  So t = 2*betaincinv(a, a, u) - 1 and the
rest is sqrt(1 - t^2) times a point on S^(k-2), recursively down to the circle
(cos 2*pi*u, sin 2*pi*u).  The ball adds one coordinate for the radius
r = u**(1/d).  In 1-D the surface is {-1, +1} and the ball is U(-1, 1).
The map costs about 3 us per point and coordinate (one betaincinv each), so
beyond SCATTERED_MAX_DIMENSIONS dimensions "scattered" draws what "random"
does: 2,500 eval points of a 1,000-D ensemble would take 8 s, and a fuzzed
99,999-D one 40 s.
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import numpy as np

from .. import seeds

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
SCATTERED_MAX_DIMENSIONS = 256  # beyond this the sphere and ball points are random (see the module doc)


SOBOL_BITS = 30  # scipy's default: points on a grid of 2^-30


@functools.cache
def _direction_table() -> tuple[np.ndarray, np.ndarray] | None:
    """(poly, vinit) of scipy's Sobol direction numbers, or None where scipy's data file is missing."""
    spec = importlib.util.find_spec("scipy")  # finds the package without importing it
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(spec.submodule_search_locations[0]) / "stats" / "_sobol_direction_numbers.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            return z["poly"], z["vinit"]
    except (OSError, KeyError, ValueError):
        return None


def _direction_numbers(d: int, poly: np.ndarray, vinit: np.ndarray) -> np.ndarray:
    """(d, bits) uint32 direction numbers (Bratley and Fox 1988, Algorithm 659), as scipy builds them."""
    bits = SOBOL_BITS
    v = np.zeros((d, bits), dtype=np.uint64)
    v[0] = 1
    p = poly[:d].astype(np.int64)
    deg = np.array([int(x).bit_length() - 1 for x in p])
    for m in sorted(set(deg[1:].tolist())):  # rows of one polynomial degree m share the recurrence's shape
        rows = np.flatnonzero(deg == m)
        rows = rows[rows > 0]
        r = v[rows]
        r[:, :m] = vinit[rows, :m]
        pr = p[rows].astype(np.uint64)
        for j in range(m, bits):
            new = r[:, j - m].copy()
            for k in range(m):
                take = ((pr >> np.uint64(m - 1 - k)) & np.uint64(1)).astype(bool)
                new ^= np.where(take, r[:, j - k - 1] << np.uint64(k + 1), np.uint64(0))
            r[:, j] = new
        v[rows] = r
    v <<= np.arange(bits - 1, -1, -1, dtype=np.uint64)  # column j times 2^(bits-1-j)
    return (v & np.uint64(0xFFFFFFFF)).astype(np.uint32)


def _sobol(d: int, m: int, seed: int, table) -> np.ndarray:
    """The 2^m points of scipy.stats.qmc.Sobol(d, scramble=True, rng=seed).random_base2(m)."""
    bits = SOBOL_BITS
    sv = _direction_numbers(d, *table)
    # scipy turns the seed into a Generator and spawns its own child from it: stream 0 of the seed
    rng = seeds.rng(seed, 0)
    shift = np.dot(rng.integers(2, size=(d, bits), dtype=np.uint32), 2 ** np.arange(bits, dtype=np.uint32))
    ltm = np.tril(rng.integers(2, size=(d, bits, bits), dtype=np.uint32))
    ltm[:, np.arange(bits), np.arange(bits)] = 1
    # Linear matrix scramble: bit bits-1-p of a new direction number is the parity of (row p of ltm) & v.
    rows = ltm.astype(np.uint64) @ (np.uint64(1) << np.arange(bits - 1, -1, -1, dtype=np.uint64))  # (d, bits)
    x = rows.astype(np.uint32)[:, :, None] & sv[:, None, :]  # (d, p, j); its parity, folded:
    for s in (16, 8, 4, 2, 1):
        x ^= x >> np.uint32(s)
    parity = x & np.uint32(1)
    sv = (parity << np.arange(bits - 1, -1, -1, dtype=np.uint32)[None, :, None]).sum(
        axis=1, dtype=np.uint32)
    # Point i is the shift XOR the direction numbers of the bits of i's Gray code g(i). The Gray codes of
    # 2^b..2^(b+1)-1 are those of 2^b-1..0 (reversed) with bit b set, so each block doubles the last.
    q = np.empty((2**m, d), dtype=np.uint32)
    q[0] = shift
    for b in range(m):
        np.bitwise_xor(q[2**b - 1::-1] if b else q[:1], sv[:, b], out=q[2**b:2**(b + 1)])
    return q * (1.0 / 2**bits)


def cube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """n scrambled-Sobol points in [0, 1)^d (a prefix of a 2^k-point sequence); uniform random points in
    more than :data:`SOBOL_MAX_DIMENSIONS` dimensions, where no Sobol sequence is defined."""
    if d > SOBOL_MAX_DIMENSIONS:
        return rng.random((n, d))
    seed = int(rng.integers(2**63))
    k = max(int(np.ceil(np.log2(max(n, 1)))), 0)
    table = _direction_table()
    if table is not None:
        return _sobol(d, k, seed, table)[:n]
    from scipy.stats import qmc

    try:
        sampler = qmc.Sobol(d, scramble=True, rng=seed)
    except TypeError:  # scipy < 1.15
        sampler = qmc.Sobol(d, scramble=True, seed=seed)
    return sampler.random_base2(k)[:n]


def _cube_to_sphere(u: np.ndarray) -> np.ndarray:
    """Measure-preserving map [0,1)^(d-1) -> S^(d-1) in R^d (d >= 2), see module doc."""
    n, d = u.shape[0], u.shape[1] + 1
    if d > 2:
        from scipy import special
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
    if method == "random" or d > SCATTERED_MAX_DIMENSIONS:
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
    if method == "random" or d > SCATTERED_MAX_DIMENSIONS:
        return sphere_surface(n, d, rng, "random") * rng.uniform(size=(n, 1)) ** (1.0 / d)
    if d == 1:
        return 2.0 * cube(n, 1, rng) - 1.0
    u = cube(n, d, rng)
    return _cube_to_sphere(u[:, 1:]) * u[:, :1] ** (1.0 / d)


def n_eval_points(d: int, n_neurons: int) -> int:
    """Default number of eval points: max(clip(500*d, 750, 2500), 2*n_neurons)."""
    return int(max(np.clip(500 * d, 750, 2500), 2 * n_neurons))
