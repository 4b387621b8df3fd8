"""The lint rules. Each is registered with its code, name and one-line summary."""

from __future__ import annotations

import dataclasses
from typing import Iterator

import numpy as np

from .. import expr, ir
from ..diagnostics import Diagnostic, Severity
from ..nef import neurons
from ..passes import nef_build
from ..schema import models as m
from . import Context, rule
from .predict import predicted_rmse


def _warn(op: ir.Op, code: str, message: str, *notes: str) -> Diagnostic:
    return Diagnostic(code, message, op.loc, op.path, tuple(notes), Severity.WARNING)


def _spec_connections(ctx: Context) -> Iterator[tuple[ir.Connection, m.Connection]]:
    """IR connections that stand for a spec connection, with that connection."""
    for c in ctx.graph.of_type(ir.Connection):
        if c.path.startswith("connections[") and ":" not in c.name:
            yield c, ctx.ls.spec.connections[int(c.path[len("connections["):].split("]")[0])]


def _activities(ctx: Context, e: ir.Ensemble) -> np.ndarray:
    pts = ctx.points[e.name].eval_points
    J = neurons.tuning_currents(e.gain, e.bias, e.encoders, pts, 1.0)
    return neurons.rates(e.neuron.kind, J, e.neuron.params(), ctx.graph.dt)


def _range_activity(ctx: Context, e: ir.Ensemble) -> tuple[np.ndarray, np.ndarray]:
    """(fires somewhere, fires everywhere) per neuron over the ensemble's declared input range.

    With explicit eval points the range is those points. Otherwise it is the
    ball (or sphere) of the radius, shrunk to the norm its inputs can reach
    where that is derivable from upstream (W106's bounds): e.x then runs over
    [-reach, reach] for every neuron.
    """
    explicit = e.eval_points_dist is not None and e.eval_points_dist.kind in ("choice", "array", "constant")
    if explicit:
        A = _activities(ctx, e)
        return np.any(A > 0, axis=0), np.all(A > 0, axis=0)
    size = None if e.projection is not None else _reach(ctx, e)
    reach = 1.0 if size is None else min(1.0, size / e.radius)
    rate = lambda J: neurons.rates(e.neuron.kind, J, e.neuron.params(), ctx.graph.dt)  # noqa: E731
    return rate(e.gain * reach + e.bias) > 0, rate(e.bias - e.gain * reach) > 0


@rule("W101", "decoding-error",
      "the predicted RMSE of a decoded function (solve residual plus spike noise after the synapse) is too large")
def decoding_error(ctx: Context):
    ens = {e.name: e for e in ctx.graph.of_type(ir.Ensemble)}
    params = dict(ctx.graph.params)
    for c, spec_conn in _spec_connections(ctx):
        if not c.from_ensemble or c.learned or c.pre_neurons or isinstance(c.synapse, ir.Synapse):  # noise: lowpass only
            continue
        e = ens[c.pre]
        D = nef_build.solve(c, e, ctx.points[e.name], ctx.graph.dt, params, ctx.cache)
        Y = nef_build.targets(c, ctx.points[e.name].inputs, params)
        static, noise = predicted_rmse(_activities(ctx, e), D.T, Y, e.neuron.spiking, c.synapse)
        limit = (spec_conn.lint.max_rmse if spec_conn.lint and spec_conn.lint.max_rmse else ctx.settings.max_rmse)
        total = float(np.hypot(static, noise))
        if total > limit:
            yield _warn(c, "W101", f"predicted decoding error {total:.3g} (solve {static:.3g}, spike noise "
                        f"{noise:.3g}) is above {limit:g}",
                        "more neurons, a longer synapse or a smoother function lower it; "
                        "set lint: {max_rmse: ...} on the connection to accept it")


@rule("W102", "silent-neurons", "more than 10% of the neurons never fire anywhere in the ensemble's input range")
def silent_neurons(ctx: Context):
    for e in ctx.graph.of_type(ir.Ensemble):
        silent = int(np.sum(~_range_activity(ctx, e)[0]))
        if silent > 0.1 * e.n_neurons:
            yield _warn(e, "W102", f"{silent} of {e.n_neurons} neurons never fire over the input range",
                        "their intercepts lie beyond what the inputs reach; they cost time and decode nothing")


def _affine_fit(ctx: Context, c: ir.Connection) -> tuple[np.ndarray, np.ndarray] | None:
    """(L (mid, d), b (mid,)) with f(x[pre_index]) = L x + b over the pre ensemble's eval points, if the
    decoded function is affine there (to 1e-9 of its scale); None if it is not, is learned or reads neurons."""
    e = ctx.graph.by_name()[c.pre]
    if c.learned or c.pre_neurons:
        return None  # what PES will learn is not known; activities are no function of x alone
    X = ctx.points[e.name].inputs
    if c.function is None:
        L = np.eye(e.dimensions)
        L = L if c.pre_index is None else L[list(c.pre_index)]
        return L, np.zeros(len(L))
    Y = nef_build.targets(c, X, dict(ctx.graph.params))
    X1 = np.hstack([X, np.ones((len(X), 1))])
    coef, *_ = np.linalg.lstsq(X1, Y, rcond=None)
    scale = max(float(np.max(np.abs(Y))), 1e-12)
    return (coef[:-1].T, coef[-1]) if float(np.max(np.abs(X1 @ coef - Y))) <= 1e-9 * scale else None


def _readouts_linear(ctx: Context, e: ir.Ensemble) -> bool:
    """Whether every value decoded from ``e`` (connections out of it; probes read x) is affine in x."""
    return all(_affine_fit(ctx, c) is not None for c in ctx.graph.of_type(ir.Connection)
               if c.from_ensemble and c.pre == e.name)


@rule("W103", "saturated-neurons",
      "many neurons fire everywhere in the input range, so they add no nonlinearity where a nonlinear function is decoded")
def saturated_neurons(ctx: Context):
    for e in ctx.graph.of_type(ir.Ensemble):
        if _readouts_linear(ctx, e):
            continue  # a relay: neurons linear over the range decode x (or any L x + b) as well as any
        always = int(np.sum(_range_activity(ctx, e)[1]))
        if always > 0.1 * e.n_neurons:
            yield _warn(e, "W103", f"{always} of {e.n_neurons} neurons fire everywhere over the input range",
                        "intercepts below what the inputs reach make neurons linear; the nonlinear functions "
                        "decoded from this ensemble decode worse")


@rule("W104", "low-rates", "spiking neurons whose peak rate is below the useful band (they barely spike)")
def low_rates(ctx: Context):
    for e in ctx.graph.of_type(ir.Ensemble):
        if not e.neuron.spiking:
            continue
        peak = neurons.rates(e.neuron.kind, e.gain + e.bias, e.neuron.params(), ctx.graph.dt)
        low = int(np.sum(peak < ctx.settings.min_rate))
        if low:
            yield _warn(e, "W104", f"{low} of {e.n_neurons} neurons peak below {ctx.settings.min_rate:g} Hz",
                        "below about 50 Hz spiking neurons barely fire within a synapse's time constant")


@rule("W105", "loihi-quantisation", "Loihi's rates snap to 1/(k dt): the chosen max rates are far from what the chip gives")
def loihi_quantisation(ctx: Context):
    for e in ctx.graph.of_type(ir.Ensemble):
        unsnapped = e.neuron.definition.unsnapped  # the curve a kind that snaps its rates snaps from
        if unsnapped is None:
            continue
        J = e.gain + e.bias
        chip = neurons.rates(e.neuron.kind, J, e.neuron.params(), ctx.graph.dt)
        ideal = unsnapped(np.asarray(J, float), e.neuron.params(), ctx.graph.dt)
        err = float(np.mean(np.abs(chip - ideal) / np.maximum(ideal, 1e-9)))
        if err > ctx.settings.max_quantisation:
            yield _warn(e, "W105", f"on Loihi these neurons' peak rates are off by {err:.1%} on average "
                        f"({np.mean(ideal):.0f} Hz asked, {np.mean(chip):.0f} Hz given)",
                        "rates snap to 1000/k Hz at dt = 1 ms: lower rates (100-120 Hz) snap less, or use a smaller dt")


HORIZON = np.linspace(0.0, 10.0, 10001)  # times at which functions of t are sampled (1 ms apart)


def chip_rates(e: ir.Ensemble, chip: str, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(max rates the ensemble asks for, the rates the chip kind gives at x = radius), per neuron: the same
    max rates and intercepts, solved and evaluated with the chip kind's rate curve."""
    p = e.neuron.params()
    asked, c = neurons.max_rates_intercepts(e.neuron.kind, e.gain, e.bias, p, dt)
    return asked, neurons.rates(chip, np.sum(neurons.gain_bias(chip, asked, c, p, dt), axis=0), p, dt)


@rule("W112", "loihi-rate-snap",
      "lif or spiking_relu neurons compiled for loihi run as the chip's, whose rates snap to 1/(k dt)")
def loihi_rate_snap(ctx: Context):
    """Each neuron keeps its max rate m and intercept c, but the chip gives 1/(dt ceil(1/(m dt))) at x = radius
    (the loihi rate curves of nef.neurons): at dt = 1 ms, 200-400 Hz land on 333, 250 and 200 Hz only."""
    if not ctx.for_target("loihi"):
        return
    dt = ctx.graph.dt
    for e in ctx.graph.of_type(ir.Ensemble):
        chip = e.neuron.definition.hardware.get("loihi")  # the chip kind it runs as
        if chip is None:
            continue
        asked, given = chip_rates(e, chip, dt)
        err = float(np.mean(np.abs(given - asked) / asked))
        if err <= ctx.settings.max_quantisation:
            continue
        levels = sorted({float(r) for r in np.round(given)}, reverse=True)
        shown = ", ".join(f"{r:.0f}" for r in levels[:6]) + (f" and {len(levels) - 6} more" if len(levels) > 6 else "")
        yield _warn(e, "W112", f"on loihi these {e.neuron.kind} neurons run as {chip}: max_rates "
                    f"{asked.min():.0f}-{asked.max():.0f} Hz give only {shown} Hz (off by {err:.1%} on average)",
                    f"rates snap to 1/(k dt) = {1 / dt:.0f}/k Hz; use neuron: {chip} with max_rates: "
                    f"{{uniform: [100, 120]}}, which snap less, or a smaller dt")


def _source_series(ctx: Context, name: str) -> np.ndarray | None:
    """The value of a source over HORIZON, (len(HORIZON), size), where it is a constant or a function of t."""
    spec = ctx.ls.spec
    inp = spec.inputs.get(name)
    if isinstance(inp, m.ConstantInput):
        v = np.atleast_1d(np.asarray(inp.value, dtype=float))
        return np.broadcast_to(v, (len(HORIZON), len(v)))
    if isinstance(inp, m.FunctionInput):
        vals = expr.parse(inp.function, {"t"} | set(spec.params))({"t": HORIZON[:, None], **spec.params})
        return np.broadcast_to(vals, (len(HORIZON), np.shape(vals)[-1]))
    return None


def _source_bound(ctx: Context, name: str) -> np.ndarray | None:
    """Largest |value| of each element of a source, where derivable; None where it is not."""
    series = _source_series(ctx, name)
    return None if series is None else np.max(np.abs(series), axis=0)


def _placed(c: ir.Connection, vals: np.ndarray, size: int) -> np.ndarray:
    """``vals`` (..., mid) through the connection's transform, placed at its post_index in a vector of ``size``."""
    T = np.asarray(c.transform, dtype=float) if c.transform is not None else np.eye(vals.shape[-1])
    out = np.zeros(vals.shape[:-1] + (size,))
    out[..., list(c.post_index) if c.post_index is not None else slice(None)] = vals @ T.T
    return out


def _self_loop(ctx: Context, e: ir.Ensemble, conns: list[ir.Connection]) -> tuple[np.ndarray, float] | None:
    """(R, tau) when the connections from ``e`` back into itself together decode R x (linear, no offset)
    through one lowpass tau; None when there are none, or they are not of that form."""
    loop = [c for c in conns if c.pre == e.name]
    if (not loop or len({c.synapse for c in loop}) != 1 or loop[0].synapse is None
            or isinstance(loop[0].synapse, ir.Synapse) or loop[0].synapse <= 0):
        return None
    R = np.zeros((e.dimensions, e.dimensions))
    for c in loop:
        fit = _affine_fit(ctx, c)
        if fit is None or np.any(np.abs(fit[1]) > 1e-9):
            return None
        R += _placed(c, fit[0].T, e.dimensions).T  # rows of fit[0].T are x's unit vectors
    return R, float(loop[0].synapse)


def _lowpass(u: np.ndarray, tau: float | None, h: float) -> np.ndarray:
    """u (steps, d) through a unit-gain lowpass tau, sampled every h (exact for inputs held over a step)."""
    if tau is None or tau <= 0:
        return u
    from scipy.signal import lfilter

    a = np.exp(-h / tau)
    return lfilter([0.0, 1.0 - a], [1.0, -a], u, axis=0)


def _loop_bound(R: np.ndarray, tau: float, feed: np.ndarray | None, series: np.ndarray | None
                ) -> tuple[np.ndarray | None, float]:
    """(bound on |x| elementwise, bound on the norm of x) of an ensemble with a linear recurrent loop; see
    :func:`_bounds`. inf: unstable; (None, inf): not derivable."""
    from scipy.linalg import expm

    d = len(R)
    growth = float(np.max(np.linalg.eigvals(R - np.eye(d)).real))
    if growth > 1e-9:
        return np.full(d, np.inf), np.inf
    if feed is None:
        return None, np.inf
    if series is not None:  # the feed over the horizon is known: run the ideal loop on it
        h = float(HORIZON[1] - HORIZON[0])
        big = np.zeros((2 * d, 2 * d))
        big[:d, :d], big[:d, d:] = (R - np.eye(d)) / tau, R / tau
        E = expm(big * h)
        Phi, Gam = E[:d, :d], E[:d, d:]
        xr, peak, norm = np.zeros(d), np.zeros(d), 0.0
        for u in series:
            x = xr + u
            np.maximum(peak, np.abs(x), out=peak)
            norm = max(norm, float(x @ x))
            xr = Phi @ xr + Gam @ u
        return peak, float(np.sqrt(norm))  # a rotation's elements peak at different times: the norm is less
    if growth < -1e-9:  # stable: the fixed point x* = (I - R)^-1 u of the largest feed
        box = np.abs(np.linalg.inv(np.eye(d) - R)) @ feed
        return box, float(np.linalg.norm(box))
    return None, np.inf  # marginal (an integrator or oscillator) with a feed only bounded: not derivable


def _bounds(ctx: Context) -> dict[str, np.ndarray | None]:
    """Elementwise bound on |value| of every ensemble's input, propagated from derivable sources.

    Feed-forward, a connection adds |T| times the bound of what it carries (a source's
    range, or a decoded function over the part of the upstream range the inputs reach).

    An ensemble whose connections back into itself decode R x through a lowpass tau is a
    linear loop (the NEF dynamics mapping): with u the sum of the other inputs, each
    through its own synapse, x = x_r + u and

        tau dx_r/dt = (R - I) x_r + R u,

    the continuous form of x = h_tau * (R x) + u. Its eigenvalues are those of R - I
    (over tau). Where one has a positive real part the loop is unstable: any input,
    or spike noise, grows as exp(Re(lambda) t / tau) until the neurons saturate, so
    the bound is inf. Otherwise, where the feed u is known over time (constants and
    functions of t, through linear transforms and their synapses), the loop is run
    on it over the 10 s horizon, exactly discretised (x_r(k+1) = Phi x_r(k) + Gam u(k)
    with [[Phi, Gam], [0, I]] = expm([[R - I, R], [0, 0]] h / tau), h = 1 ms), and the
    bound is the largest |x| reached. For an oscillator (R = [[1, w tau], [-w tau, 1]],
    eigenvalues of R - I at +-i w tau, so Phi is a rotation: on the unit circle) the
    norm stays at the amplitude the input drove it to; an integrator (R = I) holds
    the integral of its input. Where the feed is only bounded, a stable loop
    (all Re(lambda) < 0) is bounded by its fixed point x* = (I - R)^-1 u at the
    worst constant u, |(I - R)^-1| |u| (exact for a 1-D loop, whose impulse response
    is positive); a marginal one (an integrator, an oscillator) is not derivable.
    Cycles through other ensembles stay at what the iteration below reaches.

    ``ctx.memo["norms"]`` holds, where the loop was run, the largest norm of x, which is
    less than the norm of the elementwise bound when the elements peak at different
    times (an oscillator's by a factor sqrt(2)); :func:`_reach` uses the smaller.
    """
    if "bounds" in ctx.memo:
        return ctx.memo["bounds"]
    ens = {e.name: e for e in ctx.graph.of_type(ir.Ensemble)}
    params = dict(ctx.graph.params)
    incoming: dict[str, list] = {}
    for c, _ in _spec_connections(ctx):
        if c.post in ens and (c.weights is None or c.post_neurons):
            incoming.setdefault(c.post, []).append(c)
    loops = {name: _self_loop(ctx, ens[name], incoming.get(name, [])) for name in ens}
    bounds: dict[str, np.ndarray | None] = {}
    series: dict[str, np.ndarray | None] = {}
    norms: dict[str, float] = {}
    run: dict[str, tuple] = {}  # loops whose feed is known over time: their bounds, from one run

    def decoded(c: ir.Connection) -> np.ndarray:
        e = ens[c.pre]
        pts = ctx.points[e.name].inputs
        box = bounds.get(e.name)
        if box is not None:  # only the part of the range the inputs can reach
            inside = np.all(np.abs(pts) <= box + 1e-12, axis=1)
            pts = pts[inside] if inside.any() else pts
        return np.abs(nef_build.targets(c, pts, params)).max(axis=0)

    def feed_series(name: str) -> np.ndarray | None:
        """The sum of the inputs into ``name`` outside its loop, over HORIZON, each through its synapse."""
        total = np.zeros((len(HORIZON), ens[name].dimensions))
        for c in incoming.get(name, []):
            if c.pre == name:
                continue
            vals = None if c.from_ensemble or c.function is not None or c.post_neurons else _source_series(ctx, c.pre)
            if vals is None or isinstance(c.synapse, ir.Synapse):  # series through a lowpass only
                return None
            vals = vals if c.pre_index is None else vals[:, list(c.pre_index)]
            total += _lowpass(_placed(c, vals, ens[name].dimensions), c.synapse, HORIZON[1] - HORIZON[0])
        return total

    for _ in range(len(ens) + 1):  # longest chain; cycles through other ensembles as the iteration leaves them
        for name in ens:
            total = np.zeros(ens[name].dimensions)
            for c in incoming.get(name, []):
                if loops[name] is not None and c.pre == name:
                    continue  # bounded below, as a loop
                if c.learned or c.pre_neurons or c.post_neurons:  # PES, activities, currents: not derived
                    total = None
                    break
                if c.from_ensemble:
                    vals = decoded(c)
                else:
                    vals = _source_bound(ctx, c.pre) if c.function is None else None
                    if vals is None:
                        total = None
                        break
                    vals = vals if c.pre_index is None else vals[list(c.pre_index)]
                total += _placed_abs(c, vals, len(total))
            if loops[name] is not None:  # an unstable loop is reported whatever feeds it
                if name not in series:
                    series[name] = feed_series(name)
                    if series[name] is not None:  # the run does not change from one iteration to the next
                        run[name] = _loop_bound(*loops[name], total, series[name])
                total, norms[name] = run[name] if name in run else _loop_bound(*loops[name], total, None)
            bounds[name] = total
    ctx.memo.update(bounds=bounds, loops=loops, norms=norms)
    return bounds


def _reach(ctx: Context, e: ir.Ensemble) -> float | None:
    """Largest norm the values reaching ``e`` can have, where derivable (inf: an unstable loop)."""
    box = _bounds(ctx).get(e.name)
    if box is None:
        return None
    return min(float(np.linalg.norm(box)), ctx.memo["norms"].get(e.name, np.inf))


def _placed_abs(c: ir.Connection, vals: np.ndarray, size: int) -> np.ndarray:
    """Bound on |T v| placed at the post_index, for |v| <= vals elementwise: |T| vals."""
    T = np.abs(np.asarray(c.transform, dtype=float)) if c.transform is not None else np.eye(len(vals))
    out = np.zeros(size)
    out[list(c.post_index) if c.post_index is not None else slice(None)] = T @ vals
    return out


@rule("W106", "radius", "the values reaching an ensemble can exceed its radius (where derivable from upstream)")
def radius(ctx: Context):
    for e in ctx.graph.of_type(ir.Ensemble):
        size = _reach(ctx, e)
        if size is None or e.projection is not None:
            continue
        if not np.isfinite(size) and ctx.memo["loops"].get(e.name) is None:  # upstream values overflow
            yield _warn(e, "W106", f"inputs can reach norms beyond float64's range, past the radius {e.radius:g}",
                        "some transform, radius or input upstream is too large: scale it down")
        elif not np.isfinite(size):
            R, tau = ctx.memo["loops"][e.name]
            lam = np.linalg.eigvals(R - np.eye(len(R)))
            worst = lam[np.argmax(lam.real)]
            yield _warn(e, "W106", f"its recurrent loop is unstable: the value grows as exp({worst.real:.3g} t / "
                        f"{tau:g} s) until the neurons saturate far beyond the radius {e.radius:g}",
                        "the recurrent transform has an eigenvalue with real part above 1 "
                        f"({1 + worst.real:.3g}); an integrator uses 1, a leaky one less")
        elif size > 1.05 * e.radius:
            yield _warn(e, "W106", f"inputs can reach a norm of {size:.3g}, beyond the radius {e.radius:g}",
                        "values past the radius decode poorly: raise the radius or scale the inputs down")


@rule("W108", "dead-end", "inputs nothing uses, nodes or ensembles nothing reads, outputs nothing writes")
def dead_ends(ctx: Context):
    spec = ctx.ls.spec
    used, written = set(), set()
    for c in spec.connections:
        used.add(m.parse_ref(c.from_)[0])
        written.add(m.parse_ref(c.to)[0])
        if c.learning:
            used.add(m.parse_ref(c.learning.error)[0])
    for stack in spec.layers.values():
        used.add(m.parse_ref(stack.input)[0])
    used |= {m.parse_ref(p.of)[0] for p in spec.probes.values()}
    checks = [("inputs", spec.inputs, used, "nothing uses input"), ("nodes", spec.nodes, used, "nothing reads node"),
              ("ensembles", spec.ensembles, used, "nothing reads ensemble"),
              ("outputs", spec.outputs, written, "nothing writes output")]
    for section, objs, seen, what in checks:
        for name in objs:
            if name not in seen:
                yield ctx.warn("W108", f"{what} '{name}'", (section, name))


@rule("W109", "zero-learning-rate", "a learning rule whose learning rate is zero learns nothing")
def zero_learning_rate(ctx: Context):
    for i, c in enumerate(ctx.ls.spec.connections):
        if c.learning is not None and c.learning.learning_rate == 0:
            yield ctx.warn("W109", "learning_rate is 0: this rule never changes anything",
                           ("connections", i, "learning", "learning_rate"))


@rule("W110", "short-synapse", "a synapse shorter than dt filters almost nothing")
def short_synapse(ctx: Context):
    dt = ctx.ls.spec.dt

    def tau(s):
        kind = m.synapse_kind(s)
        return None if kind is None else kind[1].get("tau")  # lowpass and alpha have a tau

    found = [(("connections", i, "synapse"), tau(c.synapse)) for i, c in enumerate(ctx.ls.spec.connections)]
    found += [(("probes", n, "synapse"), tau(p.synapse)) for n, p in ctx.ls.spec.probes.items()]
    for path, t in found:
        if t is not None and t < dt:
            yield ctx.warn("W110", f"synapse {t:g} s is shorter than dt = {dt:g} s", path,
                           "it passes almost all spike noise: use null for no filter, or a tau of several dt")


@rule("W111", "unfiltered-spikes", "spikes reach an ensemble with no synapse: raw spike noise drives its neurons")
def unfiltered_spikes(ctx: Context):
    spec = ctx.ls.spec
    loihi = ctx.for_target("loihi")
    for i, c in enumerate(spec.connections):
        pre, post = m.parse_ref(c.from_)[0], m.parse_ref(c.to)[0]
        if c.synapse is not None or post not in spec.ensembles:
            continue
        if pre in spec.ensembles and _spiking(ctx, pre):
            why = f"ensemble '{pre}' spikes"
        elif loihi and pre not in spec.ensembles and spec.ensembles[post].input_projection is None:
            # (a projected ensemble's input is projected on the host and filtered on the chip by the target)
            why = "on loihi host values reach the chip as on/off spikes"
        else:
            continue
        yield ctx.warn("W111", f"{why}, and this connection into '{post}' has synapse null", ("connections", i, "synapse"),
                       "unfiltered, every step's spikes drive the neurons directly, so far more of them fire: "
                       "give the connection a synapse of a few ms (e.g. 0.005)")


def _spiking(ctx: Context, name: str) -> bool:
    e = ctx.graph.by_name().get(name)
    return isinstance(e, ir.Ensemble) and e.neuron.spiking


def _loihi(ctx: Context):
    """(the spec compiled for loihi, or None; the NSpecError that stopped it, or None), compiled once."""
    from ..artifact import compile_spec
    from ..diagnostics import NSpecError

    if "loihi" not in ctx.memo:
        try:
            ctx.memo["loihi"] = (compile_spec(ctx.ls, "loihi"), None)
        except NSpecError as e:
            ctx.memo["loihi"] = (None, e)
    return ctx.memo["loihi"]


@rule("W107", "hardware-fit", "the spec names a hardware target whose profile it does not fit (as the allocator sees it)")
def hardware_fit(ctx: Context):
    if not ctx.for_target("loihi"):
        return
    _, e = _loihi(ctx)
    if e is not None:
        for d in e.diagnostics:
            if d.code in ("NS401", "NS402", "NS403", "NS404"):
                yield Diagnostic("W107", f"does not fit target 'loihi': {d.message}", d.loc, d.path,
                                 d.notes + (f"from {d.code}; nspec compile --target loihi reports it as an error",),
                                 Severity.WARNING)


def _chip_cost(ctx: Context) -> dict | None:
    """The cost model's estimate from predicted firing rates, for a spec that compiles for loihi."""
    art, _ = _loihi(ctx) if ctx.for_target("loihi") else (None, None)
    if art is None:
        return None
    if "loihi.cost" not in ctx.memo:
        from ..targets.loihi.board import predicted_cost

        ctx.memo["loihi.cost"] = predicted_cost(art.graph)
    return ctx.memo["loihi.cost"]


def _targets_path(ctx: Context) -> tuple:
    return ("targets", "loihi") if "loihi" in ctx.ls.spec.targets.model_fields_set else ("name",)


@rule("W113", "chip-cost", "what the network is predicted to cost on loihi: energy per step, power, chip time (a note)")
def chip_cost(ctx: Context):
    """From predicted firing rates (each ensemble's neurons over inputs spread in its ball, decode neurons
    and host inputs at their base rates) through the profile's cost table; docs/cost.md."""
    cost = _chip_cost(ctx)
    if cost is None:
        return
    d = ctx.warn("W113", f"predicted on {cost['profile']}: {cost['dynamic_energy_per_step_nJ']:.4g} nJ a step "
                 f"dynamic ({cost['dynamic_power_mW']:.4g} mW at real time; {cost['mean_power_mW']:.4g} mW with "
                 f"static power), chip time {cost['chip_time_per_step_us']:.4g} us a step on {cost['cores']} core(s)"
                 + (f", without the spikes of {'; '.join(cost['not_predicted'])}: their rates depend on the images "
                    "the stack sees" if cost.get("not_predicted") else ""),
                 _targets_path(ctx), "nspec run --target loihi counts the events and writes cost.json")
    yield dataclasses.replace(d, severity=Severity.NOTE)


@rule("W114", "chip-real-time", "on loihi a step is predicted to take longer than dt: the chip cannot keep real time")
def chip_real_time(ctx: Context):
    cost = _chip_cost(ctx)
    if cost is None or cost["real_time"]:
        return
    yield ctx.warn("W114", f"on {cost['profile']} a step is predicted to take {cost['step_time_us']:.4g} us (chip "
                   f"{cost['chip_time_per_step_us']:.4g} us, host I/O {cost['host_io']['time_per_step_us']:.4g} us), "
                   f"longer than dt = {cost['dt'] * 1e6:g} us", _targets_path(ctx),
                   "send fewer values and spikes between host and chip (host I/O takes most of the step), or run "
                   "with a larger dt" if cost["host_io"]["time_per_step_us"] > cost["chip_time_per_step_us"] else
                   "spread the work over more cores (smaller blocks), or run with a larger dt")
from . import layer_rules  # noqa: E402,F401  (W115, the layer stacks' rules)
