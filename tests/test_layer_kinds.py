"""Layer kinds as registered definitions: the registry, the per-target tables, the numpy references, conv1d."""

from __future__ import annotations

import numpy as np
import pytest

import nspec
from nspec import ir
from nspec.diagnostics import NSpecError
from nspec.ir import layers as L
from nspec.ir.core import OP_TYPES, op
from nspec.ir.printer import format_graph
from nspec.kinds.layers import LAYERS, forward, op_kinds
from nspec.lower import kernels_from_file, kernels_to_file, lower
from nspec.nef import neurons
from nspec.targets.cpu import layers as cpu_layers

TARGETS = ("cpu", "torch", "loihi")


def layer_op_types() -> list[str]:
    return sorted(n for n, c in OP_TYPES.items() if issubclass(c, L.LayerOp) and not n.startswith("_"))


def tables():
    import importlib

    return {t: importlib.import_module(f"nspec.targets.{t}").LAYER_KERNELS for t in TARGETS}


# -- the registry and the tables ---------------------------------------------------------------


def test_every_kind_is_registered_with_its_model_and_op():
    assert {"conv1d", "conv2d", "dense", "avg_pool2d", "flatten"} <= set(LAYERS.names())
    for name in LAYERS:
        kind = LAYERS[name]
        assert kind.model.model_fields["type"].annotation.__args__ == (name,)
        assert issubclass(kind.op, L.LayerOp) and OP_TYPES[kind.op.__name__] is kind.op
    assert set(op_kinds()) | {"LayerNeuron"} == set(layer_op_types())


@pytest.mark.parametrize("target", TARGETS)
def test_every_layer_op_has_an_entry_or_a_refusal_on_every_target(target):
    table = tables()[target]
    for name in layer_op_types():
        assert name in table.entries or name in table.refusals, f"{target} has nothing for {name}"


def test_an_op_without_an_entry_is_refused_at_plan_time():
    @op
    class _Unknown(L.LayerOp):
        pass

    try:
        o = _Unknown(name="u", input="a", output="b")
        with pytest.raises(KeyError, match="_Unknown"):
            cpu_layers.plan(o, None, np.float64, 0.001)
        torch_layers = pytest.importorskip("nspec.targets.torch.layers")
        with pytest.raises(KeyError, match="_Unknown"):
            torch_layers.LayerStack([o], 0.001)
    finally:
        OP_TYPES.pop("_Unknown")


# -- conv1d ------------------------------------------------------------------------------------

SPEC = """
nspec: 1
name: seq
dt: 0.001
seed: 2
inputs:
  s: {host: 24}
layers:
  net:
    input: s
    input_shape: [12, 2]
    WEIGHTS
    layout: LAYOUT
    stack:
      - {type: conv1d, filters: 4, kernel: 3, strides: 2, padding: same}
      - {type: conv1d, filters: 3, kernel: 2, bias: false}
      - {type: flatten}
      - {type: dense, units: 2, neuron: null}
outputs:
  y: {dimensions: 2}
connections:
  - {from: net, to: y, synapse: null}
"""


def seq_spec(tmp_path, weights=None, layout="channels_last", stack=None):
    text = SPEC.replace("LAYOUT", layout).replace("WEIGHTS", f"weights: {weights}" if weights else "")
    if stack is not None:
        head, _, tail = text.partition("    stack:\n")
        text = head + "    stack:\n" + stack + "outputs:" + tail.partition("outputs:")[2]
    (tmp_path / "seq.yaml").write_text(text)
    return tmp_path / "seq.yaml"


def direct_conv1d(x, K, b, stride, pad_before, out_len):
    """y[i, o] = b[o] + sum_{p, c} x[i s + p - before, c] K[p, c, o], zero outside x."""
    y = np.zeros((out_len, K.shape[2]))
    for i in range(out_len):
        for p in range(K.shape[0]):
            r = i * stride + p - pad_before
            if 0 <= r < x.shape[0]:
                y[i] += x[r] @ K[p]
    return y + (0.0 if b is None else b)


def weights(rng):
    return {"layer0.kernel": rng.normal(0, 0.7, (3, 2, 4)), "layer0.bias": rng.normal(0, 0.2, 4),
            "layer1.kernel": rng.normal(0, 0.7, (2, 4, 3)),
            "layer3.kernel": rng.normal(0, 0.7, (15, 2)), "layer3.bias": rng.normal(0, 0.2, 2)}


def test_conv1d_shapes_and_ops(tmp_path):
    g = lower(nspec.load(seq_spec(tmp_path)))
    c0, c1 = g.by_name()["net:layer0"], g.by_name()["net:layer1"]
    assert type(c0).__name__ == "Conv1D" and c0.in_shape == (12, 2) and c0.out_shape == (6, 4)
    assert c0.pads == (0, 1) and c0.stride == 2 and c0.kernel.shape == (3, 2, 4)
    assert c1.out_shape == (5, 3) and c1.bias is None
    assert "Conv1D net:layer0" in format_graph(g)


@pytest.mark.parametrize("padding,stride", [("valid", 1), ("valid", 2), ("same", 1), ("same", 3)])
def test_conv1d_reference_matches_a_direct_convolution(padding, stride):
    rng = np.random.default_rng(1)
    kind = LAYERS["conv1d"]
    layer = kind.model(type="conv1d", filters=3, kernel=4, strides=stride, padding=padding)
    shape = (11, 2)
    out = kind.infer(layer, shape)
    K, b, x = rng.normal(size=(4, 2, 3)), rng.normal(size=3), rng.normal(size=shape)
    o = kind.lower(layer, shape, out, K, ir.frozen_array(b), name="c", input="x", output="y")
    want = direct_conv1d(x, K, b, stride, o.pads[0], out[0])
    np.testing.assert_allclose(forward(o, x.ravel()), want.ravel(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("padding,stride", [("valid", 2), ("same", 1)])
def test_conv1d_reference_matches_torch_conv1d(padding, stride):
    torch = pytest.importorskip("torch")
    from nspec.targets.torch.layers import conv1d

    rng = np.random.default_rng(2)
    kind = LAYERS["conv1d"]
    layer = kind.model(type="conv1d", filters=5, kernel=3, strides=stride, padding=padding)
    shape = (9, 3)
    K, b, x = rng.normal(size=(3, 3, 5)), rng.normal(size=5), rng.normal(size=(4,) + shape)
    o = kind.lower(layer, shape, kind.infer(layer, shape), K, ir.frozen_array(b), name="c", input="x", output="y")
    want = np.stack([forward(o, xi.ravel()) for xi in x])
    T = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    # torch's own conv1d on (B, C, L) with the (out, in, k) weight, then back to channels-last
    xt = torch.nn.functional.pad(T(x).permute(0, 2, 1), o.pads)
    direct = torch.nn.functional.conv1d(xt, T(K).permute(2, 1, 0), T(b), stride=stride).permute(0, 2, 1)
    np.testing.assert_allclose(direct.reshape(4, -1).numpy(), want, rtol=0, atol=1e-12)
    got = conv1d(T(x).reshape(4, -1), o, T(K), T(b))
    np.testing.assert_allclose(got.numpy(), want, rtol=0, atol=1e-12)


def reference_stack(g, x):
    """The stack through nspec.kinds.layers.forward, op by op; its relu neurons by their rate curve."""
    for o in (o for o in g.ops if isinstance(o, L.LayerOp)):
        x = neurons.rates(o.neuron.kind, o.scale * x) / o.scale if isinstance(o, L.LayerNeuron) else forward(o, x)
    return x


def test_conv1d_stack_on_cpu_and_torch_matches_the_reference(tmp_path):
    rng = np.random.default_rng(3)
    np.savez(tmp_path / "w.npz", **weights(rng))
    path = seq_spec(tmp_path, "w.npz")
    x = rng.normal(size=24)
    art = nspec.compile(path)
    want = reference_stack(art.graph, x)
    np.testing.assert_allclose(art.simulator().step({"s": x})["y"], want, rtol=0, atol=1e-12)
    pytest.importorskip("torch")
    from nspec.targets.torch.engine import Simulator as TorchSimulator

    got = TorchSimulator(art.graph, batch=2, dtype="float64").step({"s": x})["y"]
    np.testing.assert_allclose(got, np.stack([want, want]), rtol=0, atol=1e-12)


def test_conv1d_channels_first_file_is_pytorchs_layout(tmp_path):
    rng = np.random.default_rng(4)
    w = weights(rng)
    first = {k: (v.transpose(2, 1, 0) if v.ndim == 3 else v.T if v.ndim == 2 else v) for k, v in w.items()}
    # after a flatten a channels_first file sees (C, L): rows of the dense kernel in that order
    first["layer3.kernel"] = w["layer3.kernel"].reshape(5, 3, 2).transpose(1, 0, 2).reshape(15, 2).T
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    np.savez(tmp_path / "a" / "w.npz", **w)
    np.savez(tmp_path / "b" / "w.npz", **first)
    x = rng.normal(size=24)
    a = nspec.compile(seq_spec(tmp_path / "a", "w.npz")).simulator().step({"s": x})["y"]
    ls = nspec.load(seq_spec(tmp_path / "b", "w.npz", layout="channels_first"))
    b = nspec.compile(ls).simulator().step({"s": x})["y"]
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    stack, shapes = ls.spec.layers["net"], ls.facts.layer_shapes["net"]
    back = kernels_to_file(stack, shapes, kernels_from_file(stack, shapes, first))
    for k in first:
        np.testing.assert_array_equal(back[k], first[k])


@pytest.mark.parametrize("stack,bad", [
    ("      - {type: conv1d, filters: 2, kernel: 13}\n", "kernel: 13"),  # longer than the sequence
    ("      - {type: flatten}\n      - {type: conv1d, filters: 2, kernel: 1}\n", "conv1d"),  # not a sequence
    ("      - {type: conv2d, filters: 2, kernel: 1}\n", "conv2d"),  # a sequence is not an image
])
def test_conv1d_shape_errors_are_ns212_at_the_layer(tmp_path, stack, bad):
    path = seq_spec(tmp_path, stack=stack)
    line = next(i for i, text in enumerate(path.read_text().splitlines(), 1) if bad in text)
    with pytest.raises(NSpecError) as e:
        nspec.load(path)
    assert [(d.code, d.loc.line) for d in e.value.diagnostics] == [("NS212", line)]


def test_conv1d_weights_file_of_the_wrong_shape_is_ns212(tmp_path):
    w = weights(np.random.default_rng(5))
    w["layer0.kernel"] = w["layer0.kernel"].transpose(2, 1, 0)  # (out, in, k) in a channels_last stack
    np.savez(tmp_path / "w.npz", **w)
    with pytest.raises(NSpecError) as e:
        nspec.load(seq_spec(tmp_path, "w.npz"))
    assert [d.code for d in e.value.diagnostics] == ["NS212"]


def test_conv1d_trains_and_saves_its_kernel(tmp_path):
    pytest.importorskip("torch")
    from nspec.targets.torch.train import train

    rng = np.random.default_rng(6)
    x = rng.normal(size=(48, 12, 2))
    y = np.stack([x[:, :, 0].mean(axis=1), x[:, :, 1].mean(axis=1)], axis=1)
    np.savez(tmp_path / "data.npz", x=x, y=y)
    r = train(str(seq_spec(tmp_path, "w.npz")), str(tmp_path / "data.npz"), 3, lr=1e-2, batch_size=16,
              plot=None, progress=False, dtype="float64")
    assert r.train_loss[-1] < r.train_loss[0]
    saved = np.load(r.weights)
    assert saved["layer0.kernel"].shape == (3, 2, 4) and saved["layer1.kernel"].shape == (2, 4, 3)
    ls = nspec.load(tmp_path / "seq.yaml")
    art = nspec.compile(ls)
    assert np.isfinite(art.simulator().step({"s": x[0].ravel()})["y"]).all()


# -- the references of the other kinds ----------------------------------------------------------


def test_conv2d_pool_dense_references_match_torch():
    torch = pytest.importorskip("torch")
    F = torch.nn.functional
    rng = np.random.default_rng(7)
    T = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    conv, pool, dense = LAYERS["conv2d"], LAYERS["avg_pool2d"], LAYERS["dense"]
    x = rng.normal(size=(7, 8, 3))
    layer = conv.model(type="conv2d", filters=4, kernel=[3, 2], strides=2, padding="same")
    K, b = rng.normal(size=(3, 2, 3, 4)), rng.normal(size=4)
    o = conv.lower(layer, x.shape, conv.infer(layer, x.shape), K, ir.frozen_array(b), name="c", input="a",
                   output="b")
    top, bottom, left, right = o.pads
    img = F.pad(T(x).permute(2, 0, 1)[None], (left, right, top, bottom))
    want = F.conv2d(img, T(K).permute(3, 2, 0, 1), T(b), stride=o.strides)[0].permute(1, 2, 0)
    np.testing.assert_allclose(forward(o, x.ravel()), want.reshape(-1).numpy(), rtol=0, atol=1e-12)
    layer = pool.model(type="avg_pool2d", pool=2, strides=[1, 2])
    o = pool.lower(layer, x.shape, pool.infer(layer, x.shape), None, None, name="p", input="a", output="b")
    want = F.avg_pool2d(T(x).permute(2, 0, 1)[None], 2, (1, 2))[0].permute(1, 2, 0)
    np.testing.assert_allclose(forward(o, x.ravel()), want.reshape(-1).numpy(), rtol=0, atol=1e-12)
    layer = dense.model(type="dense", units=3)
    W = rng.normal(size=(x.size, 3))
    o = dense.lower(layer, (x.size,), (3,), W, None, name="d", input="a", output="b")
    np.testing.assert_allclose(forward(o, x.ravel()), x.ravel() @ W, rtol=0, atol=1e-12)


def test_the_memory_estimate_reads_the_kinds(tmp_path):
    from nspec.budget import estimate_spec

    est = estimate_spec(nspec.load(seq_spec(tmp_path)))
    held = {what: (nbytes, path) for nbytes, path, what in est.kept}
    # conv1d layer 0: kernel (3, 2, 4) + 4 biases; im2col table 6 outputs x 3 x 2 int64
    assert held["layers.net[0]: 28 weights, 24 units"][1] == ("layers", "net", "stack", 0, "filters")
    assert held["layers.net[0] im2col table"][0] == 6 * 3 * 2 * 8
    assert held["layers.net[3]: 32 weights, 2 units"][1][-1] == "units"
