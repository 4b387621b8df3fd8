"""Semantic checks of a structurally valid spec.

Resolves every reference, infers the size (and, for images, the shape) of every
object, checks slices, transforms, functions, learning rules, layer shapes,
parameter ranges and same-step loops. All findings are collected and reported
together; the inferred facts are returned for lowering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import expr, files
from ..kinds.neurons import NEURONS
from ..kinds.synapses import discretise
from ..diagnostics import Collector, did_you_mean, one_of
from . import models as m
from .errors import dotted
from ..kinds.layers import LAYERS, ShapeError
from .stack_data import check_layer_probe, check_stack_data, resolve_layer
from .layers import expected_weights, file_key, from_file
from .loader import Loaded

SOURCES = ("inputs", "sensors", "ensembles", "nodes", "layers")
SINKS = ("ensembles", "nodes", "outputs", "actuators")
MAX_SAMPLE_VALUES = 1_000_000  # values computed to check that one function is finite (8 MB)


@dataclass
class Facts:
    """What the checks inferred, keyed by object name."""

    kinds: dict[str, str] = field(default_factory=dict)  # name -> section
    sizes: dict[str, int] = field(default_factory=dict)  # output size of every source
    in_sizes: dict[str, int] = field(default_factory=dict)  # input size of every sink
    shapes: dict[str, tuple[int, ...]] = field(default_factory=dict)  # image-like sources, layer outputs
    layer_shapes: dict[str, list[tuple[int, ...]]] = field(default_factory=dict)  # after each layer
    samples: dict[str, int] = field(default_factory=dict)  # stack -> samples its scales are calibrated from


def index_length(index: Any, size: int) -> Sequence[int] | None:
    """The element positions an index selects from a vector of ``size`` (a range or a list, never
    materialised from the size alone), or None if out of range."""
    if index is None:
        return range(size)
    if isinstance(index, slice):
        bounds = [b for b in (index.start, index.stop) if b is not None]
        if index.step == 0 or any(not -size <= b <= size for b in bounds):
            return None
        picked = range(size)[index]
        return picked or None
    items = index if isinstance(index, list) else [index]
    if any(not -size <= i < size for i in items):
        return None
    return [i % size for i in items]


MAX_PERIOD_STEPS = 10_000_000  # a band-limited signal holds one period in memory


MAX_HOST_VALUES = 2 ** 31  # values of one host input
MAX_SAMPLE_STEPS = 2 ** 53  # steps are counted in int64 and float64 times: beyond this neither is exact


def sample_steps(sample_every: float | None, dt: float) -> int | None:
    """``sample_every`` in steps: a whole number from 1 to :data:`MAX_SAMPLE_STEPS` (to 1e-9 relative), else
    None; None for None."""
    if sample_every is None:
        return None
    k = sample_every / dt
    if not 1 <= round(k) <= MAX_SAMPLE_STEPS:  # NaN and inf too
        return None
    return int(round(k)) if abs(k - round(k)) <= 1e-9 * max(1.0, k) else None


def _finite_discretisation(kind: str, params: dict, dt: float) -> bool:
    try:
        with np.errstate(all="ignore"):
            ss = discretise(kind, params, dt)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):  # overflow on the way (alpha: 1e300)
        return False
    return all(np.all(np.isfinite(a)) for a in (ss.A, ss.B, ss.C, ss.D))


class Checker:
    def __init__(self, spec: m.Spec, loaded: Loaded):
        self.spec = spec
        self.loaded = loaded
        self.base = Path(loaded.file).parent if loaded.file and not loaded.file.startswith("<") else Path.cwd()
        self.root = Path(loaded.root) if loaded.root else files.project_root(self.base)
        self.out = Collector()
        self.facts = Facts()
        self.params = dict(spec.params)

    # -- helpers ------------------------------------------------------------
    def err(self, code: str, msg: str, path: tuple, *notes: str | None, key: bool = False) -> None:
        self.out.add(code, msg, self.loaded.loc(path, key=key), dotted(path), notes)

    def parse_expr(self, text: str, names: set[str], path: tuple) -> expr.Expr | None:
        try:
            return expr.parse(text, names | set(self.params))
        except expr.ExprError as e:
            self.expr_err(e, path)
            return None

    def expr_err(self, e: expr.ExprError, path: tuple) -> None:
        pos = self.loaded.positions.get(path)
        loc = self.loaded.loc(path)
        if pos and pos.value.end_line == pos.value.line:
            loc = pos.value.shifted(e.offset + (1 if pos.quoted else 0))
        self.out.add(e.code, e.message, loc, dotted(path), e.notes)

    def expr_size(self, f: expr.Expr, sizes: dict[str, int], path: tuple) -> int | None:
        try:
            return f.output_size({**sizes, **{p: 1 for p in self.params}})
        except expr.ExprError as e:
            self.expr_err(e, path)
            return None

    def read(self, what, name: str, path: tuple, code: str = "NS210"):
        """``what(file)`` for the file ``name`` at spec ``path``, confined to the project root; a
        problem is a diagnostic at that spec line (never the file's content) and None."""
        try:
            return what(files.resolve(name, self.base, self.root))
        except files.FileProblem as e:
            self.err(e.code or code, e.message, path[:-1] + (e.field,) if e.field else path, *e.notes)
            return None

    def load_array(self, fa: m.FileArray, path: tuple) -> np.ndarray | None:
        return self.read(lambda f: files.read_array(f, fa.key), fa.file, path + ("file",))

    # -- names and sizes ----------------------------------------------------
    def sections(self):
        s = self.spec
        robot = s.robot or m.Robot(mjcf="")
        return [
            ("inputs", s.inputs), ("sensors", robot.sensors), ("ensembles", s.ensembles),
            ("nodes", s.nodes), ("outputs", s.outputs), ("layers", s.layers),
            ("actuators", robot.actuators),
        ]

    def section_path(self, section: str) -> tuple:
        return ("robot", section) if section in ("sensors", "actuators") else (section,)

    def collect_names(self) -> None:
        first: dict[str, tuple] = {}
        for section, objs in self.sections():
            for name in objs:
                path = self.section_path(section) + (name,)
                if not m.NAME_RE.fullmatch(name):
                    self.err("NS117", f"'{name}' is not a valid name", path,
                             "names start with a letter or _ and hold only letters, digits and _", key=True)
                if name in first:
                    where = self.loaded.loc(first[name], key=True)
                    self.err("NS202", f"'{name}' is defined twice", path, f"first defined at line {where.line}",
                             key=True)
                    continue
                if name in self.params:
                    self.err("NS202", f"'{name}' is also a param name", path, key=True)
                first[name] = path
                self.facts.kinds[name] = section
        for name in self.spec.probes:  # probe names become file names (probes.npz keys, <name>.png)
            if not m.NAME_RE.fullmatch(name):
                self.err("NS117", f"'{name}' is not a valid probe name", ("probes", name),
                         "names start with a letter or _ and hold only letters, digits and _", key=True)

    def infer_sizes(self) -> None:
        f = self.facts
        for name, inp in self.spec.inputs.items():
            path = ("inputs", name)
            if isinstance(inp, m.ConstantInput):
                f.sizes[name] = len(inp.value) if isinstance(inp.value, list) else 1
            elif isinstance(inp, m.FunctionInput):
                fn = self.parse_expr(inp.function, {"t"}, path + ("function",))
                size = fn and self.expr_size(fn, {"t": 1}, path + ("function",))
                if size:
                    f.sizes[name] = size
            elif isinstance(inp, m.WhiteNoiseInput):
                f.sizes[name] = inp.white_noise.dimensions
            elif isinstance(inp, m.BandLimitedInput):
                f.sizes[name] = inp.band_limited.dimensions
                self.check_band(inp.band_limited, path + ("band_limited",))
            else:
                shape = inp.host if isinstance(inp.host, list) else [inp.host]
                if math.prod(shape) > MAX_HOST_VALUES:  # a count of values numpy and len() can hold
                    self.err("NS221", f"host input of {math.prod(shape):.3g} values; at most {MAX_HOST_VALUES:,}",
                             path + ("host",), "a host input is one array a step")
                    continue
                f.sizes[name] = math.prod(shape)
                if len(shape) > 1:
                    f.shapes[name] = tuple(shape)
        robot = self.spec.robot
        for name, sensor in (robot.sensors if robot else {}).items():
            if isinstance(sensor, m.JointSensor):
                f.sizes[name] = len(sensor.joint) if isinstance(sensor.joint, list) else 1
            elif isinstance(sensor, m.MujocoSensor):
                count = len(sensor.sensor) if isinstance(sensor.sensor, list) else 1
                f.sizes[name] = sensor.dimensions or count
            elif isinstance(sensor, m.BodySensor):
                f.sizes[name] = 4 if sensor.quantity == "xquat" else 3
            else:
                h, w = sensor.size
                f.shapes[name] = (h, w * len(sensor.cameras), 3)
                f.sizes[name] = math.prod(f.shapes[name])
                self.check_fps(name, sensor.fps)
        for name, act in (robot.actuators if robot else {}).items():
            f.in_sizes[name] = len(act.actuator) if isinstance(act.actuator, list) else 1
        for name, ens in self.spec.ensembles.items():
            f.sizes[name] = f.in_sizes[name] = ens.dimensions
        for name, node in self.spec.nodes.items():
            f.in_sizes[name] = node.dimensions
            if node.function is not None:
                path = ("nodes", name, "function")
                fn = self.parse_expr(node.function, {"x", "t"}, path)
                size = fn and self.expr_size(fn, {"x": node.dimensions, "t": 1}, path)
                if size:
                    f.sizes[name] = size
            else:
                f.sizes[name] = 1 if node.type == "sum" else node.dimensions
        for name, out in self.spec.outputs.items():
            f.in_sizes[name] = out.dimensions

    def check_fps(self, name: str, fps: float | None) -> None:
        """NS260 where a camera's frame rate is not in (0, 1/dt]: it renders at most once a step."""
        dt = self.spec.dt
        if fps is not None and not (0 < fps <= (1 + 1e-9) / dt):
            self.err("NS260", f"fps {fps:g} is outside (0, 1/dt] = (0, {1 / dt:g}] Hz",
                     ("robot", "sensors", name, "fps"), "a camera renders at most once a network step; "
                     "real cameras run at 30-100 Hz")

    # -- function values -------------------------------------------------------
    def represented_points(self, ens: m.Ensemble) -> np.ndarray:
        """Points of the space an ensemble represents: explicit eval points, else scattered in its ball.

        The decoder solve evaluates the function there; a few hundred points from the
        same region are cheap and find functions that are NaN or inf in it.
        """
        d = ens.dimensions
        if isinstance(ens.eval_points, list) and ens.eval_points and not ens.input_projection:
            pts = np.asarray(ens.eval_points, dtype=float)
            pts = pts[:, None] if pts.ndim == 1 else pts
            if pts.shape[1] == d:  # else NS204 from check_points
                return pts * ens.radius
        rng = np.random.default_rng(0)
        n = max(8, min(256, MAX_SAMPLE_VALUES // d))
        u = rng.standard_normal((n, d))
        u *= (rng.uniform(size=(n, 1)) ** (1.0 / d)) / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
        u[0] = 0.0
        if ens.input_projection:
            p = ens.input_projection
            return np.asarray(p.means, dtype=float) + np.asarray(p.scales, dtype=float) * u
        return u * ens.radius

    def check_finite_at(self, fn: expr.Expr, var: str, points: np.ndarray, width: int, path: tuple) -> None:
        """NS219 at the first point where ``fn`` (of output ``width``) is NaN or infinite.

        The points are thinned so that the values computed stay below MAX_SAMPLE_VALUES.
        """
        cols = max(width, points.shape[1] if points.ndim == 2 else 1)
        keep = max(2, MAX_SAMPLE_VALUES // cols)
        if len(points) > keep:
            points = points[np.linspace(0, len(points) - 1, keep).astype(int)]
        try:
            y = fn({var: points[:, None] if points.ndim == 1 else points, **self.params})
        except expr.ExprError:
            return  # the size check reported it
        bad = ~np.isfinite(y)
        if not bad.any():
            return
        row, col = np.argwhere(bad)[0]
        where = np.ravel(points[row])
        shown = f"{where[0]:.4g}" if where.size == 1 else \
            "[" + ", ".join(f"{v:.3g}" for v in where[:6]) + (", ...]" if where.size > 6 else "]")
        what = "NaN" if np.isnan(y[row, col]) else f"{y[row, col]:g}"
        col_note = f" (element {col})" if y.shape[1] > 1 else ""
        text = fn.text if len(fn.text) <= 40 else fn.text[:37] + "..."
        self.err("NS219", f"'{text}' is {what}{col_note} at {var} = {shown}", path,
                 "a function must be finite wherever it is evaluated: over the ensemble's radius "
                 "(its eval points) for x, over the run for t")

    def check_time_functions(self) -> None:
        """Input and node functions of t only, over the first 1000 steps and the first 10 s."""
        dt = self.spec.dt
        t = np.sort(np.concatenate([dt * np.arange(1, 1001), np.linspace(dt, max(10.0, dt), 1000)]))
        t = t[np.concatenate(([True], np.diff(t) > 0))]  # np.unique, without importing numpy.ma
        items = [(("inputs", n), i.function) for n, i in self.spec.inputs.items() if isinstance(i, m.FunctionInput)]
        items += [(("nodes", n), node.function) for n, node in self.spec.nodes.items() if node.function]
        for path, text in items:
            try:
                fn = expr.parse(text, {"t"} | set(self.params))
            except expr.ExprError:
                continue  # reported by infer_sizes, or a node function of x
            if path[1] in self.facts.sizes:
                self.check_finite_at(fn, "t", t, self.facts.sizes[path[1]], path + ("function",))

    # -- references ----------------------------------------------------------
    def resolve(self, text: str, path: tuple, allowed: tuple[str, ...], role: str, neurons_ok: bool = False,
                layers_ok: bool = False):
        """(name, selected positions) of a reference, or None after reporting why.

        ``name.neurons[index]`` selects neurons of an ensemble (where ``neurons_ok``): positions
        among its n_neurons, not its dimensions."""
        name, index = m.parse_ref(text)
        kind = self.facts.kinds.get(name)
        if kind is None:
            valid = [n for n, k in self.facts.kinds.items() if k in allowed]
            self.err("NS201", f"'{name}' is not defined", path, did_you_mean(name, valid), one_of(valid))
            return None
        if m.layer_of(text) is not None:
            return resolve_layer(self, text, name, path, layers_ok)
        neurons = m.is_neurons(text)
        if neurons and (kind != "ensembles" or not neurons_ok):
            self.err("NS245", f"'{name}.neurons' cannot be {role} here" if kind == "ensembles" else
                     f"'{name}' ({kind}) has no neurons", path,
                     "'.neurons' names an ensemble's neurons on either end of a connection or in a probe's "
                     f"'of'; here use '{name}' or '{name}[index]'")
            return None
        if kind not in allowed:
            self.err("NS209", f"'{name}' ({kind}) cannot be {role}", path,
                     f"{role} must be one of: {', '.join(allowed)}")
            return None
        if neurons:
            size = self.spec.ensembles[name].n_neurons
        else:
            size = (self.facts.sizes if role == "a source" else self.facts.in_sizes).get(name)
        if size is None:
            return None  # its own definition already failed
        picked = index_length(index, size)
        if picked is None:
            self.err("NS203", f"index [{text.split('[', 1)[1]} is out of range for '{name}' of size {size}", path)
            return None
        return name, picked

    # -- layers ----------------------------------------------------------------
    def check_layers(self) -> None:
        for name, stack in self.spec.layers.items():
            path = ("layers", name)
            src = self.resolve(stack.input, path + ("input",), SOURCES, "a source")
            if src is None:
                continue
            src_name, picked = src
            if stack.input_shape is not None:
                shape = tuple(stack.input_shape)
            elif src_name in self.facts.shapes and len(picked) == self.facts.sizes[src_name]:
                shape = self.facts.shapes[src_name]
            else:
                shape = (len(picked),)
            if math.prod(shape) != len(picked):
                self.err("NS212", f"input_shape {list(shape)} holds {math.prod(shape)} values but "
                         f"'{stack.input}' gives {len(picked)}", path + ("input_shape",))
                continue
            shapes = self.layer_shapes(stack, shape, path)
            if shapes is None:
                continue
            self.facts.layer_shapes[name] = shapes
            self.facts.shapes[name] = shapes[-1]
            self.facts.sizes[name] = math.prod(shapes[-1])
            if stack.weights is not None:
                self.check_weights(stack, shape, shapes, path)
            elif stack.weights_map:
                self.err("NS212", "weights_map names arrays of a weights file, and the stack has none",
                         path + ("weights_map",), "add 'weights: FILE.npz' to the stack", key=True)
            check_stack_data(self, name, stack, shapes, path)

    def layer_shapes(self, stack: m.LayerStack, shape: tuple, path: tuple) -> list[tuple] | None:
        """The input shape of every layer and the stack's output shape, inferred by each layer's kind."""
        shapes = [shape]
        for i, layer in enumerate(stack.stack):
            try:
                shape = tuple(LAYERS[layer.type].infer(layer, shape))
            except ShapeError as e:
                self.err("NS212", str(e), path + ("stack", i), e.note)
                return None
            shapes.append(shape)
        return shapes

    def check_weights(self, stack: m.LayerStack, shape: tuple, shapes: list[tuple], path: tuple) -> None:
        arrays = self.read(files.read_npz, stack.weights, path + ("weights",))
        if arrays is None:
            return
        expected = expected_weights(stack, shapes)
        own = sorted("".join(c if c.isprintable() else "?" for c in k) for k in arrays)
        held = f"the file holds: {', '.join(own[:20])}" + (f" and {len(own) - 20} more" if len(own) > 20 else "")
        for key, name in (stack.weights_map or {}).items():
            where = path + ("weights_map", key)
            if key not in expected:
                self.err("NS212", f"weights_map maps '{key}', which is not an array of this stack", where,
                         f"the stack's arrays: {', '.join(expected)}", key=True)
            elif name not in arrays:
                self.err("NS212", f"weights_map maps '{key}' to '{name}', which '{stack.weights}' does not hold",
                         where, held)
        found = {k: a.shape for k, a in from_file(stack, arrays).items()}
        for key, want in expected.items():
            name = file_key(stack, key)
            if name != key and name not in arrays:
                continue  # reported above
            if key not in found:
                self.err("NS212", f"weights file '{stack.weights}' has no array '{key}'", path + ("weights",),
                         f"expected arrays: {', '.join(expected)}", held,
                         "name the file's arrays with weights_map: {" + key + ": NAME_IN_FILE, ...}")
            elif tuple(found[key]) != want:
                self.err("NS212", f"'{name}' in '{stack.weights}' has shape {list(found[key])}, "
                         f"the stack needs {list(want)} for '{key}' ({stack.layout})", path + ("weights",))

    # -- connections ------------------------------------------------------------
    def check_connections(self) -> None:
        for i, conn in enumerate(self.spec.connections):
            path = ("connections", i)
            pre = self.resolve(conn.from_, path + ("from",), SOURCES, "a source", neurons_ok=True)
            post = self.resolve(conn.to, path + ("to",), SINKS, "a destination", neurons_ok=True)
            if pre is None or post is None:
                continue
            (pre_name, pre_idx), (post_name, post_idx) = pre, post
            pre_kind, post_kind = self.facts.kinds[pre_name], self.facts.kinds[post_name]
            mid = len(pre_idx)
            if not self.check_neuron_ends(conn, len(pre_idx), path):
                continue
            if conn.function is not None:
                fn = self.parse_expr(conn.function, {"x"}, path + ("function",))
                mid = fn and self.expr_size(fn, {"x": len(pre_idx)}, path + ("function",))
                if not mid:
                    continue
                if pre_kind == "ensembles":
                    points = self.represented_points(self.spec.ensembles[pre_name])
                    self.check_finite_at(fn, "x", points[:, pre_idx], mid, path + ("function",))
            if conn.decoders is not None:  # they replace the solve and hold the transform
                if not self.check_decoders(conn, pre_kind, len(post_idx), path):
                    continue
            elif not self.check_transform(conn.transform, mid, len(post_idx), path):
                continue
            if conn.solver.weights and not (pre_kind == post_kind == "ensembles"):
                self.err("NS214", "solver.weights needs an ensemble on both ends", path + ("solver", "weights"))
            elif conn.solver.weights and self.spec.ensembles[post_name].input_projection is not None:
                self.err("NS214", f"solver.weights into '{post_name}', which projects its input onto the "
                         "hypersphere: full weights (encoders x decoders) would skip that nonlinear map",
                         path + ("solver", "weights"), "leave out solver.weights: the decoded value is then "
                         "summed with the ensemble's other inputs and projected")
            if conn.learning is not None:
                self.check_learning(conn, pre_kind, len(post_idx), path)

    def check_neuron_ends(self, conn: m.Connection, n_pre: int, path: tuple) -> bool:
        """A '.neurons' end has no decoders: no function from it, no solver.weights, PES only from a whole
        population into a decoded value (Nengo's rules for ``ens.neurons``)."""
        pre_n, post_n = m.is_neurons(conn.from_), m.is_neurons(conn.to)
        ok = True
        if pre_n and conn.function is not None:
            self.err("NS246", f"a function needs decoders, and '{conn.from_}' gives neuron activities",
                     path + ("function",), f"connect from '{m.parse_ref(conn.from_)[0]}' to decode a function, "
                     "or give a transform on the activities")
            ok = False
        if (pre_n or post_n) and conn.solver.weights:
            self.err("NS245", "solver.weights solves decoders, a '.neurons' end has none",
                     path + ("solver", "weights"), "a '.neurons' connection applies its transform as weights")
            ok = False
        if conn.learning is not None and post_n:
            self.err("NS247", f"PES into neuron currents ('{conn.to}') is not supported", path + ("to",),
                     "learn into a decoded value ('to: name' or 'to: name[index]')")
            ok = False
        elif conn.learning is not None and pre_n:
            name = m.parse_ref(conn.from_)[0]
            if n_pre != self.spec.ensembles[name].n_neurons:
                self.err("NS247", "PES from a subset of neurons is not supported", path + ("from",),
                         f"learn from '{name}.neurons' (all of them) or from '{name}'")
                ok = False
        return ok

    def check_decoders(self, conn: m.Connection, pre_kind: str, out: int, path: tuple) -> bool:
        """Given decoders replace the solve of a decoded connection: (out, n_pre), the transform in them."""
        dpath = path + ("decoders",)
        pre = m.parse_ref(conn.from_)[0]
        if pre_kind != "ensembles" or m.is_neurons(conn.from_) or m.is_neurons(conn.to) or conn.solver.weights:
            self.err("NS248", "decoders are given only to a decoded connection from an ensemble", dpath,
                     "from 'ensemble' or 'ensemble[index]' into a value (not '.neurons', not solver.weights)")
            return False
        if conn.transform is not None:
            self.err("NS248", "given decoders hold the transform already (as --save-learned saves them)",
                     path + ("transform",), "remove the transform, or fold it into the decoders")
            return False
        arr = self.load_array(conn.decoders, dpath)
        want = (out, self.spec.ensembles[pre].n_neurons)
        if arr is not None and arr.shape != want:
            self.err("NS248", f"decoders of shape {list(arr.shape)}, the connection needs {list(want)} "
                     f"({out} values out of {want[1]} neurons of '{pre}')", dpath + ("file",))
        return arr is not None and arr.shape == want

    def check_transform(self, tr: Any, mid: int, out: int, path: tuple) -> bool:
        tpath = path + ("transform",)
        if isinstance(tr, m.FileArray):
            arr = self.load_array(tr, tpath)
            if arr is None:
                return False
            tr = arr.tolist()
        if tr is None or isinstance(tr, float):
            if mid != out:
                what = "the function gives" if "function" in self.loaded.data["connections"][path[1]] else "from gives"
                self.err("NS204", f"{what} {mid} values but 'to' takes {out}", path + ("to",),
                         f"add a transform of shape [{out}, {mid}] or select {mid} elements of 'to'")
                return False
            return True
        arr = np.asarray(tr, dtype=float)
        if arr.ndim == 1 and not (arr.shape[0] == mid == out):
            self.err("NS204", f"a vector transform of length {arr.shape[0]} needs {arr.shape[0]} values on "
                     f"both ends, got {mid} -> {out}", tpath)
            return False
        if arr.ndim == 2 and arr.shape != (out, mid):
            self.err("NS204", f"transform has shape {list(arr.shape)}, the connection needs [{out}, {mid}]",
                     tpath)
            return False
        if arr.ndim > 2 or (arr.ndim == 2 and arr.shape[1] == 0):
            self.err("NS204", "a transform is a number, a vector or a matrix", tpath)
            return False
        return True

    def check_learning(self, conn: m.Connection, pre_kind: str, out: int, path: tuple) -> None:
        lpath = path + ("learning",)
        if pre_kind != "ensembles":
            self.err("NS213", "PES learns decoders, so 'from' must be an ensemble", path + ("from",))
        error = self.resolve(conn.learning.error, lpath + ("error",), SOURCES, "a source")
        if error is not None and len(error[1]) != out:
            self.err("NS206", f"the error '{conn.learning.error}' has {len(error[1])} values but the connection "
                     f"delivers {out}", lpath + ("error",))

    # -- ensembles --------------------------------------------------------------
    def check_ensembles(self) -> None:
        for name, ens in self.spec.ensembles.items():
            path = ("ensembles", name)
            neuron = ens.neuron
            rates = self.values(ens.max_rates, path + ("max_rates",), scalar=True)
            if rates is not None and rates.size and rates.min() <= 0:
                self.err("NS207", "max_rates must be above 0 Hz", path + ("max_rates",))
            elif rates is None or not rates.size or np.isfinite(rates).all():
                kind = NEURONS[neuron.type]
                given = rates is not None and rates.size
                m_ = rates if given else np.asarray(kind.default_max_rates)  # the default tuning, if left out
                for code, msg, fld, note in kind.check(kind.params(neuron.model_dump(exclude={"type"})), m_,
                                                      self.spec.dt):
                    if fld == "max_rates" and not given:
                        where, note = path + ("neuron",), (f"max_rates defaults to U{kind.default_max_rates}: "
                                                            "give max_rates the neuron can reach")
                    else:
                        where = path + (("max_rates",) if fld == "max_rates" else ("neuron", fld))
                    self.err(code, msg, where, *([note] if note else []))
            icpt = self.values(ens.intercepts, path + ("intercepts",), scalar=True)
            if icpt is not None and icpt.size and (icpt.min() < -1 or icpt.max() >= 1):
                self.err("NS208", f"intercepts span [{icpt.min():g}, {icpt.max():g}]; they must lie in [-1, 1)",
                         path + ("intercepts",))
            d = ens.dimensions + (1 if ens.input_projection else 0)
            for fld, rows in (("encoders", ens.n_neurons), ("eval_points", ens.n_eval_points)):
                self.check_points(getattr(ens, fld), rows, d, path + (fld,))
            if ens.input_projection:
                for fld in ("means", "scales"):
                    v = getattr(ens.input_projection, fld)
                    if isinstance(v, list) and len(v) != ens.dimensions:
                        self.err("NS215", f"input_projection.{fld} has {len(v)} values, the ensemble has "
                                 f"{ens.dimensions} dimensions", path + ("input_projection", fld))
                s = ens.input_projection.scales
                if np.any(np.asarray(s, dtype=float) == 0):
                    self.err("NS215", "input_projection.scales must not be 0", path + ("input_projection", "scales"))

    def values(self, dist: Any, path: tuple, scalar: bool) -> np.ndarray | None:
        """The range of values a scalar distribution can produce (its bounds or its values)."""
        if dist is None:
            return None
        if isinstance(dist, m.Uniform):
            lo, hi = dist.uniform
            if lo > hi:
                self.err("NS211", f"uniform low {lo:g} is above high {hi:g}", path + ("uniform",))
                return None
            return np.array([lo, hi])
        if isinstance(dist, m.Triangular):
            a, c, b = dist.triangular
            if not a <= c <= b or a == b:
                self.err("NS211", "triangular needs left <= mode <= right with left < right", path + ("triangular",))
                return None
            return np.array([a, b])
        if isinstance(dist, m.Choice):
            return np.array([v for v in dist.choice if not isinstance(v, list)] or [0.0]) if scalar else None
        if isinstance(dist, (m.Sphere, m.Ball)):
            self.err("NS211", "sphere and ball give points, not numbers: use them for encoders or eval_points",
                     path)
            return None
        if isinstance(dist, m.FileArray):
            arr = self.load_array(dist, path)
            return None if arr is None else arr.ravel()
        return np.ravel(np.asarray(dist, dtype=float))

    def check_points(self, dist: Any, rows: int | None, d: int, path: tuple) -> None:
        if dist is None or isinstance(dist, (m.Sphere, m.Ball)):
            return
        if isinstance(dist, (m.Uniform, m.Triangular)):
            self.values(dist, path, scalar=True)
            return
        if isinstance(dist, m.Choice):
            bad = [v for v in dist.choice if len(v if isinstance(v, list) else [v]) != d]
            if bad:
                self.err("NS204", f"choice rows must have {d} values", path + ("choice",))
            return
        arr = self.load_array(dist, path) if isinstance(dist, m.FileArray) else np.asarray(dist, dtype=float)
        if arr is None:
            return
        if arr.ndim != 2 or arr.shape[1] != d or (rows is not None and arr.shape[0] != rows):
            want = f"[{rows if rows is not None else 'n'}, {d}]"
            self.err("NS204", f"array has shape {list(arr.shape)}, expected {want}", path)

    # -- probes and loops ---------------------------------------------------------
    def check_band(self, b: m.BandLimitedParams, path: tuple) -> None:
        """NS426: a band that holds no frequency of the period, or reaches above Nyquist; a period too long."""
        dt = self.spec.dt
        if b.period / dt > MAX_PERIOD_STEPS:
            self.err("NS426", f"period {b.period:g} s is {b.period / dt:.0f} steps of dt = {dt:g} s",
                     path + ("period",), f"at most {MAX_PERIOD_STEPS} steps: a shorter period (it repeats) or a larger dt")
        elif b.high > 0.5 / dt:
            self.err("NS426", f"high {b.high:g} Hz is above the Nyquist frequency {0.5 / dt:g} Hz of dt = {dt:g} s",
                     path + ("high",), f"valid: up to {0.5 / dt:g} Hz")
        elif b.high < 1.0 / b.period:
            self.err("NS426", f"high {b.high:g} Hz is below the lowest frequency of the period, "
                     f"1 / {b.period:g} s = {1.0 / b.period:g} Hz", path + ("high",),
                     f"valid: from {1.0 / b.period:g} Hz, or a longer period")

    def check_probes(self) -> None:
        everything = SOURCES + ("outputs", "actuators")
        for name, probe in self.spec.probes.items():
            if probe.sample_every is not None and sample_steps(probe.sample_every, self.spec.dt) is None:
                k = probe.sample_every / self.spec.dt
                near = min(max(1, round(k)), MAX_SAMPLE_STEPS) if math.isfinite(k) else 1
                self.err("NS425", f"sample_every {probe.sample_every:g} s is {k:g} steps of dt = {self.spec.dt:g} s",
                         ("probes", name, "sample_every"), "it must be a whole number of steps, from 1 to 2**53 "
                         f"(e.g. {near * self.spec.dt:g})")
            path = ("probes", name, "of")
            target, _ = m.parse_ref(probe.of)
            kind = self.facts.kinds.get(target)
            role = "a source" if kind in SOURCES else "a destination"
            hit = self.resolve(probe.of, path, everything, role, neurons_ok=True, layers_ok=True)
            if hit and m.layer_of(probe.of) is not None:
                check_layer_probe(self, name, probe)
            elif hit and m.is_neurons(probe.of) and probe.kind == "input":
                self.err("NS249", "'input' probes read an ensemble's decoded input, not its neurons",
                         ("probes", name, "kind"), "valid for '.neurons': output (the activities), spikes, "
                         f"voltage; or probe 'of: {target}' with kind input")
            elif hit and probe.kind in ("spikes", "voltage") and kind != "ensembles":
                self.err("NS209", f"'{probe.kind}' probes need an ensemble, '{target}' is in {kind}",
                         ("probes", name, "kind"))

    def check_synapses(self) -> None:
        """A connection's synapse has a finite discretisation at dt; probes and PES pre-synapses
        filter with a lowpass (the other synapse kinds are for connections)."""
        for i, c in enumerate(self.spec.connections):
            kind = m.synapse_kind(c.synapse)
            if kind is not None and not _finite_discretisation(*kind, self.spec.dt):
                self.err("NS256", f"the {kind[0]} synapse has no finite zero-order hold at dt = {self.spec.dt:g}",
                         ("connections", i, "synapse"), "its coefficients are too far apart in scale")
        found = [(("probes", n, "synapse"), p.synapse) for n, p in self.spec.probes.items()]
        found += [(("connections", i, "learning", "pre_synapse"), c.learning.pre_synapse)
                  for i, c in enumerate(self.spec.connections) if c.learning is not None]
        for path, s in found:
            kind = m.synapse_kind(s)
            if kind is not None and kind[0] != "lowpass":
                self.err("NS257", f"a {path[-1]} filters with a lowpass, not {kind[0]}", path,
                         "valid: a number (the lowpass's tau), {lowpass: tau} or null")

    def check_loops(self) -> None:
        """Every cycle of same-step (synapse: null) edges is an algebraic loop."""
        edges: dict[str, list[tuple[str, tuple]]] = {}
        for i, conn in enumerate(self.spec.connections):
            if conn.synapse is None:
                pre, _ = m.parse_ref(conn.from_)
                post, _ = m.parse_ref(conn.to)
                edges.setdefault(pre, []).append((post, ("connections", i, "synapse")))
        for name, stack in self.spec.layers.items():
            src, _ = m.parse_ref(stack.input)
            edges.setdefault(src, []).append((name, ("layers", name, "input")))
        state: dict[str, int] = {}  # 1 on the stack, 2 done
        reported: set[tuple] = set()
        for start in list(edges):  # depth-first, with an explicit stack: chains may be thousands long
            if start in state:
                continue
            state[start] = 1
            trail, todo = [start], [iter(edges.get(start, []))]
            while todo:
                for nxt, path in todo[-1]:
                    if state.get(nxt) == 1 and path not in reported:
                        reported.add(path)
                        cycle = trail[trail.index(nxt):]
                        self.err("NS205", "same-step loop: " + " -> ".join(cycle) + f" -> {nxt}", path,
                                 "give one connection in the loop a synapse")
                    elif state.get(nxt) is None:
                        state[nxt] = 1
                        trail.append(nxt)
                        todo.append(iter(edges.get(nxt, [])))
                        break
                else:
                    state[trail.pop()] = 2
                    todo.pop()

    def run(self) -> tuple[Facts, Collector]:
        self.collect_names()
        self.infer_sizes()
        self.check_layers()
        self.check_ensembles()
        self.check_connections()
        self.check_time_functions()
        self.check_probes()
        self.check_synapses()
        self.check_loops()
        return self.facts, self.out
