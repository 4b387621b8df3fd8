"""Budgets: the memory and the steps a spec needs, estimated before anything is allocated.

What this module guarantees:

- :func:`check_spec` looks only at a checked spec's declared sizes and what the
  semantic checks inferred (:class:`nspec.schema.check.Facts`), and does
  arithmetic on them: it allocates nothing that grows with the spec. When the
  estimated peak memory of compiling the spec (and holding the result) is over
  the budget, it returns an NS405 error located at the field that dominates
  the estimate, with the estimate, the budget and the largest parts.
- :func:`check_steps` refuses a run of ``duration`` seconds with more network
  steps (times the robot's ``substeps``) than the step budget: NS406 at ``dt``
  (or ``robot.substeps``); it needs only the spec, so it runs before compiling.
- :func:`check_run` checks the same for a compiled artifact, and its recorded
  probes (and video frames) against the memory budget: NS405 at the largest
  probe.
- :func:`enforce_spec` and :func:`enforce_run` raise those as NSpecError.

The memory budget is ``--max-memory`` (``max_memory=`` in the Python API),
else ``$NSPEC_MAX_MEMORY``, else half the physical memory; the step budget is
``--max-steps``, else ``$NSPEC_MAX_STEPS``, else 10 million. Both accept
sizes such as ``512M``, ``8G`` or ``1e7``.

The estimates follow where the code allocates (see the ``_ensemble`` and
``_layers`` notes) and were calibrated against peak RSS on the shipped specs;
they aim to be within a factor of 2 of the truth, above rather than below.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from typing import Callable

from . import expr
from .diagnostics import Collector, Diagnostic, NSpecError, SourceLoc

BASE_BYTES = 128 * 2**20  # the interpreter with numpy, scipy, numba and pydantic loaded (measured: 118 MiB)
DEFAULT_STEPS = 10_000_000
F8 = 8  # bytes of a float64
TIMED_ROWS = 1024  # steps of a function-of-t input evaluated at once (the cpu engine's TABLE_STEPS)
ARRAY_OVERHEAD = 112  # bytes of a small numpy array object (the closed loop keeps one per value per step)
_UNITS = {"": 1, "b": 1, "k": 2**10, "kb": 2**10, "m": 2**20, "mb": 2**20, "g": 2**30, "gb": 2**30,
          "t": 2**40, "tb": 2**40}


def parse_size(text: str | int | float) -> int:
    """Bytes (or a count) from ``4096``, ``1e7``, ``512M``, ``8G``, ``1.5GB``; raises ValueError."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value, unit = float(text), ""
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*", str(text))
        if not m or m.group(2).lower() not in _UNITS:
            raise ValueError(f"'{text}' is not a size like 4096, 1e7, 512M or 8G")
        value, unit = float(m.group(1)), m.group(2).lower()
    out = value * _UNITS[unit]
    if not math.isfinite(out) or out < 1:
        raise ValueError(f"'{text}' is not a positive size")
    return int(out)


_CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")  # v2, v1


def physical_memory() -> int | None:
    """The memory this process may use: the RAM, or less where a container (cgroup) or an address-space
    limit (RLIMIT_AS) sets less."""
    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        pass
    for f in _CGROUP_LIMITS:
        try:
            with open(f, encoding="ascii") as fh:  # a kernel file of one line, "max" or bytes
                text = fh.read(64).strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < 2**62:  # v1 writes a huge number for "no limit"
            limits.append(int(text))
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY and soft > 0:
            limits.append(soft)
    except (ImportError, ValueError, OSError):
        pass
    return min(limits) if limits else None


def human(n: float) -> str:
    """``n`` bytes in the largest unit that keeps it at least 1, e.g. 3.2 GiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


@dataclass(frozen=True)
class Budget:
    """The most memory (bytes) and steps a command may use."""

    memory: int
    steps: int = DEFAULT_STEPS

    @classmethod
    def default(cls, memory: int | str | None = None, steps: int | str | None = None) -> "Budget":
        """The given values, else $NSPEC_MAX_MEMORY / $NSPEC_MAX_STEPS, else half the RAM and 10 million
        steps. A malformed environment variable is an NSpecError."""
        def pick(given, env: str, fallback: int) -> int:
            if given is not None:
                return parse_size(given)
            if os.environ.get(env):
                try:
                    return parse_size(os.environ[env])
                except ValueError as e:
                    raise NSpecError([Diagnostic("NS117", f"${env}: {e}", path=env)]) from None
            return fallback

        ram = physical_memory() or 8 * 2**30
        return cls(pick(memory, "NSPEC_MAX_MEMORY", ram // 2), pick(steps, "NSPEC_MAX_STEPS", DEFAULT_STEPS))


def resolve(budget: "Budget | None", max_memory: int | str | None = None) -> Budget:
    """The budget to use: an explicit one, else the default with ``max_memory`` if given."""
    if budget is not None:
        return budget if max_memory is None else Budget(parse_size(max_memory), budget.steps)
    return Budget.default(memory=max_memory)


@dataclass
class Estimate:
    """Bytes held for the whole build (``kept``) and the largest transient peak, each with its field."""

    kept: list[tuple[int, tuple, str]] = field(default_factory=list)  # (bytes, spec path, what)
    transient: list[tuple[int, tuple, str]] = field(default_factory=list)

    def hold(self, nbytes: float, path: tuple, what: str) -> None:
        self.kept.append((int(nbytes), path, what))

    def peak(self, nbytes: float, path: tuple, what: str) -> None:
        self.transient.append((int(nbytes), path, what))

    @property
    def total(self) -> int:
        return BASE_BYTES + sum(b for b, _, _ in self.kept) + max((b for b, _, _ in self.transient), default=0)

    def largest(self) -> list[tuple[int, tuple, str]]:
        peak = max(self.transient, key=lambda part: part[0], default=None)
        return sorted(self.kept + ([peak] if peak else []), key=lambda part: part[0], reverse=True)


# --------------------------------------------------------------------------- the spec


def estimate_spec(ls, target: str | None = None) -> Estimate:
    """The memory of compiling ``ls`` (a LoadedSpec) for ``target`` and holding the artifact, part by part
    (for torch, the state of its ``batch`` copies too)."""
    from .schema import models as m

    est = Estimate()
    spec, facts = ls.spec, ls.facts
    params = {p: 1 for p in spec.params}
    for i, conn in enumerate(spec.connections):
        pre, _ = m.parse_ref(conn.from_)
        post, _ = m.parse_ref(conn.to)
        width, cells = _function_cost(conn.function, {"x": _picked(conn.from_, facts.sizes), **params})
        if pre in spec.ensembles:
            _solve(est, spec.ensembles[pre], pre, i, width, cells,
                   spec.ensembles.get(post) if conn.solver.weights else None)
        elif conn.function is not None:
            est.peak(cells * F8, ("connections", i, "function"), f"evaluating connections[{i}].function")
    for name, ens in spec.ensembles.items():
        from .nef.dists import n_eval_points

        n, d = ens.n_neurons, ens.dimensions + (1 if ens.input_projection else 0)
        est.hold(3 * n * (d + 6) * F8, ("ensembles", name, "n_neurons"),
                 f"ensemble {name}: {n} neurons' encoders, gains and state")
        mm = ens.n_eval_points or n_eval_points(d, n)  # drawn for every ensemble, through a few (m, d) copies
        est.peak(3 * mm * d * F8, ("ensembles", name, "n_eval_points" if ens.n_eval_points else "dimensions"),
                 f"ensemble {name}: {mm} eval points in {d} dimensions")
    for name, inp in spec.inputs.items():
        if isinstance(inp, m.FunctionInput):  # tabulated TIMED_ROWS steps at a time
            _, cells = _function_cost(inp.function, {"t": 1, **params})
            est.peak(TIMED_ROWS * cells * F8, ("inputs", name, "function"),
                     f"tabulating inputs.{name}.function for {TIMED_ROWS} steps")
        elif isinstance(inp, m.BandLimitedInput):  # one period held, built through an FFT
            b = inp.band_limited
            steps = min(b.period / spec.dt, 1e12)
            est.hold(steps * b.dimensions * F8, ("inputs", name, "band_limited", "period"),
                     f"inputs.{name}: one period of the band-limited signal")
            est.peak(3 * steps * b.dimensions * F8, ("inputs", name, "band_limited", "period"),
                     f"building inputs.{name}'s band-limited signal")
    for name, node in spec.nodes.items():
        if node.function is not None:
            _, cells = _function_cost(node.function, {"x": node.dimensions, "t": 1, **params})
            est.peak(cells * F8, ("nodes", name, "function"), f"evaluating nodes.{name}.function")
    for name, stack in spec.layers.items():
        _layers(est, name, stack, facts.layer_shapes.get(name))
        if name in facts.samples:  # the calibration keeps every layer's activations on its samples
            values = facts.samples[name] * sum(math.prod(s) for s in facts.layer_shapes[name])
            est.peak(2 * values * F8, ("layers", name, "scale_firing_rates"),
                     f"calibrating layers.{name} on {facts.samples[name]} samples")
    batch = spec.targets.torch.batch if target == "torch" else 1
    if batch > 1:  # each copy has its own neuron, synapse and layer state
        units = sum(e.n_neurons * 4 for e in spec.ensembles.values()) + sum(
            6 * math.prod(s[-1]) for s in facts.layer_shapes.values()) + sum(facts.sizes.values())
        est.hold(batch * units * F8, ("targets", "torch", "batch"), f"torch state of {batch} copies")
    robot = spec.robot
    for name, sensor in (robot.sensors if robot else {}).items():
        if isinstance(sensor, m.CameraSensor):
            h, w = sensor.size
            # one RGB image per camera and their float copy, plus the renderer's colour and depth buffers
            est.hold(h * w * (len(sensor.cameras) * 3 * 9 + 8), ("robot", "sensors", name, "size"),
                     f"camera sensor {name}: {len(sensor.cameras)} x {h} x {w} images")
    return est


def _picked(ref: str, sizes: dict[str, int]) -> int:
    from .schema import models as m
    from .schema.check import index_length

    name, index = m.parse_ref(ref)
    picked = index_length(index, sizes.get(name, 1))
    return len(picked) if picked else 1


def _function_cost(text: str | None, sizes: dict[str, int]) -> tuple[int, int]:
    """(output width, values computed per row) of a function; the input width twice when there is none."""
    if text is None:
        return sizes.get("x", 1), sizes.get("x", 1)
    try:
        return expr.parse(text, set(sizes)).cost(sizes)
    except expr.ExprError:  # reported by the checks; bounded by expr.MAX_CELLS
        return expr.MAX_WIDTH, expr.MAX_CELLS


def _solve(est: Estimate, ens, name: str, i: int, width: int, cells: int, post) -> None:
    """A decoder solve (nspec.nef.solvers): eval points (m, d) and their inputs, the rates A (m, n), the
    targets (m, k) and the function evaluated on them, and the Gram matrix of the smaller side: in float64,
    or from 1024 unknowns a float32 copy of A and a float32 Gram (the mixed-precision path)."""
    from .nef.dists import n_eval_points

    n, d = ens.n_neurons, ens.dimensions + (1 if ens.input_projection else 0)
    mm = ens.n_eval_points or n_eval_points(d, n)
    small = min(mm, n)
    solver = mm * n * 4 + small * small * 4 if small >= 1024 else small * small * F8
    nbytes = mm * n * F8 + solver + mm * (2 * d + 2 * cells) * F8
    field_ = "n_eval_points" if ens.n_eval_points is not None and mm >= n else "n_neurons"
    est.peak(nbytes, ("ensembles", name, field_),
             f"decoder solve of connections[{i}]: rates of {n} neurons at {mm} eval points")
    est.hold(n * width * F8 * 2, ("connections", i), f"decoders of connections[{i}]")
    if post is not None:  # full weights (n_post, n_pre), formed through one temporary of the same size
        est.hold(3 * post.n_neurons * n * F8, ("connections", i, "solver", "weights"),
                 f"full weights of connections[{i}]: {post.n_neurons} x {n}")


def _layers(est: Estimate, name: str, stack, shapes: list[tuple[int, ...]] | None) -> None:
    """Weights (read, in the graph, in the engine) and per-layer state of a stack; a layer with a
    windowed kernel (*window, in, out) also keeps its im2col gather table (out positions x window in)."""
    from .kinds.layers import LAYERS

    if not shapes:
        return
    for i, layer in enumerate(stack.stack):
        before, after = shapes[i], shapes[i + 1]
        path = ("layers", name, "stack", i)
        n_out = math.prod(after)
        kind = LAYERS[layer.type]
        kernel = kind.kernel_shape(layer, before)
        weights = 0
        if kernel is not None:
            weights = math.prod(kernel) + kernel[-1]
            if len(kernel) > 2:
                est.hold(math.prod(after[:-1]) * math.prod(kernel[:-1]) * F8, path,
                         f"layers.{name}[{i}] im2col table")
            path += (kind.outputs,)
        est.hold(3 * weights * F8 + 6 * n_out * F8, path, f"layers.{name}[{i}]: {weights} weights, {n_out} units")


def check_spec(ls, budget: Budget, target: str | None = None) -> list[Diagnostic]:
    """NS405 when compiling ``ls`` (for ``target``) would need more memory than the budget; else nothing."""
    est = estimate_spec(ls, target)
    if est.total <= budget.memory:
        return []
    parts = est.largest() + [(BASE_BYTES, (), "the interpreter and its libraries")]
    _, path, _ = parts[0]
    out = Collector()
    out.add("NS405", f"compiling this spec needs about {human(est.total)} of memory; the budget is "
            f"{human(budget.memory)}", ls.loc(path), _dotted(path) or None,
            ["largest parts: " + "; ".join(f"{what} ~{human(b)}" for b, _, what in parts[:3]),
             "make it smaller, or raise the budget with --max-memory (or $NSPEC_MAX_MEMORY)"])
    return out.diagnostics


def enforce_spec(ls, budget: Budget, target: str | None = None) -> None:
    diags = check_spec(ls, budget, target)
    if diags:
        raise NSpecError(diags, {ls.source.file: ls.source.text})


# --------------------------------------------------------------------------- a run


def check_steps(dt: float, substeps: int, duration: float, budget: Budget,
                locate: Callable[[tuple], SourceLoc] | None = None) -> list[Diagnostic]:
    """NS406 when ``duration / dt`` network steps (times ``substeps``) are more than the step budget."""
    steps = duration / dt
    if duration > 0 and steps <= 0.5:  # the targets run round(duration / dt) steps: none would run
        out = Collector()
        out.add("NS406", f"a run of {duration:g} s is shorter than one step of dt = {dt:g} s: nothing would run",
                locate(("dt",)) if locate else None, "dt", ["run for at least dt, or lower dt"])
        return out.diagnostics
    if not steps * substeps > budget.steps:  # NaN (a bad dt or duration) is the checks' to report
        return []
    what = f"{_count(steps)} steps of dt = {dt:g} s" + (f" x {substeps} substeps" if substeps > 1 else "")
    where = ("robot", "substeps") if substeps > 1 and steps <= budget.steps else ("dt",)
    out = Collector()
    out.add("NS406", f"a run of {duration:g} s is {what}; the step budget is {_count(budget.steps)}",
            locate(where) if locate else None, _dotted(where),
            ["run for less time, raise dt" + (" or lower robot.substeps" if substeps > 1 else "")
             + ", or raise the budget with --max-steps (or $NSPEC_MAX_STEPS)"])
    return out.diagnostics


def check_run(art, duration: float, budget: Budget, locate: Callable[[tuple], SourceLoc] | None = None,
              video_bytes_per_s: float = 0.0) -> list[Diagnostic]:
    """NS406 when a run of ``duration`` seconds of ``art`` (an Artifact) takes more steps than the budget,
    NS405 when its recorded probes (and video frames, ``video_bytes_per_s``) would not fit in the memory
    budget. ``locate`` maps a spec path to its place in the spec (``LoadedSpec.loc``) when it is at hand."""
    from . import ir

    g = art.graph
    if not duration >= 0:  # NaN and negative durations are the caller's usage errors
        return []
    substeps = art.robot.robot.substeps if art.robot is not None else 1
    too_many = check_steps(g.dt, substeps, duration, budget, locate)
    steps = duration / g.dt
    if too_many or math.isnan(steps):
        return too_many
    out = Collector()
    steps = int(round(steps))
    probes = g.of_type(ir.Probe)
    copies = int(art.options.get("batch", 1)) if getattr(art, "target", None) == "torch" else 1
    per_step = [((len(p.index) if p.index else p.size) * F8 * copies, p) for p in probes]
    total = BASE_BYTES + steps * (F8 + sum(b for b, _ in per_step)) * 2
    if art.robot is not None:  # the closed loop keeps one small array per recorded value per step
        total += steps * (len(per_step) + 4) * ARRAY_OVERHEAD
    video = duration * video_bytes_per_s
    if total + video > budget.memory and video > total:
        out.add("NS405", f"the video of {duration:g} s needs about {human(video)} of memory; the budget is "
                f"{human(budget.memory)}", None, "robot", ["film a shorter run, or raise --max-memory"])
    elif total + video > budget.memory:
        total += video
        msg = (f"recording {len(probes)} probe(s) for {steps} steps needs about {human(total)} of memory; the "
               f"budget is {human(budget.memory)}")
        hint = "run for less time, probe fewer values, or raise the budget with --max-memory"
        if per_step:
            _, widest = max(per_step, key=lambda bp: bp[0])
            out.add("NS405", msg, widest.loc, widest.path,
                    [f"probe '{widest.name.removeprefix('probe:')}' is {widest.size} wide", hint])
        else:
            out.add("NS405", msg, locate(("dt",)) if locate else None, "dt", [hint])
    return out.diagnostics


def enforce_run(art, duration: float, budget: Budget, ls=None, video_bytes_per_s: float = 0.0) -> None:
    """Raise check_run's diagnostics as an NSpecError; ``ls`` (the LoadedSpec, if any) locates them."""
    diags = check_run(art, duration, budget, ls.loc if ls is not None else None, video_bytes_per_s)
    if diags:
        raise NSpecError(diags, {ls.source.file: ls.source.text} if ls is not None else {})


def _count(n: float) -> str:
    return f"{n:.3g}" if n >= 1e6 else f"{n:.0f}"


def _dotted(path: tuple) -> str:
    from .schema.errors import dotted

    return dotted(path)
