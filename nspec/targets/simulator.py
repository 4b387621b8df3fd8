"""What every target's simulator shares: recorded data, reset, closing, host input checks.

A target's simulator subclasses :class:`SimulatorBase` and supplies the engine
part: ``_run_steps(steps, inputs, progress) -> dict`` (this run's probe data and
't'), ``_step(inputs) -> outputs``, ``_set_inputs(checked)``, ``_reset(seed)`` and,
where it holds resources, ``_free()``. The base gives the API, the same on every
target, Nengo-like:

- ``run(duration)`` returns this run's probes and 't' and appends them to
  ``sim.data``, a mapping probe name -> every sample since the last reset ('t'
  included), concatenated on access; ``sim.trange()`` is ``sim.data['t']``;
- a probe with ``sample_every`` (k steps) keeps steps k, 2k, ... only, in the data and
  in run()'s result, with its own times under ``'<probe>.t'``;
- ``step(inputs)`` returns the outputs and records the step's probe values there too;
- ``reset(seed=None)`` goes back to t = 0 and the built state (learned weights
  included), clears the data; with a seed, the random initial state (initial
  voltages) is drawn from that seed instead of the built one;
- ``weights(connection)`` returns the matrix a connection applies now, by its name
  (``name:`` in the spec, else ``c<i>_<pre>_<post>``) or ``"pre->post"``: decoders with
  the transform folded in, (out, n_pre), for a connection from an ensemble (after a PES
  run, the learned ones; reset() restores the built ones), the full weights
  (n_post, n_pre) with ``solver.weights``, the transform (out, mid) otherwise; torch
  leads with the batch; a connection from or into ``.neurons`` gives its map on the
  activities, (out, n_pre) or (n_post, n_pre). A target that cannot read them raises NS427;
- ``learned()`` gives every PES-learned connection's decoders by name (what
  ``nspec run --save-learned`` writes);
- ``with art.simulator() as sim:`` closes it on exit; a closed simulator raises
  :class:`SimulatorClosed`;
- host inputs are taken in their declared shape (``host: [32, 128, 3]``) or flat
  (the input's size), a scalar for a size-1 input; with a batch (torch), also with
  a leading batch axis. Anything else, and any NaN or inf, is an NS410/NS411
  error naming the input.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

import numpy as np

from .. import seeds
from ..diagnostics import Diagnostic, NSpecError

STEP_ROWS = 1024  # step() records are stacked this many steps at a time
F64 = np.dtype(np.float64)


class SimulatorClosed(RuntimeError):
    """A closed simulator was used."""


class UnknownConnection(NSpecError, KeyError):
    """sim.weights() of a name that is no connection of the built network (NS428)."""

    def __str__(self) -> str:
        return self.diagnostics[0].message


class HostInputError(NSpecError, ValueError):
    """A host input given to step() or run() that does not fit its declaration (NS410, NS411)."""


class SimData(Mapping):
    """Probe name -> every sample recorded since the last reset, 't' included.

    Chunks (one a run, one a block of steps) are kept as recorded and joined on
    first access, so recording costs nothing per step beyond the copy itself.
    """

    def __init__(self, empty: dict[str, tuple[int, ...]], step_axis: int = 0, flush=None,
                 every: dict[str, int] | None = None, dt: float = 1.0):
        self.every = {name: k for name, k in (every or {}).items() if k >= 1 and name in empty}
        times = {f"{name}.t": (0,) for name in self.every}
        self._empty = {**empty, **times, "t": (0,)}  # each array's shape with no steps recorded
        self._axis = {name: step_axis for name in empty} | {name: 0 for name in times} | {"t": 0}
        self._flush = flush  # called before reading: moves pending step() rows in
        self._dt = dt
        self.clear()

    def clear(self) -> None:
        self._chunks: dict[str, list[np.ndarray]] = {name: [] for name in self._empty}

    def sample(self, chunk: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A chunk of every step ('t' absolute) -> what is kept: subsampled probes and their '<probe>.t'."""
        if not self.every:
            return chunk
        t = chunk["t"]
        steps = np.rint(t / self._dt).astype(np.int64)
        out = dict(chunk)
        for name, k in self.every.items():
            keep = steps % k == 0
            out[name] = np.compress(keep, chunk[name], axis=self._axis[name])
            out[f"{name}.t"] = t[keep]
        return out

    def append(self, chunk: dict[str, np.ndarray], sampled: bool = False) -> None:
        """Keep a chunk; ``sampled``: it went through :meth:`sample` already."""
        if not sampled:
            chunk = self.sample(chunk)
        for name, parts in self._chunks.items():
            parts.append(chunk[name])

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._chunks:
            raise KeyError(f"no probe '{name}'; recorded: {', '.join(self._chunks)}")
        if self._flush is not None:
            self._flush()
        parts = self._chunks[name]
        if not parts:
            return np.zeros(self._empty[name])
        if len(parts) > 1:
            parts[:] = [np.concatenate(parts, axis=self._axis[name])]
        return parts[0]

    def __iter__(self) -> Iterator[str]:
        return iter(self._chunks)

    def __len__(self) -> int:
        return len(self._chunks)

    def __repr__(self) -> str:
        return f"SimData({', '.join(self._chunks)}; {len(self['t'])} steps)"


class HostInputs:
    """Checks host values against the sources' declared sizes and shapes, and flattens them."""

    def __init__(self, sources, batch: int | None = None):
        self.sources = {s.name: s for s in sources}
        self.batch = batch
        self.flat = {s.name: (s.size,) for s in sources}  # the fast path: already flat
        self.names = list(self.sources)

    def check(self, inputs: dict, finite: bool = True) -> dict[str, np.ndarray]:
        """``{name: flat float array}``: (size,) or, with a batch, (B, size) too.

        ``finite=False`` leaves the NaN/inf check to the caller (the cpu engine checks
        its host values in the step program, then calls :meth:`check_finite` to name one)."""
        out = {}
        for name, value in inputs.items():
            flat = self.flat.get(name)
            if flat is None:
                raise KeyError(f"'{name}' is not a host input of this network; "
                               f"inputs: {', '.join(self.names) or 'none'}")
            if type(value) is np.ndarray and value.dtype is F64 and value.shape == flat:
                out[name] = value
            else:
                out[name] = self._reshape(name, value)
        if finite:
            self.check_finite(out)
        return out

    def check_finite(self, checked: dict[str, np.ndarray]) -> None:
        """NS411 at the first input holding a NaN or inf."""
        # one sum a value: an inf or NaN makes it non-finite (an overflow is looked at again). Not a BLAS
        # dot: with OpenBLAS's threads on a loaded machine one dot of a camera image took 0.5-10 ms
        for name, a in checked.items():
            f = np.asarray(a, dtype=float).ravel()
            if not math.isfinite(np.add.reduce(f)) and not np.isfinite(f).all():
                self._fail("NS411", name, "holds NaN or inf", ("host values must be finite",))

    def _reshape(self, name: str, value) -> np.ndarray:
        src = self.sources[name]
        if hasattr(value, "detach") and hasattr(value, "cpu"):  # a torch tensor, on any device
            value = value.detach().cpu().numpy()
        try:
            a = np.asarray(value)
            if a.dtype.kind not in "biufc":
                raise TypeError(a.dtype)
        except (TypeError, ValueError, OverflowError):
            self._fail("NS410", name, f"is not an array of numbers ({type(value).__name__})", self._expected(src))
        if a.dtype.kind == "c":  # float() would drop the imaginary part without a word
            self._fail("NS411", name, "holds complex values", ("host values must be real and finite",))
        a = a.astype(float, copy=False)
        declared = tuple(src.shape) or (src.size,)
        shapes = {declared, (src.size,)} | ({()} if src.size == 1 else set())
        if a.shape in shapes:
            return a.reshape(src.size)
        B = self.batch
        if B is not None and a.ndim >= 1 and a.shape[0] == B and a.shape[1:] in shapes - {()}:
            return a.reshape(B, src.size)
        self._fail("NS410", name, f"has shape {_shape(a.shape)}", self._expected(src))

    def _expected(self, src) -> tuple[str, ...]:
        declared = tuple(src.shape) or (src.size,)
        forms = [_shape(declared)] + ([_shape((src.size,))] if declared != (src.size,) else [])
        if self.batch is not None:
            forms += [_shape((self.batch, *f)) for f in ([declared] + ([(src.size,)] if len(declared) > 1 else []))]
        return (f"expected shape {' or '.join(forms)} (declared as host: "
                f"{list(src.shape) if src.shape else src.size})",)

    def _fail(self, code: str, name: str, what: str, notes: tuple[str, ...]):
        src = self.sources[name]
        raise HostInputError([Diagnostic(code, f"host input '{name}' {what}", src.loc, src.path, notes)])


def _shape(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")"


def initial_voltages(n: int, seed: int, stream: int, k: int) -> np.ndarray:
    """U(0, 1) initial voltages of the k-th ensemble (seeds.RESET_ENSEMBLES) or layer (seeds.RESET_LAYERS)
    after reset(seed)."""
    rng = seeds.rng(seed, stream, k)
    return rng.uniform(0.0, 1.0, size=n)


def run_steps(duration, dt: float, budget: int | None = None) -> int:
    """The steps of ``sim.run(duration)``: NS406 unless ``duration`` is a real number of seconds, finite, >= 0
    and at most ``budget`` steps (default: :class:`nspec.budget.Budget`'s)."""
    from ..budget import Budget

    budget = Budget.default().steps if budget is None else budget
    ok = isinstance(duration, (int, float, np.integer, np.floating)) and not isinstance(duration, bool)
    steps = duration / dt if ok else math.nan
    if ok and math.isfinite(steps) and 0 <= steps and round(steps) <= budget:
        return int(round(steps))
    what = f"{duration!r}" if not ok else f"{float(duration):g} s"
    why = ("is not a finite number of seconds >= 0" if not (ok and math.isfinite(steps) and steps >= 0)
           else f"is {steps:.3g} steps of dt = {dt:g} s; the step budget is {budget:,}")
    raise NSpecError([Diagnostic("NS406", f"run({what}): the duration {why}", notes=(
        "run for a finite time of at most the step budget; raise it with $NSPEC_MAX_STEPS",))])


def check_seed(seed) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 63:
        raise ValueError(f"reset(seed=...) takes an integer from 0 to 2**63 - 1 or None, not {seed!r}")
    return int(seed)


class SimulatorBase:
    """The API every target's simulator shares; see the module docstring."""

    _closed = False
    max_steps: int | None = None  # the step budget of run(); None: $NSPEC_MAX_STEPS, else 10 million

    def _init_api(self, dt: float, probe_shapes: dict[str, tuple[int, ...]], host_sources,
                  batch: int | None = None, probe_ops=()) -> None:
        """``probe_shapes``: each probe's recorded shape with no steps (steps on axis 0, or 1 with a batch);
        ``probe_ops``: the graph's Probe ops, for their ``sample_every``."""
        self.dt = dt
        self._closed = False  # an instance attribute: step() reads it every call
        self._inputs = HostInputs(host_sources, batch)
        every = {p.name.removeprefix("probe:"): p.sample_every for p in probe_ops if p.sample_every}
        self._data = SimData(probe_shapes, 0 if batch is None else 1, self._flush_steps, every, dt)
        self._step_axis = 0 if batch is None else 1
        self._pending: list[dict] = []  # step() records not yet in the data
        self._pending_first = 0  # the step before the first pending one

    # -- the API -------------------------------------------------------------------
    @property
    def sample_every(self) -> dict[str, int]:
        """Probe name -> its sample_every in steps, for the probes that have one."""
        return dict(self._data.every)

    @property
    def data(self) -> SimData:
        """Probe name -> every sample since the last reset ('t' included)."""
        self._check_open()
        return self._data

    def trange(self) -> np.ndarray:
        """The time of every recorded step since the last reset (a probe with sample_every: '<probe>.t')."""
        return self.data["t"]

    def run(self, duration: float, inputs: dict | None = None, progress: bool = False) -> dict[str, np.ndarray]:
        """Run for ``duration`` seconds with constant host inputs; returns this run's probes and 't' (copies:
        ``sim.data`` keeps its own). A duration that is not a finite number of seconds >= 0, or that is more steps
        than the step budget ($NSPEC_MAX_STEPS, else 10 million), is NS406."""
        self._check_open()
        steps = run_steps(duration, self.dt, self.max_steps)
        if inputs:
            self._set_inputs(self._inputs.check(inputs))
        self._flush_steps()
        out = self._data.sample(self._run_steps(steps, progress))
        self._data.append(out, sampled=True)
        return {name: np.array(a) for name, a in out.items()}

    def step(self, inputs: dict | None = None) -> dict[str, np.ndarray]:
        """Advance one dt with the given host values; returns every output and actuator by name."""
        if self._closed:
            self._check_open()
        if inputs:
            self._set_inputs(self._inputs.check(inputs))
        return self._step()

    def weights(self, connection: str) -> np.ndarray:
        """The matrix a connection applies now (see the module docstring), a copy."""
        self._check_open()
        return self._weights(self._connection(connection))

    def learned(self) -> dict[str, np.ndarray]:
        """Every PES-learned connection's decoders now (out, n_pre), by connection name: what
        ``nspec run --save-learned`` writes, and what a connection's ``decoders: {file, key}`` starts
        from. A batch of one copy gives that copy's; a larger batch keeps its leading copy axis."""
        from ..ir import Connection

        self._check_open()
        out = {}
        for c in self._graph.of_type(Connection):
            if c.learned and ":" not in c.name:
                w = self._weights(c)
                out[c.name] = w[0] if w.ndim == 3 and w.shape[0] == 1 else w
        return out

    def _connection(self, name: str):
        """The graph's Connection called ``name``, or the only one from pre to post for ``"pre->post"``."""
        from ..ir import Connection

        conns = {c.name: c for c in self._graph.of_type(Connection) if ":" not in c.name}  # not nspec's own
        if name in conns:
            return conns[name]
        if isinstance(name, str) and "->" in name:
            pre, post = (part.strip() for part in name.split("->", 1))
            hits = [c for c in conns.values() if c.pre == pre and c.post == post]
            if len(hits) == 1:
                return hits[0]
            if hits:
                raise UnknownConnection([Diagnostic("NS428", f"{len(hits)} connections go from '{pre}' to '{post}'",
                                                    notes=("name one: " + ", ".join(c.name for c in hits),))])
        raise UnknownConnection([Diagnostic("NS428", f"no connection '{name}' in this network", notes=(
            "connections: " + (", ".join(f"{c.name} ({c.pre}->{c.post})" for c in conns.values()) or "none"),
            "a connection that no probe or output depends on is pruned when the network is built"))])

    @staticmethod
    def _built_weights(c) -> np.ndarray:
        """What a connection applies as built: full weights, transform @ decoders, or the transform."""
        if c.weights is not None:
            return np.array(c.weights, dtype=float)
        out = len(c.post_index) if c.post_index is not None else c.post_size
        T = np.asarray(c.transform, dtype=float) if c.transform is not None else np.eye(out, c.mid_size)
        return T @ np.asarray(c.decoders, dtype=float) if c.from_ensemble else T.copy()

    def _weights(self, c) -> np.ndarray:
        raise NSpecError([Diagnostic("NS427", f"the weights of '{c.name}' cannot be read from this simulator",
                                     c.loc, c.path, ("read them from a cpu or torch simulator",))])

    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0 and the built state; recorded data cleared. A seed redraws the initial voltages."""
        self._check_open()
        self._reset(check_seed(seed))
        self._pending.clear()
        self._pending_first = 0
        self._data.clear()

    def close(self) -> None:
        """Free what the simulator holds; using it afterwards raises SimulatorClosed."""
        if not self._closed:
            self._free()
            self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        self._check_open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- for the targets -------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            parts = type(self).__module__.split(".")
            what = parts[2] if len(parts) > 2 and parts[:2] == ["nspec", "targets"] else type(self).__name__
            raise SimulatorClosed(f"this {what} simulator is closed; make a new one with art.simulator()")

    def _record_step(self, values: dict) -> None:
        """Keep one step()'s probe values (copies) for the data."""
        if not self._pending:
            self._pending_first = self.n_steps - 1
        self._pending.append(values)
        if len(self._pending) >= STEP_ROWS:
            self._flush_steps()

    def _flush_steps(self) -> None:
        if not self._pending:
            return
        rows, first = self._pending, self._pending_first
        self._pending = []
        chunk = {name: self._stack([r[name] for r in rows]) for name in rows[0]}
        chunk["t"] = np.arange(first + 1, first + len(rows) + 1) * self.dt
        self._data.append(chunk)

    def _stack(self, rows: list) -> np.ndarray:
        return np.stack(rows, axis=self._step_axis)

    def _free(self) -> None:
        pass
