"""The lint rules. Each is registered with its code, name and one-line summary."""

from __future__ import annotations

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
    box = None if e.projection is not None else _bounds(ctx).get(e.name)
    reach = 1.0 if box is None else min(1.0, float(np.linalg.norm(box)) / e.radius)
    rate = lambda J: neurons.rates(e.neuron.kind, J, e.neuron.params(), ctx.graph.dt)  # noqa: E731
    return rate(e.gain * reach + e.bias) > 0, rate(e.bias - e.gain * reach) > 0


@rule("W101", "decoding-error",
      "the predicted RMSE of a decoded function (solve residual plus spike noise after the synapse) is too large")
def decoding_error(ctx: Context):
    ens = {e.name: e for e in ctx.graph.of_type(ir.Ensemble)}
    params = dict(ctx.graph.params)
    for c, spec_conn in _spec_connections(ctx):
        if not c.from_ensemble or c.learned:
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


def _affine(ctx: Context, c: ir.Connection) -> np.ndarray | None:
    """The matrix L (mid, d) with f(x[pre_index]) = L x + b over the pre ensemble's eval points, if the
    decoded function is affine there (to 1e-9 of its scale); None if it is not, or is learned."""
    e = ctx.graph.by_name()[c.pre]
    if c.learned:
        return None  # what PES will learn is not known
    X = ctx.points[e.name].inputs
    if c.function is None:
        L = np.eye(e.dimensions)
        return L if c.pre_index is None else L[list(c.pre_index)]
    Y = nef_build.targets(c, X, dict(ctx.graph.params))
    X1 = np.hstack([X, np.ones((len(X), 1))])
    coef, *_ = np.linalg.lstsq(X1, Y, rcond=None)
    scale = max(float(np.max(np.abs(Y))), 1e-12)
    return coef[:-1].T if float(np.max(np.abs(X1 @ coef - Y))) <= 1e-9 * scale else None


def _readouts_linear(ctx: Context, e: ir.Ensemble) -> bool:
    """Whether every value decoded from ``e`` (connections out of it; probes read x) is affine in x."""
    return all(_affine(ctx, c) is not None for c in ctx.graph.of_type(ir.Connection)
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
        kind = e.neuron.kind
        if not kind.startswith("loihi"):
            continue
        J = e.gain + e.bias
        chip = neurons.rates(kind, J, e.neuron.params(), ctx.graph.dt)
        if kind == "loihi_lif":
            tau_rc, tau_ref = neurons.loihi_lif_constants(e.neuron.tau_rc, e.neuron.tau_ref, ctx.graph.dt)
            ideal = neurons.rates("lif", J, {"tau_rc": tau_rc, "tau_ref": tau_ref})
        else:
            ideal = neurons.rates("relu", J, {})
        err = float(np.mean(np.abs(chip - ideal) / np.maximum(ideal, 1e-9)))
        if err > ctx.settings.max_quantisation:
            yield _warn(e, "W105", f"on Loihi these neurons' peak rates are off by {err:.1%} on average "
                        f"({np.mean(ideal):.0f} Hz asked, {np.mean(chip):.0f} Hz given)",
                        "rates snap to 1000/k Hz at dt = 1 ms: lower rates (100-120 Hz) snap less, or use a smaller dt")


def _source_bound(ctx: Context, name: str) -> np.ndarray | None:
    """Largest |value| of each element of a source, where derivable; None where it is not."""
    spec = ctx.ls.spec
    if name in spec.inputs:
        inp = spec.inputs[name]
        if isinstance(inp, m.ConstantInput):
            return np.abs(np.atleast_1d(np.asarray(inp.value, dtype=float)))
        if isinstance(inp, m.FunctionInput):
            t = np.linspace(0.0, 10.0, 10001)[:, None]
            vals = expr.parse(inp.function, {"t"} | set(spec.params))({"t": t, **spec.params})
            return np.max(np.abs(vals), axis=0)
    return None


def _bounds(ctx: Context) -> dict[str, np.ndarray | None]:
    """Elementwise bound on |value| of every ensemble's input, propagated from derivable sources."""
    ens = {e.name: e for e in ctx.graph.of_type(ir.Ensemble)}
    params = dict(ctx.graph.params)
    incoming: dict[str, list] = {}
    for c, _ in _spec_connections(ctx):
        if c.post in ens and c.weights is None:
            incoming.setdefault(c.post, []).append(c)
    bounds: dict[str, np.ndarray | None] = {}

    def decoded(c: ir.Connection) -> np.ndarray:
        e = ens[c.pre]
        pts = ctx.points[e.name].inputs
        box = bounds.get(e.name)
        if box is not None:  # only the part of the range the inputs can reach
            inside = np.all(np.abs(pts) <= box + 1e-12, axis=1)
            pts = pts[inside] if inside.any() else pts
        return np.abs(nef_build.targets(c, pts, params)).max(axis=0)

    for _ in range(len(ens) + 1):  # longest chain; cycles through synapses stay unknown
        for name in ens:
            total = np.zeros(ens[name].dimensions)
            for c in incoming.get(name, []):
                if c.learned:  # what PES will learn is not derivable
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
                T = np.abs(np.asarray(c.transform)) if c.transform is not None else np.eye(len(vals))
                idx = list(c.post_index) if c.post_index is not None else slice(None)
                total[idx] += T @ vals
            bounds[name] = total
    return bounds


@rule("W106", "radius", "the values reaching an ensemble can exceed its radius (where derivable from upstream)")
def radius(ctx: Context):
    for e in ctx.graph.of_type(ir.Ensemble):
        box = _bounds(ctx).get(e.name)
        if box is None or e.projection is not None:
            continue
        size = float(np.linalg.norm(box))
        if size > 1.05 * e.radius:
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
        return s.lowpass if isinstance(s, m.Lowpass) else s

    found = [(("connections", i, "synapse"), tau(c.synapse)) for i, c in enumerate(ctx.ls.spec.connections)]
    found += [(("probes", n, "synapse"), tau(p.synapse)) for n, p in ctx.ls.spec.probes.items()]
    for path, t in found:
        if t is not None and t < dt:
            yield ctx.warn("W110", f"synapse {t:g} s is shorter than dt = {dt:g} s", path,
                           "it passes almost all spike noise: use null for no filter, or a tau of several dt")


@rule("W111", "unfiltered-spikes", "spikes reach an ensemble with no synapse: raw spike noise drives its neurons")
def unfiltered_spikes(ctx: Context):
    spec = ctx.ls.spec
    loihi = "loihi" in spec.targets.model_fields_set
    for i, c in enumerate(spec.connections):
        pre, post = m.parse_ref(c.from_)[0], m.parse_ref(c.to)[0]
        if c.synapse is not None or post not in spec.ensembles:
            continue
        if pre in spec.ensembles and _spiking(ctx, pre):
            why = f"ensemble '{pre}' spikes"
        elif loihi and pre not in spec.ensembles:
            why = "on loihi host values reach the chip as on/off spikes"
        else:
            continue
        yield ctx.warn("W111", f"{why}, and this connection into '{post}' has synapse null", ("connections", i, "synapse"),
                       "unfiltered, every step's spikes drive the neurons directly, so far more of them fire: "
                       "give the connection a synapse of a few ms (e.g. 0.005)")


def _spiking(ctx: Context, name: str) -> bool:
    e = ctx.graph.by_name().get(name)
    return isinstance(e, ir.Ensemble) and e.neuron.spiking


@rule("W107", "hardware-fit", "the spec names a hardware target whose profile it does not fit (as the allocator sees it)")
def hardware_fit(ctx: Context):
    from ..artifact import compile_spec
    from ..diagnostics import NSpecError

    if "loihi" not in ctx.ls.spec.targets.model_fields_set:
        return
    try:
        compile_spec(ctx.ls, "loihi")
    except NSpecError as e:
        for d in e.diagnostics:
            if d.code in ("NS401", "NS402", "NS403", "NS404"):
                yield Diagnostic("W107", f"does not fit target 'loihi': {d.message}", d.loc, d.path,
                                 d.notes + (f"from {d.code}; nspec compile --target loihi reports it as an error",),
                                 Severity.WARNING)
