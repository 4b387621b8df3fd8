"""Numbers the cpu target must meet (REFERENCE.md sections 1 and 4)."""

import numpy as np
import pytest

import nspec
from nspec import ir
from nspec.nef import neurons
from nspec.passes import nef_build
from nspec.targets.cpu import kernels as CN

from .helpers import PES, channel, channel_rmse, delayed_rmse, lowpass, pes_error

def kernel_step(kind: str, J, out, v, ref, p, dt) -> None:
    """One kernel step of len(J) neurons (with the spike-list scratch the kernel needs)."""
    CN.step_neurons(CN.NEURON_KERNELS[kind].id, J, out, 0, v, ref, ref[:0], *np.asarray(p, float), dt,
                    np.zeros(len(J) + 1, np.int64), np.zeros(1, np.int64))


def run_channel(n: int, seed: int) -> float:
    return channel_rmse(nspec.compile(nspec.loads(channel(seed, n), path="channel.yaml")).simulator().run(5.2))


@pytest.mark.parametrize("kind", ["lif", "lif_rate", "relu", "spiking_relu"])
def test_tuning_rates_equal_closed_forms(kind):
    rng = np.random.default_rng(0)
    m = rng.uniform(200, 400, 500)
    c = rng.uniform(-1, 0.9, 500)
    params = {"tau_rc": 0.02, "tau_ref": 0.002} if "lif" in kind else {}
    gain, bias = neurons.gain_bias(kind, m, c, params)
    assert np.max(np.abs(neurons.rates(kind, gain + bias, params) - m)) < 1e-12 * 400
    assert np.all(neurons.rates(kind, gain * c + bias, params) == 0)
    x = np.linspace(-1, 1, 201)[:, None]
    J = gain * x + bias
    if "lif" in kind:
        closed = np.where(J > 1, 1 / (0.002 + 0.02 * np.log1p(1 / np.where(J > 1, J - 1, 1))), 0)
    else:
        closed = np.maximum(J, 0)
    np.testing.assert_allclose(neurons.rates(kind, J, params), closed, rtol=1e-12, atol=1e-12)


def test_built_ensemble_hits_its_max_rates_and_intercepts():
    e = ir.Ensemble(name="e", n_neurons=40, dimensions=1, seed=3,
                    max_rates=ir.Dist("array", array=np.linspace(150, 350, 40)),
                    intercepts=ir.Dist("array", array=np.linspace(-0.8, 0.8, 40)))
    built, _ = nef_build.build_ensemble(e, 0.001)
    rates = neurons.rates("lif", built.gain + built.bias, {"tau_rc": 0.02, "tau_ref": 0.002})
    np.testing.assert_allclose(rates, np.linspace(150, 350, 40), rtol=1e-12)


@pytest.mark.parametrize("kind", ["lif", "spiking_relu", "loihi_lif", "loihi_spiking_relu"])
def test_spiking_kernels_fire_at_their_rate_curves(kind):
    dt = 0.001
    J = np.linspace(1.5, 12, 8) if "lif" in kind else np.linspace(20, 400, 8)
    n = J.size
    v, ref, out = np.zeros(n), np.zeros(n), np.zeros(n)
    p = CN.constants(kind, {"tau_rc": 0.02, "tau_ref": 0.002} if "lif" in kind else {}, dt)
    total = np.zeros(n)
    steps = 20000
    for _ in range(steps):
        kernel_step(kind, J, out, v, ref, p, dt)
        total += out
    params = {"tau_rc": 0.02, "tau_ref": 0.002} if "lif" in kind else {}
    # spike counts over 20 s are integers: the rate agrees to within one spike
    np.testing.assert_allclose(total / steps, neurons.rates(kind, J, params, dt), atol=1 / (steps * dt) + 1e-9)


def test_lif_kernel_equals_the_documented_update():
    """The kernel keeps the refractory clock as exp((r - dt)/tau_rc); it must step as the clock in seconds.

    Reference (kernels.py docstring, as Nengo writes it): r <- r - dt; d = clip(dt - r, 0, dt);
    v <- v + (J - v)(1 - exp(-d/tau_rc)); on v > 1: spike, r <- tau_ref + dt + tau_rc log1p(-(v - 1)/(J - 1)), v <- 0.
    """
    dt, tau_rc, tau_ref = 0.001, 0.02, 0.0023  # tau_ref not a whole number of steps
    rng = np.random.default_rng(3)
    n = 300
    v0 = rng.uniform(0, 1, n)
    v, ref, out = v0.copy(), np.zeros(n), np.zeros(n)
    vr, r = v0.copy(), np.zeros(n)
    p = CN.constants("lif", {"tau_rc": tau_rc, "tau_ref": tau_ref}, dt)
    spikes = 0
    for step in range(3000):
        J = rng.uniform(0.5, 8.0, n)
        kernel_step("lif", J, out, v, ref, p, dt)
        r = r - dt
        d = np.clip(dt - r, 0, dt)
        vr = vr + (J - vr) * -np.expm1(-d / tau_rc)
        fire = vr > 1
        r[fire] = tau_ref + dt + tau_rc * np.log1p(-(vr[fire] - 1) / (J[fire] - 1))
        vr[fire] = 0
        vr[vr < 0] = 0
        np.testing.assert_array_equal(out > 0, fire, err_msg=f"step {step}")
        np.testing.assert_allclose(v, vr, atol=1e-12)
        spikes += fire.sum()
    assert spikes > 0.05 * n * 3000  # the run exercises spikes, refractory and partial steps


def test_channel_100_neurons_matches_the_peer():
    """Peer: Nengo 4.1.0 on the same model, each against the reference delayed by its own fixed
    delay (nspec: 2 steps, one per synapse; Nengo: 3, as its rate neurons show), no lag search:
    RMSE median 0.0223 over seeds 0-5 (0.0198-0.0248). nspec must be no worse; measured 0.0213."""
    rmse = sorted(run_channel(100, seed) for seed in range(6))
    assert np.median(rmse) <= 0.0223, rmse


def test_channel_1000_neurons_matches_the_peer():
    """Peer: Nengo 4.1.0, measured as above: RMSE median 0.0106 over seeds 0-5 (0.0105-0.0107).
    nspec must be no worse; measured median 0.0105 (0.0103-0.0107)."""
    rmse = sorted(run_channel(1000, seed) for seed in range(6))
    assert np.median(rmse) <= 0.0106, rmse


FUNCTIONS = """
nspec: 1
name: functions
seed: 0
inputs:
  xy: {function: "[0.7 * sin(2 * pi * 0.5 * t), 0.7 * cos(2 * pi * 0.3 * t)]"}
ensembles:
  pair: {n_neurons: 800, dimensions: 2, radius: 1}
  square: {n_neurons: 400, dimensions: 1}
  product: {n_neurons: 400, dimensions: 1}
  angle: {n_neurons: 400, dimensions: 1, radius: 3.2}
connections:
  - {from: xy, to: pair}
  - {from: "pair[0]", to: square, function: "x ** 2"}
  - {from: pair, to: product, function: "x[0] * x[1]"}
  - {from: pair, to: angle, function: "arctan2(x[1], x[0])"}
probes:
  square: {of: square, synapse: 0.02}
  product: {of: product, synapse: 0.02}
  angle: {of: angle, synapse: 0.02}
"""


def test_function_decoding():
    """x^2 (RMSE 0.015 measured), x0*x1 (0.016) and arctan2 (0.09 on a radius of 3.2) within stated bounds."""
    data = nspec.compile(nspec.loads(FUNCTIONS, path="f.yaml")).simulator().run(4.0)
    t = data["t"]
    x = np.stack([0.7 * np.sin(2 * np.pi * 0.5 * t), 0.7 * np.cos(2 * np.pi * 0.3 * t)], axis=1)
    xf = lowpass(x, 0.005)  # the input synapse into 'pair'
    mask = t > 0.2
    bounds = {"square": (xf[:, 0] ** 2, 0.03), "product": (xf[:, 0] * xf[:, 1], 0.03),
              "angle": (np.arctan2(xf[:, 1], xf[:, 0]), 0.2)}
    for name, (f, bound) in bounds.items():
        ref = lowpass(lowpass(f, 0.005), 0.02)
        rmse = delayed_rmse(data[name][:, 0], ref, mask, 2)  # xy -> pair -> output: two synapses
        assert rmse <= bound, (name, rmse)


def test_pes_learns_a_linear_map():
    """post should come to equal -stim: the decoded error falls at least 10x within 10 s."""
    data = nspec.compile(nspec.loads(PES, path="pes.yaml")).simulator().run(10.0)
    early, late = pes_error(data)
    assert late * 10 <= early, (early, late)


def _reference_step(kind, J, v, ref, p, dt):
    """The documented update of a spiking kind, in numpy: (activities, spiking indices); v, ref in place."""
    if kind == "spiking_relu":
        x = v + np.where(J > 0, J, 0.0) * dt  # (the kernel's J > 0 test reads a NaN as 0)
        k = np.floor(x)
        v[:] = x - k
        out = k / dt
        return out, np.flatnonzero(k > 0)
    if kind == "loihi_lif":
        keep, steps, floor = p[:3]
        hold = ref > 0
        x = v * keep + J * (1 - keep)
        x = np.where(x < floor, floor, x)  # min_voltage, 0 by default (the chip's v >= 0)
        fire = (x > 1) & ~hold
        out = np.where(fire, 1 / dt, 0.0)
        ref[:] = np.where(hold, ref - 1, np.where(fire, steps, ref))
        v[:] = np.where(hold | fire, 0.0, x)
        return out, np.flatnonzero(fire)
    x = v + J * dt  # loihi_spiking_relu
    x = np.where(x < 0, 0.0, x)
    fire = x >= 1
    v[:] = np.where(fire, 0.0, x)
    return np.where(fire, 1 / dt, 0.0), np.flatnonzero(fire)


@pytest.mark.parametrize("kind", ["spiking_relu", "loihi_lif", "loihi_spiking_relu"])
def test_branch_free_spiking_kernels_equal_their_documented_updates(kind):
    """The kernels compute every neuron's outcome without branching on who spikes and list the spikes
    after; they must give the spikes and spike list of the plain update, NaN and inf included, and its
    states to 1e-12 (numba may contract a multiply-add into one rounding: a step can differ in the last bit)."""
    dt = 0.001
    rng = np.random.default_rng(5)
    n = 500
    p = CN.constants(kind, {"tau_rc": 0.02, "tau_ref": 0.002} if "lif" in kind else {}, dt)
    v, ref, out = np.zeros(n), np.zeros(n), np.zeros(n)
    vr, refr = np.zeros(n), np.zeros(n)
    listed, count = np.zeros(n + 1, np.int64), np.zeros(1, np.int64)
    for _ in range(400):
        J = rng.uniform(-1, 4, n) if kind == "loihi_lif" else rng.uniform(-200, 2500, n)
        J[:4] = [np.nan, np.inf, -np.inf, 0.0]
        count[0] = 0
        CN.step_neurons(CN.NEURON_KERNELS[kind].id, J.copy(), out, 7, v, ref, ref[:0], *np.asarray(p, float), dt,
                        listed, count)
        with np.errstate(invalid="ignore"):  # inf - inf in both
            want, fired = _reference_step(kind, J, vr, refr, p, dt)
        np.testing.assert_array_equal(out, want)
        np.testing.assert_allclose(v, vr, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ref, refr)
        np.testing.assert_array_equal(listed[:count[0]], fired + 7)
        vr[:] = v  # the next step from the kernel's own state
