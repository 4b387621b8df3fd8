"""Reading an artifact directory as untrusted input.

An artifact may have been copied, tampered with or truncated, so everything in
it is checked before use, and every failure is one NS302 diagnostic naming the
file and the key:

- only regular files directly inside the directory are read (no symlinks, no
  paths that leave it), each with a size cap checked before reading;
- ``manifest.json`` is parsed with a bound on nesting, then validated by the
  pydantic :class:`Manifest` (types of every key, a known target, finite dt);
- ``params.npz``: each member's ``.npy`` header (shape, dtype) is read and
  checked before anything is decompressed; the arrays are then checked, field
  by field, against the graph that names them (nspec.ir.serialize) and the IR
  verifier (shapes against the sizes they connect).
"""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from .diagnostics import Diagnostic, NSpecError

MAX_MANIFEST_BYTES = 64 << 20
MAX_PARAMS_BYTES = 2 << 30  # uncompressed, summed over the members, from their headers
MAX_JSON_DEPTH = 200
NOTE = "compile the spec again"


def problem(directory: Path, file: str, message: str, key: str | None = None,
            note: str = "compile the spec again", code: str = "NS302") -> NSpecError:
    """The error (NS302: artifact) for ``file`` in ``directory`` (``key``: the bad entry)."""
    where = f"{directory / file}" + (f": {key}" if key else "")
    return NSpecError([Diagnostic(code, f"{where}: {message}", path=key, notes=(note,) if note else ())])


class RobotEntry(BaseModel):
    model_config = ConfigDict(extra="ignore", strict=True)
    mjcf: str
    block: dict[str, Any]
    seed: int = 0


class Manifest(BaseModel):
    """The keys of manifest.json that nspec reads back (others are ignored)."""

    model_config = ConfigDict(extra="ignore", strict=True)
    format_version: int
    nspec_version: str = "unknown"
    name: str
    target: str
    options: dict[str, Any] = {}
    dt: float
    seed: int = 0
    spec: str | None = None
    spec_sha256: str | None = None
    io: dict[str, Any] = {}
    capabilities_used: dict[str, Any] = {}
    graph: dict[str, Any]
    robot: RobotEntry | None = None

    @field_validator("target")
    @classmethod
    def _known_target(cls, v: str) -> str:
        from .targets import TARGETS

        if v not in TARGETS:
            raise ValueError(f"unknown target {v[:40]!r}; known: {', '.join(TARGETS)}")
        return v

    @field_validator("dt")
    @classmethod
    def _finite_dt(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError("dt must be a finite number > 0")
        return v


def regular_file(directory: Path, name: str, max_bytes: int, code: str = "NS302", note: str = NOTE) -> Path:
    """``directory/name`` if it is a regular file inside ``directory`` (not a link) of at most max_bytes.

    Otherwise raises NSpecError with ``code`` (NS302 for artifacts, NS306 for results files).
    """
    path = directory / name
    try:
        st = os.lstat(path)
        inside = path.resolve().is_relative_to(directory.resolve())
    except OSError as e:
        raise problem(directory, name, f"cannot be read ({e.strerror or e})", note=note, code=code) from None
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISREG(st.st_mode) or not inside:
        raise problem(directory, name, f"is not a regular file inside {directory}", note=note, code=code)
    if st.st_size > max_bytes:
        raise problem(directory, name, f"is {st.st_size} bytes; the limit is {max_bytes}", note=note, code=code)
    return path


def _depth(value: Any) -> int:
    """Nesting depth of parsed JSON, without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def read_json(directory: Path, name: str, max_bytes: int = MAX_MANIFEST_BYTES, code: str = "NS302",
              note: str = NOTE) -> Any:
    """The JSON in ``directory/name`` (a regular file, size and nesting bounded); raises NSpecError."""
    from . import files

    path = regular_file(directory, name, max_bytes, code, note)
    deep = f"is nested deeper than {MAX_JSON_DEPTH} levels"
    try:
        data = json.loads(files.read_bytes(path, max_bytes).decode("utf-8"))  # never blocks on a swapped-in FIFO
    except files.FileProblem as e:
        raise problem(directory, name, e.message, note=note, code=code) from None
    except RecursionError:
        raise problem(directory, name, deep, note=note, code=code) from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise problem(directory, name, f"is not valid JSON ({str(e)[:80]})", note=note, code=code) from None
    if _depth(data) > MAX_JSON_DEPTH:
        raise problem(directory, name, deep, note=note, code=code)
    return data


def read_manifest(directory: Path) -> Manifest:
    from . import artifact
    from .schema.errors import data_path, dotted

    data = read_json(directory, "manifest.json")
    if not isinstance(data, dict):
        raise problem(directory, "manifest.json", f"holds a JSON {type(data).__name__}, not an object")
    version = data.get("format_version")
    if version != artifact.FORMAT_VERSION:
        raise problem(directory, "manifest.json", f"has artifact format {str(version)[:20]}; this nspec reads "
                      f"format {artifact.FORMAT_VERSION}: compile the spec again", "format_version")
    try:
        return Manifest.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        key = dotted(data_path(data, err["loc"])[0]) or None
        raise problem(directory, "manifest.json", err["msg"], key) from None


def read_params(directory: Path) -> dict[str, np.ndarray]:
    """The arrays of params.npz in their stored dtypes, headers and declared sizes checked before reading."""
    from . import files

    path = regular_file(directory, "params.npz", MAX_PARAMS_BYTES)
    try:
        return files.read_npz(path, MAX_PARAMS_BYTES, as_float=False)
    except files.FileProblem as e:
        raise NSpecError([Diagnostic("NS302", e.message, notes=(NOTE,))]) from None


def read_graph(directory: Path, manifest: Manifest):
    """The built graph of the manifest with the arrays of params.npz, checked against each other."""
    from .ir.serialize import DecodeError, graph_from_data
    from .ir.verify import VerifyError, verify

    from .targets import get as target

    target(manifest.target)  # registers the target's own IR types (its tables in graph.meta) with the decoder
    arrays = read_params(directory)
    try:
        graph = graph_from_data(manifest.graph, arrays)
        verify(graph)
    except DecodeError as e:
        raise problem(directory, "manifest.json", e.message, e.where) from None
    except VerifyError as e:
        raise problem(directory, "manifest.json", f"the graph does not fit its arrays: {e}", "graph") from None
    _check_functions(directory, graph)
    _check_built(directory, graph)
    return graph


NOISE_PARAMS = {"white_noise": ("std",), "band_limited": ("rms", "high", "period")}


def _check_noise(o, dt: float, bad) -> None:
    """A noise source's parameters: all there, positive and finite, a period that fits in memory."""
    from .noise import period_steps
    from .schema.check import MAX_PERIOD_STEPS

    p = dict(o.noise or ())
    for key in NOISE_PARAMS[o.source]:
        v = p.get(key)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0 < v < float("inf"):
            raise bad(o, "noise", f"a {o.source} source needs a positive {key}")
    if o.seed is None or not 0 <= o.seed < 2 ** 63:
        raise bad(o, "seed", "a noise source needs a seed from 0 to 2**63 - 1")
    if o.source == "band_limited" and period_steps(p["period"], dt) > MAX_PERIOD_STEPS + 2:
        raise bad(o, "noise", f"a period of more than {MAX_PERIOD_STEPS} steps")


def _check_built(directory: Path, graph) -> None:
    """A graph from an artifact is built (arrays present) and its physical constants make sense."""
    from . import ir

    def bad(o, field: str, message: str) -> NSpecError:
        return problem(directory, "manifest.json", message, f"graph.ops.{o.name}.{field}")

    if not graph.dt > 0:
        raise problem(directory, "manifest.json", "dt must be > 0", "graph.dt")
    for o in graph.ops:
        if isinstance(o, ir.Ensemble):
            if o.gain is None:
                raise bad(o, "gain", "the ensemble was never built")
            if not o.radius > 0:
                raise bad(o, "radius", "radius must be > 0")
            why = neuron_problem(o.neuron)
            if why:
                raise bad(o, "neuron", why)
        if isinstance(o, ir.Connection) and o.from_ensemble and o.decoders is None and o.weights is None:
            raise bad(o, "decoders", "a connection from an ensemble has neither decoders nor weights")
        if isinstance(o, ir.Source) and o.value is not None and o.value.size != o.size:
            raise bad(o, "value", f"{o.value.size} values for a source of size {o.size}")
        needs = {"constant": "value", "function": "function"}.get(o.source) if isinstance(o, ir.Source) else None
        if needs and getattr(o, needs) is None:
            raise bad(o, needs, f"a {o.source} source without its {needs}")
        if isinstance(o, ir.Source) and o.source in NOISE_PARAMS:
            _check_noise(o, graph.dt, bad)
        if isinstance(o, ir.Probe) and o.sample_every is not None and not 1 <= o.sample_every < 2 ** 62:
            raise bad(o, "sample_every", "sample_every must be a whole number of steps, at least 1")
        for field in ("synapse", "pre_synapse"):
            tau = getattr(o, field, None)  # an ir.Synapse (another kind) is checked by the verifier
            if tau is not None and not isinstance(tau, ir.Synapse) and not tau > 0:
                raise bad(o, field, "a synapse time constant must be > 0 (or null)")


def _check_functions(directory: Path, graph) -> None:
    """Every function string parses in the expression language and gives the width its op declares."""
    from . import expr, ir

    params = {name: 1 for name, _ in graph.params}
    for o in graph.ops:
        text = getattr(o, "function", None)
        if text is None:
            continue
        if isinstance(o, ir.Connection):
            widths, out = {"x": len(o.pre_index) if o.pre_index is not None else o.pre_size}, o.mid_size
        elif isinstance(o, ir.Node):
            widths, out = {"x": o.size_in, "t": 1}, o.size_out
        else:
            widths, out = {"t": 1}, getattr(o, "size", None)
        try:
            f = expr.parse(text, set(widths) | set(params))
            width = f.output_size({**widths, **params})
        except expr.ExprError as e:
            raise problem(directory, "manifest.json", f"{e.code} {e.message}", f"graph.ops.{o.name}.function") from None
        if out is not None and width not in (1, out) and not (isinstance(o, ir.Connection) and o.from_ensemble):
            raise problem(directory, "manifest.json", f"the function gives {width} values, the op declares {out}",
                          f"graph.ops.{o.name}.function")


def read_options(directory: Path, manifest: Manifest) -> dict[str, Any]:
    """The target options, checked by the spec's own model of them (extra keys are kept as they are)."""
    from .schema import models as m

    if manifest.target not in m.Targets.model_fields:
        raise problem(directory, "manifest.json", f"unknown target '{manifest.target}'", "target")
    model = m.Targets.model_fields[manifest.target].annotation
    known = {k: v for k, v in manifest.options.items() if k in model.model_fields}
    try:
        model.model_validate(known)
    except ValidationError as e:
        key = ".".join(["options", *(str(p) for p in e.errors()[0]["loc"])])
        raise problem(directory, "manifest.json", e.errors()[0]["msg"], key) from None
    return dict(manifest.options)


def neuron_problem(n) -> str | None:
    """Why an artifact's neuron cannot be run (unknown kind, a parameter out of its bounds), or None."""
    from .kinds.neurons import NEURONS

    if n.kind not in NEURONS:
        return f"unknown neuron kind '{n.kind}'; known: {', '.join(NEURONS)}"
    kind = NEURONS[n.kind]
    try:
        p = kind.params(dict(n.values))
    except KeyError as e:
        return str(e.args[0])
    bad = [f"{q.name} {p[q.name]:g}" for q in kind.parameters
           if not q.ok(p[q.name]) or (q.name.startswith("tau") and p[q.name] > 1e3)]
    if bad:
        return f"parameters out of range: {', '.join(bad)}"
    if "tau_rc" in p and p["tau_ref"] / p["tau_rc"] >= 700:
        return f"time constants tau_rc {p['tau_rc']:g}, tau_ref {p['tau_ref']:g} are out of range"
    return None

