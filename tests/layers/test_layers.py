"""Layer stacks on the cpu target: shapes and values against a straightforward numpy reference."""

import math

import numpy as np
import pytest

import nspec
from nspec import ir
from nspec.ir import layers as L
from nspec.ir.printer import format_graph
from nspec.lower import kernels_from_file, kernels_to_file, lower
from nspec.nef import neurons

SPEC = """
nspec: 1
name: layers
dt: 0.001
seed: 3
inputs:
  img: {host: [7, 9, 2]}
layers:
  net:
    input: img
    WEIGHTS
    layout: LAYOUT
    neuron: relu
    scale_firing_rates: SCALE
    stack:
      - {type: conv2d, filters: 4, kernel: 3, strides: 2, padding: same}
      - {type: avg_pool2d, pool: 2, strides: 1}
      - {type: conv2d, filters: 3, kernel: [2, 1], bias: false, neuron: NEURON}
      - {type: flatten}
      - {type: dense, units: 5, neuron: lif_rate}
      - {type: dense, units: 3, neuron: null}
outputs:
  y: {dimensions: 3}
connections:
  - {from: net, to: y, synapse: null}
probes:
  y: {of: net}
"""


def spec(tmp_path, weights=None, layout="channels_last", scale=1.0, neuron="relu"):
    text = SPEC.replace("LAYOUT", layout).replace("SCALE", str(scale)).replace("NEURON", neuron)
    text = text.replace("WEIGHTS", f"weights: {weights}" if weights else "")
    (tmp_path / "net.yaml").write_text(text)
    return nspec.load(tmp_path / "net.yaml")


# -- the numpy reference ------------------------------------------------------------------


def pad_same(x, k, s):
    out = -(-x // s)
    total = max((out - 1) * s + k - x, 0)
    return out, total // 2


def ref_conv(x, K, b, strides, same):
    H, W, C = x.shape
    kh, kw, _, F = K.shape
    sh, sw = strides
    if same:
        (oh, top), (ow, left) = pad_same(H, kh, sh), pad_same(W, kw, sw)
    else:
        oh, ow, top, left = (H - kh) // sh + 1, (W - kw) // sw + 1, 0, 0
    y = np.zeros((oh, ow, F))
    for i in range(oh):
        for j in range(ow):
            for p in range(kh):
                for q in range(kw):
                    r, c = i * sh + p - top, j * sw + q - left
                    if 0 <= r < H and 0 <= c < W:
                        y[i, j] += x[r, c] @ K[p, q]
    return y + (b if b is not None else 0)


def ref_pool(x, k, s):
    H, W, C = x.shape
    oh, ow = (H - k) // s + 1, (W - k) // s + 1
    return np.array([[x[i * s:i * s + k, j * s:j * s + k].mean(axis=(0, 1)) for j in range(ow)] for i in range(oh)])


def reference(x, w, scale, neuron):
    def act(u, kind):
        return neurons.rates(kind, scale * u) / scale

    h = act(ref_conv(x, w["layer0.kernel"], w["layer0.bias"], (2, 2), True), "relu")
    h = ref_pool(h, 2, 1)
    h = act(ref_conv(h, w["layer2.kernel"], None, (1, 1), False), neuron)
    h = act(h.reshape(-1) @ w["layer4.kernel"] + w["layer4.bias"], "lif_rate")
    return h @ w["layer5.kernel"] + w["layer5.bias"]


def random_weights(rng):
    return {"layer0.kernel": rng.normal(0, 0.7, (3, 3, 2, 4)), "layer0.bias": rng.normal(0, 0.2, 4),
            "layer2.kernel": rng.normal(0, 0.7, (2, 1, 4, 3)),
            "layer4.kernel": rng.normal(0, 1.5, (24, 5)), "layer4.bias": rng.normal(1.5, 0.5, 5),
            "layer5.kernel": rng.normal(0, 0.01, (5, 3)), "layer5.bias": rng.normal(0, 0.1, 3)}


def one_step(ls, x):
    sim = nspec.compile(ls).simulator()
    return sim.step({"img": x.ravel()})["y"]


# -- tests ----------------------------------------------------------------------------------


def test_shapes_and_ops(tmp_path):
    ls = spec(tmp_path)
    assert ls.facts.layer_shapes["net"] == [(7, 9, 2), (4, 5, 4), (3, 4, 4), (2, 4, 3), (24,), (5,), (3,)]
    g = lower(ls)
    kinds = [type(o).__name__ for o in g.ops if isinstance(o, L.LAYER_OPS)]
    assert kinds == ["Conv2D", "LayerNeuron", "AvgPool2D", "Conv2D", "LayerNeuron", "Reshape",
                     "Dense", "LayerNeuron", "Dense"]  # pools and flatten have no neuron
    conv = g.by_name()["net:layer0"]
    assert conv.pads == (1, 1, 1, 1) and conv.strides == (2, 2) and conv.kernel.shape == (3, 3, 2, 4)
    assert g.by_name()["net:layer2"].bias is None  # bias: false on the layer
    assert "Conv2D net:layer0" in format_graph(g)


@pytest.mark.parametrize("scale,neuron", [(1.0, "relu"), (50.0, "relu"), (1.0, "lif_rate")])
def test_values_match_numpy_reference(tmp_path, scale, neuron):
    rng = np.random.default_rng(0)
    w = random_weights(rng)
    np.savez(tmp_path / "w.npz", **w)
    x = rng.uniform(0, 1, (7, 9, 2))
    got = one_step(spec(tmp_path, "w.npz", scale=scale, neuron=neuron), x)
    want = reference(x, w, scale, neuron)
    assert np.abs(want).max() > 1e-3  # the reference is not trivially zero
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_channels_first_weights_give_the_same_outputs(tmp_path):
    rng = np.random.default_rng(1)
    w = random_weights(rng)
    np.savez(tmp_path / "last.npz", **w)
    # the same network written as PyTorch would: OIHW, (out, in), dense rows after flatten in (C, H, W) order
    first = {k: (v.transpose(3, 2, 0, 1) if v.ndim == 4 else v.T if v.ndim == 2 else v) for k, v in w.items()}
    h, ww, c = 2, 4, 3
    chw_rows = w["layer4.kernel"].reshape(h, ww, c, 5).transpose(2, 0, 1, 3).reshape(-1, 5)
    first["layer4.kernel"] = chw_rows.T
    np.savez(tmp_path / "first.npz", **first)
    x = rng.uniform(0, 1, (7, 9, 2))
    a = one_step(spec(tmp_path, "last.npz"), x)
    b = one_step(spec(tmp_path, "first.npz", layout="channels_first"), x)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    ls = spec(tmp_path, "first.npz", layout="channels_first")
    stack, shapes = ls.spec.layers["net"], ls.facts.layer_shapes["net"]
    back = kernels_to_file(stack, shapes, kernels_from_file(stack, shapes, first))
    for k in first:
        np.testing.assert_array_equal(back[k], first[k])


def test_wrong_weight_shape_is_a_diagnostic_at_the_spec_line(tmp_path):
    w = random_weights(np.random.default_rng(0))
    w["layer4.kernel"] = w["layer4.kernel"][:20]
    np.savez(tmp_path / "bad.npz", **w)
    with pytest.raises(nspec.NSpecError) as e:
        spec(tmp_path, "bad.npz")
    d = [d for d in e.value.diagnostics if d.code == "NS212"]
    assert d and d[0].loc.line == 11  # the stack's weights: line


def test_glorot_init_is_seeded_by_the_stack_name_and_bounded(tmp_path):
    g1, g2 = lower(spec(tmp_path)), lower(spec(tmp_path))
    k1, k2 = g1.by_name()["net:layer4"].kernel, g2.by_name()["net:layer4"].kernel
    np.testing.assert_array_equal(k1, k2)
    limit = math.sqrt(6 / (24 + 5))
    assert np.abs(k1).max() <= limit and np.abs(k1).max() > 0.8 * limit
    assert not np.any(g1.by_name()["net:layer0"].bias)  # zero biases
    other = g1.by_name()["net:layer5"].kernel
    assert other.shape == (5, 3) and not np.allclose(other[:3, :3], k1[:3, :3])


@pytest.mark.parametrize("kind", ["loihi_spiking_relu", "spiking_relu", "lif"])
def test_spiking_layer_rates_follow_the_rate_curve(tmp_path, kind):
    """Over 2 s the spike count of every neuron is within one spike of rate(s x) * T."""
    text = f"""
nspec: 1
name: spk
inputs:
  u: {{value: [0.05, 0.3, 0.9, 1.7, 2.6, -0.4]}}
layers:
  l:
    input: u
    neuron: {kind}
    scale_firing_rates: 100
    stack:
      - {{type: dense, units: 6}}
probes:
  out: {{of: l}}
"""
    (tmp_path / "w.npz").unlink(missing_ok=True)
    np.savez(tmp_path / "w.npz", **{"layer0.kernel": np.eye(6), "layer0.bias": np.zeros(6)})
    (tmp_path / "s.yaml").write_text(text.replace("    neuron:", "    weights: w.npz\n    neuron:"))
    art = nspec.compile(tmp_path / "s.yaml")
    sim = art.simulator()
    T = 2.0
    data = sim.run(T)
    counts = data["out"].sum(axis=0) * 100 * art.graph.dt  # spikes of height 1/dt, scaled down by s
    curve = {"loihi_spiking_relu": "loihi_spiking_relu", "spiking_relu": "relu", "lif": "lif_rate"}[kind]
    expected = neurons.rates(curve, 100 * np.array([0.05, 0.3, 0.9, 1.7, 2.6, -0.4])) * T
    assert np.all(np.abs(counts - expected) <= 1.0 + 1e-9), (counts, expected)
    rates = sim.layer_rates()
    assert set(rates) == {"l:layer0:neuron"}
    assert rates["l:layer0:neuron"] == pytest.approx(expected.mean() / T, abs=1.0)


def test_layer_stack_fed_by_an_ensemble_and_a_slice(tmp_path):
    text = """
nspec: 1
name: fed
inputs:
  u: {value: [0.5, -0.25, 0.1]}
ensembles:
  e: {n_neurons: 200, dimensions: 2, neuron: lif_rate}
layers:
  from_ens: {input: e, stack: [{type: dense, units: 2, neuron: null}]}
  from_slice: {input: "u[0:2]", stack: [{type: dense, units: 2, neuron: null}]}
connections:
  - {from: "u[0:2]", to: e, synapse: null}
probes:
  a: {of: from_ens}
  b: {of: from_slice}
"""
    (tmp_path / "f.yaml").write_text(text)
    art = nspec.compile(tmp_path / "f.yaml")
    ops = art.graph.by_name()
    assert isinstance(ops["from_slice:input"], L.Reshape) and ops["from_slice:input"].index == (0, 1)
    assert isinstance(ops["from_ens:input"], ir.Sink)
    data = art.simulator().run(0.01)
    W = np.asarray(ops["from_slice:layer0"].kernel)
    np.testing.assert_allclose(data["b"][-1], np.array([0.5, -0.25]) @ W, rtol=1e-12)
    np.testing.assert_allclose(data["a"][-1], np.array([0.5, -0.25]) @ np.asarray(ops["from_ens:layer0"].kernel),
                               atol=0.02)  # through the decoded ensemble, same step


def test_layer_ops_survive_the_artifact_round_trip(tmp_path):
    w = random_weights(np.random.default_rng(2))
    np.savez(tmp_path / "w.npz", **w)
    art = nspec.compile(spec(tmp_path, "w.npz", neuron="loihi_spiking_relu", scale=100.0))
    art.save(tmp_path / "art")
    again = nspec.open(tmp_path / "art")
    x = {"img": np.random.default_rng(3).uniform(0, 1, 7 * 9 * 2)}
    np.testing.assert_array_equal(art.simulator().run(0.05, inputs=x)["y"], again.simulator().run(0.05, inputs=x)["y"])
