import warnings

import numpy as np
import pytest

from nspec.kinds.neurons import NEURONS
from nspec.nef import dists, neurons as N, solvers

IDEAL = ("lif", "lif_rate", "relu", "spiking_relu")


def test_kinds_and_defaults():
    assert N.KINDS[:6] == ("lif", "lif_rate", "relu", "spiking_relu", "loihi_lif", "loihi_spiking_relu")
    for k in ("lif", "loihi_lif"):
        assert NEURONS[k].params() == {"tau_rc": 0.02, "tau_ref": 0.002, "min_voltage": 0.0}
    assert NEURONS["lif_rate"].params() == {"tau_rc": 0.02, "tau_ref": 0.002}
    for k in ("relu", "spiking_relu", "loihi_spiking_relu"):
        assert NEURONS[k].params() == {}
    with pytest.raises(ValueError, match="unknown neuron kind"):
        N.rates("izhikevich", 1.0)


def test_loihi_discretisation_numbers():
    dt = 0.001
    assert N.loihi_synapse_decay(0.005, dt) == 741
    assert N.loihi_decay(0.02, dt) == 200
    assert N.loihi_refractory_steps(0.002, dt) == 3
    assert N.loihi_decay(np.inf, dt) == 0  # spiking ReLU: no leak
    tau_rc, tau_ref = N.loihi_lif_constants(0.02, 0.002, dt)
    assert tau_ref == pytest.approx(0.002)
    assert tau_rc == pytest.approx(-dt / np.log1p(-200 / 4095))  # 19.97 ms


def test_lif_j10_ideal_vs_loihi():
    ideal = N.rates("lif", 10.0)
    assert ideal == pytest.approx(1 / (0.002 + 0.02 * np.log1p(1 / 9)))
    assert 243 < ideal < 244  # 243.47 Hz
    assert N.rates("loihi_lif", 10.0, dt=0.001) == 200.0  # ceil(4.10 ms) = 5 steps


def test_rate_curves_values_and_no_warnings():
    J = np.array([[-5.0, 0.0, 0.5], [1.0, 1.0 + 1e-300, 1e6]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for k in N.KINDS:
            r = N.rates(k, J)
            assert r.shape == J.shape and np.all(np.isfinite(r)) and np.all(r >= 0)
        r = N.rates("loihi_spiking_relu", np.array([0.0, 1e-320, 150.0, 500.0, 2000.0]))
    assert np.allclose(r, [0, 0, 1000 / 7, 500, 1000])  # 1/(dt*ceil(1/(J dt)))
    assert np.array_equal(N.rates("relu", J), np.maximum(J, 0))
    assert np.all(N.rates("lif", J)[0] == 0) and N.rates("lif", 1.0) == 0
    # Loihi rates snap to 1000/k Hz
    r = N.rates("loihi_lif", np.linspace(1.01, 50, 500))
    k = 1000.0 / r[r > 0]
    assert np.allclose(k, np.round(k))


@pytest.mark.parametrize("kind", IDEAL)
def test_tuning_curve_intercept_and_max_rate(kind):
    rng = np.random.default_rng(0)
    n = 2000
    m, c = rng.uniform(200, 400, n), rng.uniform(-1, 0.9, n)
    g, b = N.gain_bias(kind, m, c)
    for radius in (1.0, 2.0):
        J_c = N.tuning_currents(g, b, np.ones((n, 1)), (c * radius)[:, None], radius)
        assert np.all(N.rates(kind, np.diag(J_c)) == 0)  # silent at the intercept
        assert np.all(N.rates(kind, np.diag(J_c) + 1e-9) > 0)  # ... and just above it
    J_max = N.tuning_currents(g, b, np.ones((n, 1)), np.ones((1, 1)))[0]
    np.testing.assert_allclose(J_max, g + b, rtol=0, atol=0)
    np.testing.assert_allclose(N.rates(kind, J_max), m, rtol=1e-12, atol=1e-12)
    m2, c2 = N.max_rates_intercepts(kind, g, b)
    np.testing.assert_allclose(m2, m, rtol=1e-12)
    np.testing.assert_allclose(c2, c, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", ["loihi_lif", "loihi_spiking_relu"])
def test_loihi_gain_bias_snaps(kind):
    m, c = np.array([100.0, 110.0, 120.0, 250.0]), np.array([-0.5, 0.0, 0.3, 0.5])
    g, b = N.gain_bias(kind, m, c)
    r = N.rates(kind, g + b)
    np.testing.assert_allclose(r, 1 / (0.001 * np.ceil(1 / (m * 0.001))))  # 100, 100, 111.1, 250
    assert np.all(N.rates(kind, g * c + b) == 0)
    _, c2 = N.max_rates_intercepts(kind, g, b)
    np.testing.assert_allclose(c2, c, atol=1e-12)


def test_gain_bias_guards():
    with pytest.raises(ValueError, match="1/tau_ref"):
        N.gain_bias("lif", [500.0], [0.0])
    with pytest.raises(ValueError, match="intercepts"):
        N.gain_bias("lif", [100.0], [1.0])
    with pytest.raises(ValueError, match="intercepts"):
        N.gain_bias("relu", [100.0], [-1.5])
    with pytest.raises(ValueError, match="max_rates"):
        N.gain_bias("relu", [0.0], [0.0])
    N.gain_bias("relu", [2000.0], [-1.0])  # no rate limit for ReLU; c = -1 allowed


def test_tuning_currents_shapes():
    rng = np.random.default_rng(1)
    g, b = rng.uniform(1, 2, 5), rng.uniform(-1, 1, 5)
    e = dists.sphere_surface(5, 3, rng)
    x = rng.standard_normal((7, 3))
    J = N.tuning_currents(g, b, e, x, radius=2.0)
    assert J.shape == (7, 5)
    np.testing.assert_allclose(J[3, 2], g[2] * x[3] @ e[2] / 2.0 + b[2])
    assert N.tuning_currents(g, b, np.ones(5), np.linspace(-1, 1, 4)).shape == (4, 5)


def test_1d_lif_population_decodes_identity():
    """100 LIF, max_rates U(200,400), intercepts U(-1,0.9), encoders +-1:
    RMSE of f(x) = x over the 750 eval points measured 0.0049-0.0064 (seeds 0-4)."""
    errs = []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        g, b = N.gain_bias("lif", dists.uniform(100, 200, 400, rng),
                           dists.uniform(100, -1, 0.9, rng))
        e = dists.sphere_surface(100, 1, rng)
        X = dists.ball(dists.n_eval_points(1, 100), 1, rng)
        A = N.rates("lif", N.tuning_currents(g, b, e, X))
        _, info = solvers.solve_lstsq(A, X)
        errs.append(info.rmse[0])
    print("1-D LIF 100 neurons, RMSE f(x)=x:", np.round(errs, 5))
    assert max(errs) < 0.01
