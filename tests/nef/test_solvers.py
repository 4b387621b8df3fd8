import time

import numpy as np
import pytest

from nspec.nef import dists, neurons as N, solvers


def _population(n, m, d, seed=0):
    rng = np.random.default_rng(seed)
    g, b = N.gain_bias("lif", rng.uniform(200, 400, n), rng.uniform(-1, 0.9, n))
    e = dists.sphere_surface(n, d, rng)
    X = dists.ball(m, d, rng)
    return N.rates("lif", N.tuning_currents(g, b, e, X)), X


def _reference(A, Y, reg):
    m, n = A.shape
    sigma = reg * A.max()
    return np.linalg.solve(A.T @ A + m * sigma**2 * np.eye(n), A.T @ Y)


@pytest.mark.parametrize("shape", [(400, 150), (100, 300)])
@pytest.mark.parametrize("order", ["C", "F"])
def test_cholesky_primal_and_dual_match_normal_equations(shape, order):
    m, n = shape
    A, X = _population(n, m, 2)
    A = np.asarray(A, order=order)
    Y = np.column_stack([X, X[:, 0] * X[:, 1]])
    D, info = solvers.solve_lstsq(A, Y, reg=0.1)
    assert D.shape == (n, 3) and info.form == ("primal" if m >= n else "dual")
    np.testing.assert_allclose(D, _reference(A, Y, 0.1), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(info.rmse, np.sqrt(np.mean((A @ D - Y) ** 2, axis=0)))
    for j in range(3):  # one factorisation == column by column
        Dj, _ = solvers.solve_lstsq(A, Y[:, j])
        assert Dj.shape == (n,)
        np.testing.assert_allclose(Dj, D[:, j], rtol=1e-10, atol=1e-14)


def test_mixed_precision_solve_matches_the_float64_normal_equations():
    """From MIXED_MIN unknowns the Gram matrix is factored in float32 and the solution refined."""
    n = solvers.MIXED_MIN + 76
    A, X = _population(n, 2 * n, 2)
    Y = np.column_stack([X[:, 0], X[:, 0] * X[:, 1]])
    D, info = solvers.solve_lstsq(A, Y, reg=0.1)
    assert info.form == "primal"
    np.testing.assert_allclose(D, _reference(A, Y, 0.1), rtol=1e-7, atol=1e-10 * np.abs(D).max())


@pytest.mark.parametrize("shape,d", [((2000, 1000), 1), ((2400, 1200), 3), ((600, 1100), 2)])
def test_pcg_matches_the_float64_normal_equations(shape, d):
    """Nystrom-preconditioned CG: primal (m >= n) and dual, 1-D and 3-D ensembles, several
    right-hand sides and an all-zero one (a PES connection that starts at 0): the direct
    solution to 1e-7 (its stopping rule is a 1e-11 residual; measured 1e-10 to 1e-8)."""
    m, n = shape
    A, X = _population(n, m, d, seed=1)
    Y = np.column_stack([X[:, 0], np.sin(3 * X[:, -1]), np.zeros(m)])
    D, info = solvers.solve_lstsq(A, Y, reg=0.1, method="pcg")
    assert info.form == "pcg" and 0 < info.iterations < 300
    ref = _reference(A, Y, 0.1)
    np.testing.assert_allclose(D, ref, rtol=0, atol=1e-7 * np.abs(ref).max())
    assert np.all(D[:, 2] == 0)


def test_auto_picks_pcg_for_large_ensembles_and_few_outputs():
    n = solvers.PCG_MIN
    A, X = _population(n, 2 * n, 2, seed=2)
    assert solvers.solve_lstsq(A, X[:, 0])[1].form == "pcg"
    many = np.tile(X, solvers.PCG_MAX_RHS)  # more right-hand sides than pcg takes
    assert solvers.solve_lstsq(A, many)[1].form == "primal"
    small, Xs = _population(n - 1, 2 * n, 2, seed=2)
    assert solvers.solve_lstsq(small, Xs[:, 0])[1].form == "primal"


def test_pcg_falls_back_to_cholesky_when_it_does_not_converge(monkeypatch):
    A, X = _population(1000, 2000, 2, seed=4)
    monkeypatch.setattr(solvers, "PCG_MAX_ITER", 1)
    D, info = solvers.solve_lstsq(A, X, method="pcg")
    assert info.form == "primal"
    np.testing.assert_allclose(D, _reference(A, X, 0.1), rtol=1e-7, atol=1e-10 * np.abs(D).max())


def test_gram_is_symmetric_product():
    A = np.random.default_rng(0).standard_normal((50, 20))
    for M in (A, np.asfortranarray(A), A[::2]):
        np.testing.assert_allclose(solvers.gram(M), M.T @ M, rtol=1e-12, atol=1e-12)


def test_lsqr_matches_cholesky():
    """1000 eval points, 300 LIF, 2-D: relative RMSE difference measured ~1e-7
    (tol 1e-6); the requirement here is < 1e-3."""
    A, X = _population(300, 1000, 2, seed=3)
    Y = np.column_stack([X, np.linalg.norm(X, axis=1)])
    Dc, ic = solvers.solve_lstsq(A, Y, method="cholesky")
    Dl, il = solvers.solve_lstsq(A, Y, method="lsqr")
    assert il.method == "lsqr" and il.iterations > 0
    assert np.all(np.abs(il.rmse / ic.rmse - 1) < 1e-3), (il.rmse, ic.rmse)
    assert np.abs(Dl - Dc).max() < 1e-2 * np.abs(Dc).max()


def test_degenerate_and_bad_inputs():
    D, info = solvers.solve_lstsq(np.zeros((20, 5)), np.ones((20, 2)))
    assert np.all(D == 0) and info.form == "lstsq"
    with pytest.raises(ValueError, match="shape"):
        solvers.solve_lstsq(np.ones((20, 5)), np.ones(19))
    with pytest.raises(ValueError, match="method"):
        solvers.solve_lstsq(np.ones((20, 5)), np.ones(20), method="svd")


def test_weights_from_decoders():
    rng = np.random.default_rng(0)
    n_pre, n_post, k, d_post = 30, 20, 3, 2
    D = rng.standard_normal((n_pre, k))
    E = dists.sphere_surface(n_post, d_post, rng)
    gain, T, radius = rng.uniform(1, 5, n_post), rng.standard_normal((d_post, k)), 2.0
    W = solvers.weights_from_decoders(D, E, gain, radius, T)
    assert W.shape == (n_post, n_pre)
    a = rng.uniform(0, 300, n_pre)
    bias = rng.standard_normal(n_post)
    x_hat = T @ (D.T @ a)
    J = N.tuning_currents(gain, bias, E, x_hat[None], radius)[0]
    np.testing.assert_allclose(W @ a + bias, J)
    D2 = D[:, :2]
    np.testing.assert_allclose(solvers.weights_from_decoders(D2, E, gain, 1.0),
                               gain[:, None] * E @ D2.T)
    np.testing.assert_allclose(solvers.weights_from_decoders(D2, E, gain, 1.0, 0.5),
                               0.5 * gain[:, None] * E @ D2.T)
    with pytest.raises(ValueError, match="transform"):
        solvers.weights_from_decoders(D, E, gain)
    with pytest.raises(ValueError, match="transform"):
        solvers.weights_from_decoders(D, E, gain, 1.0, np.ones((3, 3)))


@pytest.mark.slow
def test_large_timings():
    """n = 4096 LIF, m = 8192 eval points, 2-D, Y = (x0, x1, |x|).  Measured on
    the shared 2-core dev machine: Gram dsyrk best 1.06-1.13 s vs A.T @ A best
    1.16-1.28 s (2 threads; both 2.1 s single-threaded); cholesky 1.8 s total
    (k = 1 or 3); lsqr tol 1e-6: 62 iterations, ~1.2 s per column (3.8-4.2 s
    for k = 3); relative RMSE difference 6e-6.  Run: pytest tests/nef -m slow -s
    """
    A, X = _population(4096, 8192, 2)
    Y = np.column_stack([X, np.linalg.norm(X, axis=1)])
    t = {"A.T@A": [], "dsyrk": []}
    for _ in range(3):  # interleaved, medians: the machine is shared
        for name, fn in [("A.T@A", lambda: A.T @ A), ("dsyrk", lambda: solvers.gram(A))]:
            t0 = time.perf_counter()
            fn()
            t[name].append(time.perf_counter() - t0)
    t = {k: float(np.median(v)) for k, v in t.items()}
    Dc, ic = solvers.solve_lstsq(A, Y)
    Dl, il = solvers.solve_lstsq(A, Y, method="lsqr")
    rel = np.abs(il.rmse / ic.rmse - 1).max()
    print(f"\ngram: A.T@A {t['A.T@A']:.2f} s, dsyrk {t['dsyrk']:.2f} s; cholesky "
          f"{ic.time:.2f} s; lsqr {il.time:.2f} s ({il.iterations} it); rel rmse diff {rel:.1e}")
    assert rel < 1e-3
    assert t["dsyrk"] <= 1.25 * t["A.T@A"], t  # why gram() uses dsyrk: never much slower, usually faster
