"""The NEF benchmark models (a)-(e) of REFERENCE.md section 4, for both peers.

Each model is written twice, side by side: as nspec spec text (``spec_text``)
and as a Nengo network (``nengo_model``), with the same sizes, synapses,
defaults, dt (1 ms) and seed (0). Both peers keep their own defaults for the
things the reference leaves at "Nengo defaults" (LIF tau_rc 0.02 / tau_ref
0.002, max rates U(200, 400), intercepts U(-1, 0.9), scattered encoders and
eval points, 5 ms lowpass connections, regularised least-squares decoders
with reg 0.1, PES pre-synapse 5 ms).

Nengo is imported only inside ``nengo_model``; nspec never imports it.

Inputs: nspec evaluates a function-of-t input ahead of the run, a block of steps at
a time. Nengo gets the same cheap path: each input is sampled once, at every step of
the first ``INPUT_S`` seconds, and presented from that array
(``nengo.processes.PresentInput``, one row a step), so neither peer evaluates its
inputs in Python at every step.
"""

from __future__ import annotations

import numpy as np

DT = 0.001
SEED = 0
MODELS = ("a", "b", "c", "d", "e")

TITLES = {
    "a": "(a) 1-D channel, 100 -> 100 LIF",
    "b": "(b) 1-D channel, 1000 -> 1000 LIF",
    "c": "(c) 1000 LIF, 13-D input, PES to 6-D output",
    "d": "(d) rover control: 4096 (2-D) + 4096 (3-D)",
    "e": "(e) chain of 50 x 1000 LIF, 1-D",
}

# (c): input and error frequencies
C_F = np.linspace(0.3, 2.0, 13)
C_G = np.linspace(0.5, 1.5, 6)
E_LENGTH = 50
INPUT_S = 60.0  # seconds of input each Nengo input array holds (it repeats after that)


def _num(v: float) -> str:
    return repr(float(v))


def _header(name: str) -> list[str]:
    return ["nspec: 1", f"name: {name}", f"dt: {DT}", f"seed: {SEED}"]


# --------------------------------------------------------------------------- nspec

def spec_text(model: str) -> str:
    """The nspec YAML text of benchmark model ``model`` ('a'..'e')."""
    if model in ("a", "b"):
        n = 100 if model == "a" else 1000
        lines = _header(f"bench_{model}") + [
            "inputs:",
            '  u: {function: "sin(2 * pi * t)"}',
            "ensembles:",
            f"  a: {{n_neurons: {n}, dimensions: 1}}",
            f"  b: {{n_neurons: {n}, dimensions: 1}}",
            "connections:",
            "  - {from: u, to: a, synapse: 0.005}",
            "  - {from: a, to: b, synapse: 0.005}",
            "probes:",
            "  a: {of: a, synapse: 0.01}",
            "  b: {of: b, synapse: 0.01}",
        ]
    elif model == "c":
        u = ", ".join(f"0.25 * sin(2 * pi * {_num(f)} * t)" for f in C_F)
        err = ", ".join(f"0.5 * sin(2 * pi * {_num(g)} * t)" for g in C_G)
        lines = _header("bench_c") + [
            "inputs:",
            f'  u: {{function: "[{u}]"}}',
            f'  err: {{function: "[{err}]"}}',
            "ensembles:",
            "  ens: {n_neurons: 1000, dimensions: 13}",
            "outputs:",
            "  out: {dimensions: 6}",
            "connections:",
            "  - {from: u, to: ens, synapse: 0.005}",
            "  - from: ens",
            "    to: out",
            '    function: "[0, 0, 0, 0, 0, 0]"',
            "    synapse: 0.005",
            "    learning: {rule: pes, learning_rate: 1e-4, error: err, pre_synapse: 0.005}",
            "probes:",
            "  out: {of: out, synapse: 0.01}",
        ]
    elif model == "d":
        r = "(0.6 + 0.2 * sin(2 * pi * 0.3 * t))"
        s = f"[{r} * cos(2 * pi * 0.5 * t), {r} * sin(2 * pi * 0.5 * t), 0.3 * sin(2 * pi * 0.2 * t)]"
        lines = _header("bench_d") + [
            "inputs:",
            f'  s: {{function: "{s}"}}',
            "ensembles:",
            "  planar: {n_neurons: 4096, dimensions: 2}",
            "  heading: {n_neurons: 4096, dimensions: 3}",
            "outputs:",
            "  speed: {dimensions: 1}",
            "  steer: {dimensions: 1}",
            "connections:",
            '  - {from: "s[0:2]", to: planar, synapse: 0.005}',
            "  - {from: s, to: heading, synapse: 0.005}",
            '  - {from: planar, to: speed, function: "minimum(norm(x), 1)", synapse: 0.005}',
            '  - {from: heading, to: steer, function: "arctan2(-x[0], x[1]) - x[2]", synapse: 0.005}',
            "probes:",
            "  speed: {of: speed, synapse: 0.01}",
            "  steer: {of: steer, synapse: 0.01}",
        ]
    elif model == "e":
        lines = _header("bench_e") + [
            "inputs:",
            '  u: {function: "sin(2 * pi * t)"}',
            "ensembles:",
        ]
        lines += [f"  e{i}: {{n_neurons: 1000, dimensions: 1}}" for i in range(E_LENGTH)]
        lines += ["connections:", "  - {from: u, to: e0, synapse: 0.005}"]
        lines += [f"  - {{from: e{i}, to: e{i + 1}, synapse: 0.005}}" for i in range(E_LENGTH - 1)]
        lines += ["probes:", f"  last: {{of: e{E_LENGTH - 1}, synapse: 0.01}}"]
    else:
        raise ValueError(f"unknown model {model!r}; valid: {', '.join(MODELS)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- Nengo

def _present(fn, seconds: float = INPUT_S):
    """A Nengo node presenting fn(t) at t = dt, 2 dt, ... from a precomputed array, one row a step.

    ``fn`` maps a column of times (steps, 1) to the input's rows (steps, size)."""
    import nengo

    t = DT * np.arange(1, int(round(seconds / DT)) + 1)
    values = np.asarray(fn(t[:, None]), dtype=float)
    return nengo.Node(nengo.processes.PresentInput(values, presentation_time=DT))


def nengo_model(model: str, n_neurons: int | None = None, input_s: float = INPUT_S):
    """(network, {probe name: nengo.Probe}) for benchmark model ``model``, built with Nengo.

    ``n_neurons`` replaces every ensemble's size (for a small warm-up copy of a model);
    ``input_s``: seconds of precomputed input (see the module doc)."""
    import nengo

    def size(n):
        return n if n_neurons is None else n_neurons

    net = nengo.Network(seed=SEED)
    probes = {}
    with net:
        if model in ("a", "b"):
            n = size(100 if model == "a" else 1000)
            u = _present(lambda t: np.sin(2 * np.pi * t), input_s)
            a = nengo.Ensemble(n, 1)
            b = nengo.Ensemble(n, 1)
            nengo.Connection(u, a, synapse=0.005)
            nengo.Connection(a, b, synapse=0.005)
            probes["a"] = nengo.Probe(a, synapse=0.01)
            probes["b"] = nengo.Probe(b, synapse=0.01)
        elif model == "c":
            u = _present(lambda t: 0.25 * np.sin(2 * np.pi * C_F * t), input_s)
            err = _present(lambda t: 0.5 * np.sin(2 * np.pi * C_G * t), input_s)
            ens = nengo.Ensemble(size(1000), 13)
            out = nengo.Node(size_in=6)
            nengo.Connection(u, ens, synapse=0.005)
            conn = nengo.Connection(ens, out, function=lambda x: np.zeros(6), synapse=0.005,
                                    learning_rule_type=nengo.PES(learning_rate=1e-4, pre_synapse=0.005))
            # nspec's PES reads its error signal directly (no filter): the same here
            nengo.Connection(err, conn.learning_rule, synapse=None)
            probes["out"] = nengo.Probe(out, synapse=0.01)
        elif model == "d":
            def state(t):
                r = 0.6 + 0.2 * np.sin(2 * np.pi * 0.3 * t)
                th = 2 * np.pi * 0.5 * t
                return np.hstack([r * np.cos(th), r * np.sin(th), 0.3 * np.sin(2 * np.pi * 0.2 * t)])

            s = _present(state, input_s)
            planar = nengo.Ensemble(size(4096), 2)
            heading = nengo.Ensemble(size(4096), 3)
            speed = nengo.Node(size_in=1)
            steer = nengo.Node(size_in=1)
            nengo.Connection(s[:2], planar, synapse=0.005)
            nengo.Connection(s, heading, synapse=0.005)
            nengo.Connection(planar, speed, synapse=0.005,
                             function=lambda x: min(np.linalg.norm(x), 1.0))
            nengo.Connection(heading, steer, synapse=0.005,
                             function=lambda x: np.arctan2(-x[0], x[1]) - x[2])
            probes["speed"] = nengo.Probe(speed, synapse=0.01)
            probes["steer"] = nengo.Probe(steer, synapse=0.01)
        elif model == "e":
            u = _present(lambda t: np.sin(2 * np.pi * t), input_s)
            chain = [nengo.Ensemble(size(1000), 1) for _ in range(E_LENGTH)]
            nengo.Connection(u, chain[0], synapse=0.005)
            for pre, post in zip(chain[:-1], chain[1:]):
                nengo.Connection(pre, post, synapse=0.005)
            probes["last"] = nengo.Probe(chain[-1], synapse=0.01)
        else:
            raise ValueError(f"unknown model {model!r}; valid: {', '.join(MODELS)}")
    return net, probes


# --------------------------------------------------------------------------- accuracy

def lowpass(x: np.ndarray, tau: float, dt: float = DT) -> np.ndarray:
    """Zero-order-hold lowpass, y <- a y + (1 - a) x with a = exp(-dt / tau), starting at 0."""
    a = np.exp(-dt / tau)
    y = np.zeros_like(x, dtype=np.float64)
    acc = 0.0
    for i, v in enumerate(x):
        acc = a * acc + (1.0 - a) * v
        y[i] = acc
    return y


def lagged_rmse(t: np.ndarray, y: np.ndarray, ref: np.ndarray, max_lag: int = 30,
                window: tuple[float, float] = (0.1, 5.1)) -> tuple[float, int]:
    """(RMSE, lag in whole steps) of ``y`` against ``ref`` (both at the step times ``t``) over ``window``,
    at the lag in 0..max_lag that minimises it."""
    t = np.asarray(t, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    idx = np.flatnonzero((t >= window[0] - 1e-9) & (t <= window[1] + 1e-9))
    if idx.size == 0 or idx[0] < max_lag:
        raise ValueError("the run is too short for the accuracy window")
    best = (np.inf, 0)
    for lag in range(max_lag + 1):
        e = float(np.sqrt(np.mean((y[idx] - ref[idx - lag]) ** 2)))
        if e < best[0]:
            best = (e, lag)
    return best


def channel_rmse(t: np.ndarray, b: np.ndarray, max_lag: int = 30,
                 window: tuple[float, float] = (0.1, 5.1)) -> tuple[float, int]:
    """RMSE of B's probe against sin(2 pi t) through 5, 5 and 10 ms lowpass filters, best lag.

    ``t`` are the step times (the first is dt) and ``b`` the probe values at them.
    Returns (rmse, lag in whole steps) minimising the RMSE over lags 0..max_lag.
    """
    t = np.asarray(t, dtype=np.float64).ravel()
    ref = lowpass(lowpass(lowpass(np.sin(2 * np.pi * t), 0.005), 0.005), 0.01)
    return lagged_rmse(t, b, ref, max_lag, window)


def speed_rmse(t: np.ndarray, speed: np.ndarray) -> tuple[float, int]:
    """(d): the speed output against min(|s[0:2]|, 1) of the input through the model's filters (5 ms into the
    ensemble, 5 ms out of it, 10 ms on the probe), best lag."""
    t = np.asarray(t, dtype=np.float64).ravel()
    r, th = 0.6 + 0.2 * np.sin(2 * np.pi * 0.3 * t), 2 * np.pi * 0.5 * t
    x = np.hypot(lowpass(r * np.cos(th), 0.005), lowpass(r * np.sin(th), 0.005))
    ref = lowpass(lowpass(np.minimum(x, 1.0), 0.005), 0.01)
    return lagged_rmse(t, speed, ref)


def chain_rmse(t: np.ndarray, last: np.ndarray) -> tuple[float, int]:
    """(e): the last ensemble against sin(2 pi t) through the chain's E_LENGTH 5 ms filters and the 10 ms
    probe, best lag in 0..60 (each ensemble adds its representation's delay)."""
    t = np.asarray(t, dtype=np.float64).ravel()
    ref = np.sin(2 * np.pi * t)
    for _ in range(E_LENGTH):
        ref = lowpass(ref, 0.005)
    return lagged_rmse(t, last, lowpass(ref, 0.01), max_lag=60)
