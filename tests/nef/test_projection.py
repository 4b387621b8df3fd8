import numpy as np
import pytest

from nspec.nef.projection import from_sphere, to_sphere


@pytest.mark.parametrize("D", [1, 2, 6, 12])
def test_unit_norm_and_round_trip(D):
    rng = np.random.default_rng(D)
    means, scales = rng.uniform(-2, 2, D), rng.uniform(0.5, 3, D)
    z = rng.uniform(-0.999, 0.999, (5000, D))  # interior points
    x = means + scales * z
    y = to_sphere(x, means, scales)
    assert y.shape == (5000, D + 1)
    np.testing.assert_allclose(np.linalg.norm(y, axis=1), 1.0, atol=1e-12)
    assert np.all(y[:, -1] >= 0)
    np.testing.assert_allclose(from_sphere(y, means, scales), x, rtol=0, atol=1e-10)


def test_formula_and_clipping():
    # D = 1: theta = pi (z+1)/2 -> y = (cos theta, sin theta)
    y = to_sphere(np.array([[-1.0], [0.0], [1.0], [5.0]]), 0.0, 1.0)
    np.testing.assert_allclose(y, [[1, 0], [0, 1], [-1, 0], [-1, 0]], atol=1e-15)
    # D = 3 explicit
    z = np.array([0.2, -0.4, 0.7])
    t = np.pi * (z + 1) / 2
    s = np.sin(t)
    expect = [np.cos(t[0]), s[0] * np.cos(t[1]), s[0] * s[1] * np.cos(t[2]), s[0] * s[1] * s[2]]
    np.testing.assert_allclose(to_sphere(z, np.zeros(3), np.ones(3)), expect, atol=1e-15)
    # out-of-range inputs are clipped onto the boundary
    np.testing.assert_allclose(to_sphere([[9.0, -9.0]], 0, 1), to_sphere([[1.0, -1.0]], 0, 1))


def test_single_vector_and_centre():
    y = to_sphere(np.zeros(12), np.zeros(12), np.ones(12))
    assert y.shape == (13,)
    np.testing.assert_allclose(y, np.r_[np.zeros(12), 1.0], atol=1e-15)  # centre -> pole
    np.testing.assert_allclose(from_sphere(y, np.zeros(12), np.ones(12)), 0, atol=1e-15)
