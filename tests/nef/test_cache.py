import os
import threading

import numpy as np

import pytest

from nspec.kinds.neurons import NEURONS
from nspec.nef import cache as C, dists, neurons as N


def _parts(seed=0, n=40, m=200):
    rng = np.random.default_rng(seed)
    g, b = N.gain_bias("lif", rng.uniform(200, 400, n), rng.uniform(-1, 0.9, n))
    return dict(kind="lif", params=NEURONS["lif"].params(), dt=0.001, gain=g, bias=b,
                encoders=dists.sphere_surface(n, 1, rng), eval_points=dists.ball(m, 1, rng),
                radius=1.0)


def _A_fn(p, calls):
    def fn():
        calls.append(1)
        return N.rates(p["kind"], N.tuning_currents(p["gain"], p["bias"], p["encoders"],
                                                    p["eval_points"], p["radius"]), p["params"])
    return fn


def test_default_root(monkeypatch, tmp_path):
    monkeypatch.setenv("NSPEC_CACHE_DIR", str(tmp_path / "c"))
    assert C.DecoderCache().root == tmp_path / "c"
    monkeypatch.delenv("NSPEC_CACHE_DIR")
    assert C.DecoderCache().root.parts[-3:] == (".cache", "nspec", "decoders")


def test_keys_differ_on_any_input():
    p = _parts()
    k0 = C.DecoderCache.key(**p)
    assert k0 == C.DecoderCache.key(**dict(reversed(list(p.items()))))  # order-free
    assert len(k0) == 64 and int(k0, 16) >= 0
    variants = [
        dict(p, kind="lif_rate"), dict(p, dt=0.002), dict(p, radius=2.0),
        dict(p, params={"tau_rc": 0.02, "tau_ref": 0.001}),
        dict(p, gain=p["gain"].astype(np.float32)),  # dtype
        dict(p, gain=p["gain"].reshape(1, -1)),  # shape
        dict(p, bias=p["bias"] + 1e-15), dict(p, extra=None),
    ]
    enc = p["encoders"].copy()
    enc[0] *= -1
    variants.append(dict(p, encoders=enc))
    keys = {C.DecoderCache.key(**v) for v in variants}
    assert len(keys) == len(variants) and k0 not in keys
    assert C.DecoderCache.key(a=np.float64(0.1)) == C.DecoderCache.key(a=0.1)
    assert C.DecoderCache.key(a="1") != C.DecoderCache.key(a=1)
    with pytest.raises(TypeError):
        C.DecoderCache.key(a=object())


def test_version_in_key(monkeypatch):
    k = C.DecoderCache.key(a=1)
    monkeypatch.setattr(C, "SOLVER_VERSION", "other")
    assert C.DecoderCache.key(a=1) != k


def test_get_put_hit_miss(tmp_path):
    c = C.DecoderCache(tmp_path)
    k = c.key(x=np.arange(3))
    assert c.get(k) is None
    D = np.random.default_rng(0).standard_normal((10, 2))
    path = c.put(k, D)
    assert path.exists() and path.parent.parent == tmp_path
    np.testing.assert_array_equal(c.get(k), D)
    assert [f.name for f in path.parent.iterdir()] == [path.name]  # no temp files left


def test_a_get_that_knows_the_shape_hits(tmp_path):
    """The compile always asks with the decoders' shape: the read's size limit must admit the entry."""
    c = C.DecoderCache(tmp_path)
    k = c.key(x=1)
    for shape in ((1, 1), (4096, 3)):
        D = np.random.default_rng(0).standard_normal(shape)
        c.put(k, D)
        np.testing.assert_array_equal(c.get(k, shape=shape), D)


def test_corrupt_file_is_a_miss(tmp_path):
    c = C.DecoderCache(tmp_path)
    k = c.key(x=1)
    c.put(k, np.ones(1000))
    p = c.path(k)
    p.write_bytes(p.read_bytes()[:100])  # truncated
    assert c.get(k) is None and not p.exists()
    p.write_bytes(b"garbage")
    assert c.get(k) is None and not p.exists()
    c.put(k, np.ones(3))
    np.testing.assert_array_equal(c.get(k), np.ones(3))


def test_put_is_atomic(tmp_path, monkeypatch):
    """A reader racing many writers never sees a partial file; a failed write
    leaves nothing behind."""
    c = C.DecoderCache(tmp_path)
    k = c.key(x="race")
    big = np.arange(200_000, dtype=float)
    c.put(k, big)
    stop, bad = threading.Event(), []

    def reader():
        while not stop.is_set():
            v = c.get(k)
            if v is None or v.shape != big.shape:
                bad.append(v)

    th = threading.Thread(target=reader)
    th.start()
    for _ in range(20):
        c.put(k, big)
    stop.set()
    th.join()
    assert not bad

    def boom(*a, **kw):
        raise OSError("disk full")

    k2 = c.key(x="fail")
    monkeypatch.setattr(C.os, "replace", boom)
    assert c.put(k2, big) is None  # an unusable cache is a warning, not a failed compile
    assert [w.code for w in c.warnings] == ["NS305"]
    assert not c.path(k2).exists()
    assert not [f for f in c.path(k2).parent.iterdir() if f.suffix == ".tmp"]


def test_cached_solve_skips_A(tmp_path):
    c = C.DecoderCache(tmp_path)
    p, calls = _parts(), []
    Y = p["eval_points"]
    D1, i1 = C.cached_solve(c, _A_fn(p, calls), Y, reg=0.1, method="cholesky", **p)
    assert len(calls) == 1 and not i1.cached and np.all(np.isfinite(i1.rmse))
    D2, i2 = C.cached_solve(c, _A_fn(p, calls), Y, reg=0.1, method="cholesky", **p)
    assert len(calls) == 1 and i2.cached and np.isnan(i2.rmse).all()
    np.testing.assert_array_equal(D1, D2)
    C.cached_solve(c, _A_fn(p, calls), Y, reg=0.05, method="cholesky", **p)  # reg in key
    C.cached_solve(c, _A_fn(p, calls), Y**3, reg=0.1, method="cholesky", **p)  # Y in key
    assert len(calls) == 3
    D3, _ = C.cached_solve(None, _A_fn(p, calls), Y, **p)  # no cache
    np.testing.assert_allclose(D3, D1)
    assert len(calls) == 4 and len(os.listdir(tmp_path)) >= 1
