"""Decoders by regularised least squares, and full weights from decoders.

A: (m, n) rates at m eval points (Hz); Y: (m, k) targets; sigma = reg * max(A).
Decoders D: (n, k) minimise |A D - Y|^2 + m sigma^2 |D|^2, i.e.

    primal (m >= n):  (A^T A + m sigma^2 I) D = A^T Y
    dual   (m <  n):  D = A^T (A A^T + m sigma^2 I)^-1 Y

All k right-hand sides share one factorisation.  The Gram matrix is formed with
a symmetric rank-k update (BLAS dsyrk on the Fortran-ordered view A.T, no copy),
filling only the upper triangle that cho_factor reads.  On this project's
2-core machine, n = 4096, m = 8192 (LIF rates): dsyrk best 1.06-1.13 s vs
numpy A.T @ A best 1.16-1.28 s (numpy also calls syrk, then mirrors the
triangle); single-threaded both 2.1 s.  The whole cholesky solve is ~1.8 s.
``lsqr`` (scipy.sparse.linalg.lsqr, damp = sqrt(m)*sigma, one column at a time)
never forms the Gram matrix: 62 iterations at tol 1e-6, ~1.2 s per column,
RMSE within 6e-6 (relative) of cholesky.

``pcg`` never forms the Gram matrix either: conjugate gradients on the same
normal equations, preconditioned with a randomised Nystrom approximation of
the Gram matrix's top eigenspace (Frangella, Tropp & Udell, "Randomized Nystrom
preconditioning", SIAM J. Matrix Anal. Appl. 44, 2023). The rates of a
low-dimensional ensemble have few singular values above the regulariser (for
the rover's 2-D and 3-D 4096-neuron ensembles 83 and 138 with s^2 > m sigma^2),
so a sketch of rank n/32 within [16, 64] (two float32 passes over A) leaves a
system that CG solves in 7-35 iterations of two float32 passes over A each, with
float64 iterates and residuals (see _pcg). Single-threaded, n = 4096, m = 8192:
0.63-0.77 s against 2.6-3.4 s for the mixed cholesky, the same decoders to 3e-8;
n = 1000, m = 2000 (1-D): 0.026 s against 0.072 s. (A rank-16 sketch there takes
0.024 s, rank 64 0.044 s; on the 4096-neuron ensembles rank 64 is the fastest.)
A 13-D ensemble of 1000 neurons with 6 right-hand sides takes 36 iterations
(0.86 s against 0.30 s), so ``auto`` (the default) uses pcg from PCG_MIN
unknowns with at most PCG_MAX_RHS right-hand sides, cholesky otherwise, and
cholesky after a pcg that does not converge within its budget.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

# scipy.linalg is imported where a solve needs it: a compile whose decoders all come from the
# cache (and `nspec validate`) never pays its import.

METHODS = ("auto", "cholesky", "pcg", "lsqr")


@dataclass
class SolveInfo:
    """rmse: (k,) RMSE of A @ D against Y per column (NaN when unknown, e.g.
    a cache hit); method; form ("primal", "dual", "iterative", "lstsq"
    fallback or "cache"); time in s;
    iterations (lsqr: max over columns); cached: served from a DecoderCache."""

    rmse: np.ndarray
    method: str
    form: str = ""
    time: float = 0.0
    iterations: int = 0
    cached: bool = False


def _syrk(A: np.ndarray, outer: bool) -> np.ndarray:
    """Upper triangle of A^T A (outer=False) or A A^T (outer=True) by dsyrk (ssyrk for
    float32 A), without copying A (C-order A is passed as its F-order transpose)."""
    from scipy.linalg.blas import dsyrk, ssyrk

    syrk = ssyrk if A.dtype == np.float32 else dsyrk
    if A.flags.f_contiguous:
        return syrk(1.0, A, trans=0 if outer else 1, lower=0)
    return syrk(1.0, np.ascontiguousarray(A).T, trans=1 if outer else 0, lower=0)


MIXED_MIN = 512  # from this many unknowns the Gram matrix is formed in float32 and refined
REFINE_TOL = 1e-10  # refinement stops when the correction is below this fraction of the solution


def _mixed(A: np.ndarray, Y: np.ndarray, damp2: float, dual: bool) -> np.ndarray | None:
    """Factor the Gram matrix in float32 (half the time of float64), then refine in float64.

    Iterative refinement: x <- x + G32^-1 r with the residual r = b - G x computed
    from A in float64 without forming G, until the correction is below REFINE_TOL of x.
    The float32 Gram differs from the exact one by ~1e-7 of its entries while the
    regulariser m sigma^2 bounds its smallest eigenvalue, so each step gains
    several digits (2-3 steps); the result matches the float64 solve to ~1e-9.
    None where the refinement does not converge in 8 steps (a Gram matrix too badly
    conditioned for float32): the caller then solves in float64.
    """
    import scipy.linalg

    A32 = A.astype(np.float32)
    G = _syrk(A32, outer=dual)
    G[np.diag_indices_from(G)] += damp2
    cf = scipy.linalg.cho_factor(G, lower=False, overwrite_a=True, check_finite=False)

    def apply(x):  # G x in float64
        return (A @ (A.T @ x) if dual else A.T @ (A @ x)) + damp2 * x

    b = Y if dual else A.T @ Y
    x = scipy.linalg.cho_solve(cf, b.astype(np.float32), check_finite=False).astype(np.float64)
    for _ in range(8):
        dx = scipy.linalg.cho_solve(cf, (b - apply(x)).astype(np.float32), check_finite=False)
        x += dx
        if np.max(np.abs(dx)) <= REFINE_TOL * max(np.max(np.abs(x)), 1e-300):
            return A.T @ x if dual else x
    return None


def gram(A) -> np.ndarray:
    """A^T A (n, n) via dsyrk, as a full symmetric matrix."""
    G = _syrk(np.asarray(A, dtype=np.float64), outer=False)
    i, j = np.tril_indices_from(G, -1)
    G[i, j] = G[j, i]
    return G


def _cholesky(A: np.ndarray, Y: np.ndarray, damp2: float) -> tuple[np.ndarray, str]:
    """Primal solve when m >= n, dual when m < n; one factorisation for all columns."""
    import scipy.linalg

    m, n = A.shape
    dual = m < n
    if min(m, n) >= MIXED_MIN:
        try:
            D = _mixed(A, Y, damp2, dual)
        except np.linalg.LinAlgError:  # not positive definite in float32
            D = None
        if D is not None and np.isfinite(D).all():
            return D, "dual" if dual else "primal"
    G = _syrk(A, outer=dual)  # only the upper triangle is read by cho_factor
    G[np.diag_indices_from(G)] += damp2
    cf = scipy.linalg.cho_factor(G, lower=False, overwrite_a=True, check_finite=False)
    if dual:
        return A.T @ scipy.linalg.cho_solve(cf, Y, check_finite=False), "dual"
    return scipy.linalg.cho_solve(cf, A.T @ Y, check_finite=False), "primal"


PCG_MIN = 1000  # "auto" uses pcg from this many unknowns (below, forming the Gram matrix is cheap)
PCG_MAX_RHS = 4  # ... and up to this many right-hand sides (each costs its own matvecs)
PCG_RANK = (16, 64)  # rank of the Nystrom sketch: n // 32 unknowns, within these bounds
PCG_TOL = 1e-11  # pcg stops when each column's residual is below this fraction of its right-hand side
PCG_RELIABLE = 1e-4  # ... recomputing it in float64 whenever it has fallen by this factor
PCG_MAX_ITER = 300  # a pcg solve that needs more iterations (n // 10 below 3000 unknowns) falls back


@functools.lru_cache(maxsize=4)
def _sketch_basis(n: int, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """The fixed orthonormal Gaussian test matrix (n, rank) of every sketch this size, float64 and float32."""
    Q = np.linalg.qr(np.random.default_rng(0).standard_normal((n, rank)))[0]
    Q.flags.writeable = False
    Q32 = Q.astype(np.float32)
    Q32.flags.writeable = False
    return Q, Q32


def _nystrom(B32: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvectors U (n, r) and eigenvalues lam (r,) of a rank-r Nystrom approximation of B^T B.

    The sketch is B^T (B Q) for an orthonormal Gaussian Q of a fixed seed (so a solve is
    reproducible), in float32, shifted by nu (a multiple of float32's epsilon) so that its
    core is positive definite, as in Frangella, Tropp & Udell's Algorithm 2.1."""
    import scipy.linalg

    n = B32.shape[1]
    Q, Q32 = _sketch_basis(n, rank)
    S = (B32.T @ (B32 @ Q32)).astype(np.float64)
    nu = np.sqrt(n) * np.finfo(np.float32).eps * np.linalg.norm(S)  # Frobenius: >= |S|_2, a cheap bound
    S += nu * Q
    core = Q.T @ S
    C = np.linalg.cholesky((core + core.T) / 2)
    F = scipy.linalg.solve_triangular(C, S.T, lower=True, check_finite=False).T
    U, s, _ = np.linalg.svd(F, full_matrices=False)
    return U, np.maximum(s * s - nu, 0.0)


def _pcg(A: np.ndarray, Y: np.ndarray, damp2: float, dual: bool, max_iter: int) -> tuple[np.ndarray, int] | None:
    """(D, iterations) of the regularised normal equations by Nystrom-preconditioned CG, or None where
    CG does not converge in ``max_iter`` iterations (the caller then uses cholesky).

    B is A (primal) or A^T (dual); the system is (B^T B + damp2 I) x = b. The iterates are float64,
    the products with B float32 (half the memory traffic, which bounds their speed), with reliable
    updates: whenever a column's residual has fallen PCG_RELIABLE below its last exact value, the
    residual is recomputed from B in float64, so the float32 rounding never accumulates. A column
    stops when its exact residual is below PCG_TOL of b's."""
    B = A.T if dual else A
    B32 = B.astype(np.float32)
    n = B.shape[1]
    U, lam = _nystrom(B32, min(n, max(PCG_RANK[0], min(PCG_RANK[1], n // 32))))
    scale = ((lam[-1] + damp2) / (lam + damp2) - 1.0)[:, None]

    def precondition(R):  # P^-1 = (lam_r + damp2) U (Lam + damp2)^-1 U^T + (I - U U^T)
        return R + U @ (scale * (U.T @ R))

    def dot(U, V):
        return np.einsum("ij,ij->j", U, V)

    b = Y if dual else A.T @ Y
    X = np.zeros_like(b)
    R = b.copy()
    Z = precondition(R)
    P = Z.copy()
    rz = dot(R, Z)
    stop = PCG_TOL * np.linalg.norm(b, axis=0)
    exact = np.linalg.norm(R, axis=0)  # each column's residual at its last exact computation
    for it in range(1, max_iter + 1):
        Q = (B32.T @ (B32 @ P.astype(np.float32))).astype(np.float64) + damp2 * P
        pq = dot(P, Q)
        alpha = np.divide(rz, pq, out=np.zeros_like(rz), where=pq > 0)
        X += alpha * P
        R -= alpha * Q
        norm = np.linalg.norm(R, axis=0)
        if np.any(norm < PCG_RELIABLE * exact) or np.all(norm <= stop):
            R = b - (B.T @ (B @ X) + damp2 * X)
            exact = norm = np.linalg.norm(R, axis=0)
            if np.all(norm <= stop):
                return (A.T @ X if dual else X), it
        Z = precondition(R)
        rz_new = dot(R, Z)
        P = Z + np.divide(rz_new, rz, out=np.zeros_like(rz), where=rz > 0) * P
        rz = rz_new
    return None


def _lsqr(A, Y, damp, tol, iter_lim):
    from scipy.sparse.linalg import lsqr

    D = np.empty((A.shape[1], Y.shape[1]))
    its = 0
    for j in range(Y.shape[1]):
        res = lsqr(A, Y[:, j], damp=damp, atol=tol, btol=tol, iter_lim=iter_lim)
        D[:, j], its = res[0], max(its, int(res[2]))
    return D, its


def solve_lstsq(A, Y, reg: float = 0.1, method: str = "auto", tol: float = 1e-6,
                iter_lim: int | None = None) -> tuple[np.ndarray, SolveInfo]:
    """Decoders D (n, k) [or (n,) for 1-D Y] for rates A (m, n) and targets Y (m, k).

    Solves (A^T A + m sigma^2 I) D = A^T Y with sigma = reg * max(A) (see the
    module doc).  ``tol`` and ``iter_lim`` apply to ``method="lsqr"`` only.
    If sigma is 0 (all-silent A or reg = 0) and the system is singular, falls
    back to the minimum-norm solution (scipy.linalg.lstsq).
    """
    if method not in METHODS:
        raise ValueError(f"unknown solver method {method!r}; expected one of {METHODS}")
    t0 = time.perf_counter()
    A = np.asarray(A, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    vec = Y.ndim == 1
    Y2 = Y[:, None] if vec else Y
    if A.ndim != 2 or Y2.ndim != 2 or A.shape[0] != Y2.shape[0]:
        raise ValueError(f"shape mismatch: A {A.shape}, Y {Y.shape}")
    m = A.shape[0]
    sigma = reg * float(A.max()) if A.size else 0.0
    its = 0
    damp2 = m * (sigma * sigma)  # inf, not OverflowError, for a huge reg
    n_unknowns = min(A.shape)
    if method == "auto":
        method = "pcg" if n_unknowns >= PCG_MIN and Y2.shape[1] <= PCG_MAX_RHS else "cholesky"
    D = None
    if method == "lsqr":
        D, its = _lsqr(A, Y2, np.sqrt(m) * sigma, tol, iter_lim)
        form = "iterative"
    elif method == "pcg" and 0 < damp2 < np.inf and n_unknowns > 1:
        try:
            found = _pcg(A, Y2, damp2, A.shape[0] < A.shape[1], min(PCG_MAX_ITER, max(30, n_unknowns // 10)))
        except np.linalg.LinAlgError:  # a sketch too degenerate to factor
            found = None
        if found is not None:
            D, its = found
            form = "pcg"
    if D is None and method != "lsqr":
        try:
            D, form = _cholesky(A, Y2, damp2)
        except np.linalg.LinAlgError:
            import scipy.linalg

            D, form = scipy.linalg.lstsq(A, Y2)[0], "lstsq"
    rmse = np.sqrt(np.mean((A @ D - Y2) ** 2, axis=0))
    info = SolveInfo(rmse, method, form, time.perf_counter() - t0, its)
    return (D[:, 0] if vec else D), info


def weights_from_decoders(D, encoders_post, gain_post, radius_post: float = 1.0,
                          transform=None) -> np.ndarray:
    """Full weights W (n_post, n_pre) = (gain/radius)[:, None] * E_post @ T @ D^T.

    D: (n_pre, k) decoders; T: (d_post, k) matrix, a scalar, or None (identity,
    needs k == d_post); E_post: (n_post, d_post); gain_post: (n_post,).
    Then J_post = W @ a_pre + bias_post equals tuning_currents of T @ (D^T a_pre).
    """
    D = np.asarray(D, float)
    D = D[:, None] if D.ndim == 1 else D
    E = np.asarray(encoders_post, float)
    E = E[:, None] if E.ndim == 1 else E
    if transform is None:
        T = np.eye(E.shape[1], D.shape[1]) if E.shape[1] == D.shape[1] else None
        if T is None:
            raise ValueError(f"transform needed: decoders give {D.shape[1]}-D, "
                             f"post is {E.shape[1]}-D")
    else:
        T = np.asarray(transform, float)
        T = T * np.eye(E.shape[1], D.shape[1]) if T.ndim == 0 else T
        if T.shape != (E.shape[1], D.shape[1]):
            raise ValueError(f"transform shape {T.shape} != (d_post, k) = "
                             f"{(E.shape[1], D.shape[1])}")
    scale = np.asarray(gain_post, float) / radius_post
    return scale[:, None] * ((E @ T) @ D.T)
