import numpy as np
import pytest

from nspec.nef import dists, neurons as N, solvers

METHODS = ("scattered", "random")


def test_scalar_distributions():
    rng = np.random.default_rng(0)
    u = dists.uniform(10000, 200, 400, rng)
    assert u.shape == (10000,) and u.min() >= 200 and u.max() < 400
    assert abs(u.mean() - 300) < 3
    t = dists.triangular(10000, -1, 0.5, 1, rng)
    assert t.min() >= -1 and t.max() <= 1 and abs(t.mean() - 0.5 / 3) < 0.02
    c = dists.choice(1000, [1.0, -1.0], rng)
    assert c.shape == (1000,) and set(np.unique(c)) == {-1.0, 1.0}
    rows = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    c2 = dists.choice(50, rows, rng)
    assert c2.shape == (50, 2) and all(any(np.array_equal(r, o) for o in rows) for r in c2)
    with pytest.raises(ValueError):
        dists.choice(3, [], rng)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("d", [1, 2, 3, 13])
def test_sphere_and_ball(method, d):
    rng = np.random.default_rng(d)
    s = dists.sphere_surface(1000, d, rng, method)
    assert s.shape == (1000, d)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0, atol=1e-12)
    assert np.abs(s.mean(0)).max() < 0.1
    b = dists.ball(1000, d, rng, method)
    assert b.shape == (1000, d)
    r = np.linalg.norm(b, axis=1)
    assert r.max() <= 1 + 1e-12 and np.abs(b.mean(0)).max() < 0.1
    # uniform in the ball: P(r < 0.5) = 0.5**d, E[x_0^2] = 1/(d+2)
    assert abs(np.mean(r < 0.5) - 0.5**d) < 0.05
    assert abs(np.mean(b[:, 0] ** 2) - 1 / (d + 2)) < 0.02


def test_one_d_cases():
    rng = np.random.default_rng(0)
    for m in METHODS:
        s = dists.sphere_surface(500, 1, rng, m)
        assert set(np.unique(s)) == {-1.0, 1.0}
        b = dists.ball(500, 1, rng, m)
        assert b.min() >= -1 and b.max() <= 1 and abs(b.std() - 1 / np.sqrt(3)) < 0.03


def test_reproducible_and_bad_args():
    a = dists.ball(100, 3, np.random.default_rng(5))
    assert np.array_equal(a, dists.ball(100, 3, np.random.default_rng(5)))
    assert not np.array_equal(a, dists.ball(100, 3, np.random.default_rng(6)))
    with pytest.raises(ValueError, match="method"):
        dists.ball(10, 2, np.random.default_rng(0), "sobol")


def test_n_eval_points():
    assert dists.n_eval_points(1, 100) == 750
    assert dists.n_eval_points(2, 100) == 1000
    assert dists.n_eval_points(13, 100) == 2500
    assert dists.n_eval_points(2, 4096) == 8192


def test_scattered_integrates_better():
    """Error of E[x_0^2] = 1/(d+2) over 1000 ball points, mean of 10 seeds:
    measured d=3: scattered 2.2e-4, random 3.5e-3 (16x); d=13: 1.1e-4 vs 1.8e-3."""
    for d in (3, 13):
        err = {m: np.mean([abs(np.mean(dists.ball(1000, d, np.random.default_rng(s), m)[:, 0] ** 2)
                               - 1 / (d + 2)) for s in range(10)]) for m in METHODS}
        assert err["scattered"] < 0.3 * err["random"], err


def test_scattered_eval_points_decode_better():
    """d=2, 200 LIF (default dists), 1000 eval points, decode f(x)=x; RMSE on
    20000 held-out points (an independent scramble: randomised QMC is an
    unbiased, low-variance estimate of the error over the ball), seeds 0-7.
    Measured: scattered 0.00798 vs random 0.00806 mean RMSE (1 % lower),
    lower on 7/8 seeds; test-minus-train gap 1.1e-4 vs 2.7e-4."""
    d, n, res, gap = 2, 200, {m: [] for m in METHODS}, {m: [] for m in METHODS}
    for seed in range(8):
        rng = np.random.default_rng(seed)
        g, b = N.gain_bias("lif", rng.uniform(200, 400, n), rng.uniform(-1, 0.9, n))
        e = dists.sphere_surface(n, d, rng)
        test = dists.ball(20000, d, np.random.default_rng(1000 + seed))
        A_test = N.rates("lif", N.tuning_currents(g, b, e, test))
        for m in METHODS:
            X = dists.ball(dists.n_eval_points(d, n), d, np.random.default_rng(50 + seed), m)
            D, info = solvers.solve_lstsq(N.rates("lif", N.tuning_currents(g, b, e, X)), X)
            res[m].append(np.sqrt(np.mean((A_test @ D - test) ** 2)))
            gap[m].append(res[m][-1] - info.rmse[0])
    s, r = np.array(res["scattered"]), np.array(res["random"])
    print(f"held-out RMSE scattered {s.mean():.5f} random {r.mean():.5f}, scattered lower "
          f"on {np.sum(s < r)}/8; test-train gap {np.mean(gap['scattered']):.1e} vs "
          f"{np.mean(gap['random']):.1e}")
    assert s.mean() < r.mean() and np.sum(s < r) >= 6
    assert np.mean(gap["scattered"]) < 0.6 * np.mean(gap["random"])


@pytest.mark.parametrize("d", [1, 2, 3, 5, 13, 40, 600])
def test_sobol_points_equal_scipy(d):
    """nspec draws scipy's scrambled Sobol points itself (bit for bit), so builds need not import scipy.stats."""
    from scipy.stats import qmc

    table = dists._direction_table()
    assert table is not None  # scipy's direction numbers are found without importing scipy.stats
    for seed in (0, 987654321, 2**63 - 1):
        for m in (0, 1, 3, 10):
            try:
                ref = qmc.Sobol(d, scramble=True, rng=seed).random_base2(m)
            except TypeError:  # scipy < 1.15 seeds its Sobol engine another way
                pytest.skip("scipy < 1.15")
            assert np.array_equal(dists._sobol(d, m, seed, table), ref), (d, seed, m)


def test_cube_without_scipy_table_falls_back(monkeypatch):
    """Without scipy's data file the same points come from scipy.stats.qmc."""
    a = dists.cube(100, 3, np.random.default_rng(5))
    monkeypatch.setattr(dists, "_direction_table", lambda: None)
    assert np.array_equal(dists.cube(100, 3, np.random.default_rng(5)), a)


def test_very_high_dimensional_points_are_drawn_at_once():
    """Beyond SCATTERED_MAX_DIMENSIONS "scattered" is "random": the sphere map's betaincinv per
    coordinate would take ~40 s for a fuzzed 99,999-D ensemble."""
    import time

    d = dists.SCATTERED_MAX_DIMENSIONS + 1
    t = time.perf_counter()
    for draw in (dists.sphere_surface, dists.ball):
        a = draw(300, d, np.random.default_rng(0))
        b = draw(300, d, np.random.default_rng(0), method="random")
        np.testing.assert_array_equal(a, b)
    big = dists.sphere_surface(100, 99_999, np.random.default_rng(1))
    np.testing.assert_allclose(np.linalg.norm(big, axis=1), 1.0, rtol=1e-12)
    assert time.perf_counter() - t < 5.0
