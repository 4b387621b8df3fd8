"""Pydantic models that mirror the spec file, one class per kind of object.

Numeric fields accept a number or a string expression over ``params``
(``radius: "sqrt(2)"``, ``n_neurons: "4 * n"``); the expression is evaluated by
the safe expression language with only the params in scope.

Objects with several forms are told apart by their single key or by ``type``:
distributions (``{uniform: [lo, hi]}``, ``{sphere: scattered}``, a number, an
inline list, ``{file: enc.npy}``), inputs (``value`` / ``function`` / ``host``),
robot sensors (``joint`` / ``sensor`` / ``body`` / ``cameras``), neurons and
layers (``type``).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    WithJsonSchema,
    create_model,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .. import expr
from ..kinds.neurons import NEURONS
from ..kinds.synapses import SYNAPSES

NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")  # used with fullmatch ($ would allow a trailing newline)
REF_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)(\.neurons|\.layer[0-9]+)?\s*(?:\[(.*)\])?\s*$")

# Bounds that stop absurd sizes before anything is allocated.
MAX_NEURONS = 10_000_000
MAX_DIMENSIONS = 100_000


# --------------------------------------------------------------------------- numbers


FINITE_NOTE = "numbers in a spec must be finite, with magnitude below 1.8e308"


def finite(value: float | int) -> float | None:
    """``value`` as a float if it is a finite number in float range, else None (no OverflowError)."""
    try:
        out = float(value)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


def _number(value: Any, info: ValidationInfo) -> Any:
    """A number, or an expression over params evaluated to one; inf, NaN and huge integers are NS218."""
    if isinstance(value, bool):
        raise PydanticCustomError("NS112", "expected a number, got a boolean")
    if isinstance(value, (int, float)) and finite(value) is None:
        digits = int(value.bit_length() * math.log10(2)) + 1 if isinstance(value, int) else 0
        shown = str(value) if isinstance(value, float) else f"an integer of about {digits} digits"
        raise PydanticCustomError("NS218", f"{shown} is not finite", {"notes": [FINITE_NOTE]})
    if isinstance(value, str):
        params = (info.context or {}).get("params", {})
        try:
            out = expr.constant(value, params)
        except expr.ExprError as e:
            code = "NS216" if e.code == "NS232" else e.code
            raise PydanticCustomError(code, e.message, {"offset": e.offset, "notes": e.notes})
        if not isinstance(out, float):
            raise PydanticCustomError("NS112", "expected a single number, the expression gives a vector")
        if not math.isfinite(out):
            text = value if len(value) <= 40 else value[:37] + "..."
            raise PydanticCustomError("NS218", f"'{text}' evaluates to {out}, which is not finite",
                                      {"notes": [FINITE_NOTE]})
        return out
    return value


def _integer(value: Any, info: ValidationInfo) -> Any:
    """An integer (or an integral number or expression); beyond the 64-bit range is NS221."""
    value = _number(value, info)
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        value = int(value)
    if isinstance(value, int) and not -2**63 <= value < 2**63:
        raise PydanticCustomError("NS221", f"{float(value):g} is beyond the range of 64-bit integers",
                                  {"notes": ["integers in a spec lie between -2**63 and 2**63 - 1"]})
    return value


def _schema(kind: str, **bounds: float) -> WithJsonSchema:
    """JSON Schema of a numeric field: the number itself or an expression string over params."""
    expr_string = {"type": "string", "description": "an expression over params, e.g. \"2 * k_p\""}
    return WithJsonSchema({"anyOf": [{"type": kind, **bounds}, expr_string]})


Number = Annotated[float, BeforeValidator(_number), _schema("number")]
Int = Annotated[int, BeforeValidator(_integer), _schema("integer")]
PosInt = Annotated[int, BeforeValidator(_integer), Field(gt=0), _schema("integer", exclusiveMinimum=0)]
Positive = Annotated[float, BeforeValidator(_number), Field(gt=0), _schema("number", exclusiveMinimum=0)]
NonNegative = Annotated[float, BeforeValidator(_number), Field(ge=0), _schema("number", minimum=0)]
# a neuron's voltage floor: a finite number below the threshold 1, or null (no floor)
Floor = Optional[Annotated[float, BeforeValidator(_number), Field(lt=1), _schema("number", exclusiveMaximum=1)]]


def _rectangular(rows: list[list[float]]) -> list[list[float]]:
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        first = len(rows[0])
        bad = next(i for i, r in enumerate(rows) if len(r) != first)
        raise PydanticCustomError("NS204", f"row {bad} has {len(rows[bad])} values, row 0 has {first}: "
                                  "the rows of a matrix must have the same length")
    return rows


Vector = list[Number]
Matrix = Annotated[list[list[Number]], AfterValidator(_rectangular)]

RESERVED = frozenset({"t", "x", *expr.CONSTANTS, *expr.FUNCTIONS})


def _param_name(name: str) -> str:
    """A param named t, x, pi, e or a function would silently shadow it in every expression."""
    if name in RESERVED:
        raise PydanticCustomError("NS220", f"param '{name}' shadows a reserved name", {"notes": [
            "reserved: t (time), x (the decoded input), pi, e and the function names "
            + ", ".join(sorted(expr.FUNCTIONS)), "rename the param"]})
    return name


ParamName = Annotated[str, AfterValidator(_param_name)]


def parse_ref(text: str) -> tuple[str, Any]:
    """Split ``name[index]`` (or ``name.neurons[index]``) into (name, index); index is None, an int, a
    slice or a list of ints. :func:`is_neurons` tells the two forms apart."""
    m = REF_RE.match(text)
    if not m:
        raise ValueError(f"'{text}' is not a name, name[index], name.neurons, name.neurons[index] or "
                         "stack.layerN[index]")
    name, inner = m.group(1), m.group(3)
    if inner is None:
        return name, None
    inner = inner.strip()
    try:
        if ":" in inner:
            parts = [p.strip() for p in inner.split(":")]
            if len(parts) > 3:
                raise ValueError
            nums = [int(p) if p else None for p in parts]
            return name, slice(*nums)
        if "," in inner:
            return name, [int(p) for p in inner.split(",")]
        return name, int(inner)
    except ValueError:
        raise ValueError(f"'[{inner}]' is not an index, a slice like [1:3] or a list like [0, 2]") from None


def is_neurons(text: str) -> bool:
    """Whether a reference names an ensemble's neurons (``a.neurons``, ``a.neurons[0:10]``), as Nengo's
    ``ens.neurons``: its activities as a source, its neurons' input currents as a destination."""
    m = REF_RE.match(text)
    return bool(m and m.group(2) == ".neurons")


def layer_of(text: str) -> int | None:
    """The layer index of a reference to a hidden layer of a stack (``net.layer1``, ``net.layer1[0:4]``): the
    layer's output, as a probe reads it; None for any other reference."""
    m = REF_RE.match(text)
    return int(m.group(2)[len(".layer"):]) if m and m.group(2) and m.group(2).startswith(".layer") else None


def _check_ref(value: Any) -> Any:
    if isinstance(value, str):
        try:
            parse_ref(value)
        except ValueError as e:
            raise PydanticCustomError("NS116", str(e))
    return value


Ref = Annotated[str, BeforeValidator(_check_ref)]


class Base(BaseModel):
    """Common config: frozen, unknown keys are an NS110 error with a did-you-mean, inf and NaN are NS218."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _unknown_keys(cls, data: Any) -> Any:
        if isinstance(data, dict) and cls.model_config.get("extra") == "forbid":
            allowed = {f.alias or n for n, f in cls.model_fields.items()}
            unknown = [k for k in data if k not in allowed]
            if unknown:
                raise PydanticCustomError(
                    "NS110", "unknown key '{key}'", {"key": unknown[0], "keys": unknown, "valid": sorted(allowed)}
                )
        return data


def _single_key(options: tuple[str, ...], scalar_tag: str | None = None, list_tag: str | None = None):
    """A discriminator for objects written as ``{kind: ...}`` with one key from options."""

    def pick(v: Any) -> str | None:
        if isinstance(v, BaseModel):
            return next(k for k in options if k in type(v).model_fields)
        if isinstance(v, dict):
            hits = [k for k in options if k in v]
            return hits[0] if len(hits) == 1 else None
        if isinstance(v, (int, float, str)) and not isinstance(v, bool):
            return scalar_tag
        if isinstance(v, list):
            return list_tag
        return None

    return pick


# --------------------------------------------------------------------------- neurons


def _neuron_model(kind) -> type[Base]:
    """The spec model of a neuron kind: ``type`` and its parameters with their defaults and bounds."""
    bound = {"positive": Positive, "nonnegative": NonNegative, "floor": Floor}
    fields = {q.name: (bound[q.low], Field(q.default, description=q.doc)) for q in kind.parameters}
    name = "".join(w.capitalize() for w in kind.name.split("_")) + "Neuron"
    return create_model(name, __base__=Base, __doc__=kind.summary, type=(Literal[kind.name], ...), **fields)


NEURON_MODELS: dict[str, type[Base]] = {k.name: _neuron_model(k) for k in NEURONS.values()}
NEURON_TYPES = tuple(NEURON_MODELS)


def _neuron_shorthand(v: Any) -> Any:
    return {"type": v} if isinstance(v, str) else v


Neuron = Annotated[
    Union[tuple(NEURON_MODELS.values())], Field(discriminator="type"), BeforeValidator(_neuron_shorthand)
]


# --------------------------------------------------------------------------- distributions


class Uniform(Base):
    uniform: tuple[Number, Number]


class Triangular(Base):
    triangular: tuple[Number, Number, Number]


class Choice(Base):
    choice: Annotated[list[Union[Number, Vector]], Field(min_length=1)]


class Sphere(Base):
    """Points on the surface of the unit hypersphere."""

    sphere: Literal["scattered", "random"] = "scattered"


class Ball(Base):
    """Points filling the unit ball."""

    ball: Literal["scattered", "random"] = "scattered"


class FileArray(Base):
    """An explicit array from a .npy file, or one key of a .npz file (path relative to the spec)."""

    file: str
    key: str | None = None


DIST_KEYS = ("uniform", "triangular", "choice", "sphere", "ball", "file")
Distribution = Annotated[
    Union[
        Annotated[Uniform, Tag("uniform")],
        Annotated[Triangular, Tag("triangular")],
        Annotated[Choice, Tag("choice")],
        Annotated[Sphere, Tag("sphere")],
        Annotated[Ball, Tag("ball")],
        Annotated[FileArray, Tag("file")],
        Annotated[Number, Tag("constant")],
        Annotated[Union[Vector, Matrix], Tag("array")],
    ],
    Discriminator(
        _single_key(DIST_KEYS, "constant", "array"),
        custom_error_type="NS211",
        custom_error_message="a distribution is one of {uniform: [lo, hi]}, {triangular: [left, mode, right]}, "
        "{choice: [...]}, {sphere: scattered|random}, {ball: scattered|random}, {file: path}, a number or a list",
    ),
]


class HypersphereProjection(Base):
    """Normalise (x - means) / scales to [-1, 1] and project D -> D+1 onto the unit sphere."""

    type: Literal["hypersphere"] = "hypersphere"
    means: Union[Number, Vector] = 0.0
    scales: Union[Number, Vector] = 1.0


# --------------------------------------------------------------------------- objects


def _bounded(limit: int):
    return Annotated[int, BeforeValidator(_integer), Field(gt=0, le=limit),
                     _schema("integer", exclusiveMinimum=0, maximum=limit)]


NeuronCount = _bounded(MAX_NEURONS)
Dimensions = _bounded(MAX_DIMENSIONS)


class Ensemble(Base):
    n_neurons: NeuronCount
    dimensions: Dimensions
    radius: Positive = 1.0
    neuron: Neuron = NEURON_MODELS["lif"](type="lif")
    max_rates: Distribution | None = None
    intercepts: Distribution | None = None
    encoders: Distribution | None = None
    eval_points: Distribution | None = None
    n_eval_points: PosInt | None = None
    input_projection: HypersphereProjection | None = None
    seed: Int | None = None


class ConstantInput(Base):
    """A constant value (number or vector)."""

    value: Union[Number, Vector]


class FunctionInput(Base):
    """A function of time ``t`` (and params), e.g. ``"sin(2*pi*t)"``."""

    function: str


class HostInput(Base):
    """A value supplied by the host program through ``step()``: a size or a shape."""

    host: Union[PosInt, Annotated[list[PosInt], Field(min_length=1, max_length=4)]]


class WhiteNoiseParams(Base):
    """Gaussian white noise: a new N(0, std^2) sample every step, std in the input's units."""

    dimensions: Dimensions = 1
    std: Positive = 1.0
    seed: Int | None = None  # absent: derived from the spec seed and the input's name


class WhiteNoiseInput(Base):
    white_noise: WhiteNoiseParams


class BandLimitedParams(Base):
    """A band-limited signal (Nengo's WhiteSignal): frequencies up to ``high`` Hz, RMS ``rms``, repeating
    every ``period`` seconds."""

    dimensions: Dimensions = 1
    rms: Positive = 0.5
    high: Positive
    period: Positive = 10.0
    seed: Int | None = None


class BandLimitedInput(Base):
    band_limited: BandLimitedParams


Input = Annotated[
    Union[
        Annotated[ConstantInput, Tag("value")],
        Annotated[FunctionInput, Tag("function")],
        Annotated[HostInput, Tag("host")],
        Annotated[WhiteNoiseInput, Tag("white_noise")],
        Annotated[BandLimitedInput, Tag("band_limited")],
    ],
    Discriminator(
        _single_key(("value", "function", "host", "white_noise", "band_limited")),
        custom_error_type="NS117",
        custom_error_message="an input is one of {value: ...}, {function: \"expr of t\"}, {host: size}, "
                             "{white_noise: {dimensions, std}} or {band_limited: {dimensions, rms, high}}",
    ),
]


class Node(Base):
    """A host-side node: passthrough (output = summed input), sum (of the components) or a function."""

    type: Literal["passthrough", "sum"] = "passthrough"
    dimensions: Dimensions
    function: str | None = None


class Output(Base):
    """A named value returned to the host by ``step()``."""

    dimensions: Dimensions


# --------------------------------------------------------------------------- synapses
# One model per registered synapse kind (nspec.kinds.synapses), made from its params:
# {kind: value} for a kind of one parameter, {kind: {param: value, ...}} otherwise.
# A number is a lowpass's tau; null is no synapse (same step).

SYNAPSE_PARAM_TYPES = {"positive": Positive, "coefficients": Annotated[list[Number], Field(min_length=1)]}


def synapse_kind(s: Any) -> tuple[str, dict] | None:
    """(kind, params) of a spec synapse value; None for null."""
    if s is None:
        return None
    if not isinstance(s, BaseModel):
        return "lowpass", {"tau": float(s)}
    (name,) = type(s).model_fields
    value = getattr(s, name)
    params = SYNAPSES[name].params
    return name, value.model_dump() if isinstance(value, BaseModel) else {params[0].name: value}


def _synapse_model(kind) -> type[Base]:
    title = kind.name.title().replace("_", "")
    if len(kind.params) == 1:
        value = SYNAPSE_PARAM_TYPES[kind.params[0].type]
    else:
        value = create_model(f"{title}Params", __base__=Base,
                             **{p.name: (SYNAPSE_PARAM_TYPES[p.type], ...) for p in kind.params})

    def check(self):
        for param, message, note in kind.check(synapse_kind(self)[1]):
            raise PydanticCustomError("NS256", f"{kind.name} synapse: {param}: {message}", {"notes": [note]})
        return self

    return create_model(title, __base__=Base, __validators__={"check": model_validator(mode="after")(check)},
                        **{kind.name: (value, ...)})


SYNAPSE_MODELS = {k.name: _synapse_model(k) for k in SYNAPSES.values()}
Lowpass = SYNAPSE_MODELS["lowpass"]
Synapse = Optional[Annotated[
    Union[tuple([Annotated[Positive, Tag("number")]]
                + [Annotated[M, Tag(name)] for name, M in SYNAPSE_MODELS.items()])],
    Discriminator(
        _single_key(tuple(SYNAPSE_MODELS), "number"),
        custom_error_type="NS255",
        custom_error_message="a synapse is a number (a lowpass's tau, seconds), null (same step) or one of "
        + ", ".join(f"{{{name}: ...}}" for name in SYNAPSE_MODELS),
    ),
]]


class Probe(Base):
    of: Ref
    kind: Literal["output", "spikes", "voltage", "input"] = "output"
    synapse: Synapse = None
    sample_every: Positive | None = None  # seconds, a whole number of steps: record every k-th step


class Solver(Base):
    type: Literal["lstsq"] = "lstsq"
    reg: NonNegative = 0.1
    weights: bool = False
    method: Literal["auto", "cholesky", "pcg", "lsqr"] = "auto"


class PES(Base):
    rule: Literal["pes"] = "pes"
    learning_rate: NonNegative = 1e-4
    error: Ref
    pre_synapse: Synapse = 0.005
    # The largest |value| the learned output must reach, in the output's units (the
    # error shares them). Fixed-point targets size the learned weights and the
    # error format for it (loihi); cpu and torch compute in floats and ignore it.
    range: Positive = 1.0


Transform = Union[Number, Vector, Matrix, FileArray]


class ConnectionLint(Base):
    """Per-connection settings for ``nspec lint``."""

    max_rmse: Positive | None = None  # warn when the predicted decoding error is above this


class Connection(Base):
    from_: Ref = Field(alias="from")
    to: Ref
    name: str | None = None
    transform: Transform | None = None
    function: str | None = None
    synapse: Synapse = 0.005
    solver: Solver = Solver()
    learning: PES | None = None
    # Start from these decoders (out, n_pre) instead of solving: an array saved by
    # `nspec run --save-learned` or sim.learned(), the transform folded in.
    decoders: FileArray | None = None
    lint: ConnectionLint | None = None


# --------------------------------------------------------------------------- layers

Pair = Union[PosInt, tuple[PosInt, PosInt]]


class LayerBase(Base):
    neuron: Neuron | None = None  # absent: the stack's neuron; null: linear
    bias: bool | None = None  # absent: the stack's setting


# Each layer kind's model is defined with its kind (nspec/kinds/layers/), extending
# LayerBase when the layer has weights and a neuron; the union is built from them.
from ..kinds.layers.base import load_kinds  # noqa: E402  (after LayerBase, which the kinds extend)

Layer = Annotated[Union[tuple(k.model for k in load_kinds().values())], Field(discriminator="type")]


class SampleData(Base):
    """Samples of a stack's input: array ``key`` of a .npz file (path relative to the spec), shaped
    (n, *input_shape) or (n, input size)."""

    file: str
    key: str = "x"


class Calibration(SampleData):
    """Per-layer scale_firing_rates from data (docs/calibration.md): each neuron layer's scale puts the
    ``percentile`` of its active units' activations on the data at ``rate`` Hz (default 0.4 / dt)."""

    percentile: Annotated[float, BeforeValidator(_number), Field(gt=0, le=100),
                          _schema("number", exclusiveMinimum=0, maximum=100)] = 99.9
    rate: Positive | None = None  # Hz; None: 0.4 / dt (400 Hz at dt = 1 ms)


class Calibrate(Base):
    calibrate: Calibration


class LayerLint(Base):
    """Per-stack settings for ``nspec lint``: samples of the stack's input for rules that need data (W115),
    else the calibration's; ``labels``: the key of their class labels in the same file (n integers)."""

    data: SampleData | None = None
    labels: str | None = None


# A number (every neuron layer), one number per neuron layer in stack order, or calibrated from data.
ScaleFiringRates = Union[Positive, Annotated[list[Positive], Field(min_length=1)], Calibrate]


class LayerStack(Base):
    """A Keras-like stack of layers fed by one source."""

    input: Ref
    input_shape: list[PosInt] | None = None
    weights: str | None = None
    weights_map: dict[str, str] | None = None  # the stack's array name (layer{i}.kernel) -> the file's name for it
    layout: Literal["channels_last", "channels_first"] = "channels_last"
    neuron: Neuron = NEURON_MODELS["relu"](type="relu")
    scale_firing_rates: ScaleFiringRates = 1.0
    bias: bool = True
    stack: Annotated[list[Layer], Field(min_length=1)]
    lint: LayerLint | None = None


# --------------------------------------------------------------------------- robot


class JointSensor(Base):
    joint: Union[str, Annotated[list[str], Field(min_length=1)]]
    quantity: Literal["qpos", "qvel"] = "qpos"


class MujocoSensor(Base):
    sensor: Union[str, Annotated[list[str], Field(min_length=1)]]
    dimensions: PosInt | None = None


class BodySensor(Base):
    body: str
    quantity: Literal["xpos", "xquat", "xvelp"] = "xpos"
    frame: str | None = None


class CameraSensor(Base):
    cameras: Annotated[list[str], Field(min_length=1)]
    size: tuple[PosInt, PosInt] = (32, 32)  # height, width of each camera
    # frames a second: rendered at network steps n where floor(n dt fps) changes, held between;
    # None renders every step. In (0, 1/dt] (NS260, checked against the spec's dt)
    fps: Number | None = None


Sensor = Annotated[
    Union[
        Annotated[JointSensor, Tag("joint")],
        Annotated[MujocoSensor, Tag("sensor")],
        Annotated[BodySensor, Tag("body")],
        Annotated[CameraSensor, Tag("cameras")],
    ],
    Discriminator(
        _single_key(("joint", "sensor", "body", "cameras")),
        custom_error_type="NS117",
        custom_error_message="a sensor is one of {joint: ...}, {sensor: ...}, {body: ...} or {cameras: [...]}",
    ),
]


class Actuator(Base):
    actuator: Union[str, Annotated[list[str], Field(min_length=1)]]


class Plugin(Base):
    """A registered task or host controller, by name, with its parameters."""

    model_config = ConfigDict(extra="allow", frozen=True)
    type: str


class Robot(Base):
    mjcf: str
    substeps: PosInt = 1
    task: Plugin | None = None
    controller: Plugin | None = None
    sensors: dict[str, Sensor] = {}
    actuators: dict[str, Actuator] = {}


# --------------------------------------------------------------------------- targets


class CpuOptions(Base):
    dtype: Literal["float64", "float32"] = "float64"


class TorchOptions(Base):
    dtype: Literal["float32", "float64"] = "float32"
    device: str = "cpu"
    batch: PosInt = 1
    layer_mode: Literal["spiking", "rate"] = "spiking"  # layers as spiking neurons or as their rate curves
    compile: bool = False  # the step compiled ahead of time once (AOTInductor) and cached
    threads: PosInt = 1  # torch's CPU threads while the step runs


class LoihiOptions(Base):
    profile: str = "loihi1"  # a shipped profile name or a path relative to the spec
    allocator: Literal["first_fit", "optimal"] = "first_fit"
    allocator_time_limit: Positive = 10.0  # seconds the optimal allocator may search
    chip_connections: Literal["decode_neurons", "weights"] = "decode_neurons"
    emulator_seed: Int | None = None  # the emulator's rounding streams (default: the spec's seed)
    on_host: tuple[str, ...] = ()  # ensembles, layer stacks or layers ("vision.layer0") to run on the host
    strict: bool = False  # an object the chip cannot run is an error (NS441), not moved to the host
    # a layer stack whose first layer is on the chip gets its input values as on/off spikes, clipped to +- this
    layer_input_range: Positive = 1.0


class RefOptions(Base):
    dtype: Literal["float64"] = "float64"  # the reference computes in float64 only


class Targets(Base):
    ref: RefOptions = RefOptions()
    cpu: CpuOptions = CpuOptions()
    torch: TorchOptions = TorchOptions()
    loihi: LoihiOptions = LoihiOptions()


class Spec(Base):
    """A whole nspec system."""

    nspec: Literal[1]
    name: str
    dt: Positive = 0.001
    seed: Int = 0
    params: dict[ParamName, Number] = {}
    inputs: dict[str, Input] = {}
    ensembles: dict[str, Ensemble] = {}
    nodes: dict[str, Node] = {}
    outputs: dict[str, Output] = {}
    layers: dict[str, LayerStack] = {}
    connections: list[Connection] = []
    probes: dict[str, Probe] = {}
    robot: Robot | None = None
    targets: Targets = Targets()


def json_schema() -> dict:
    """The JSON Schema of the format, for editors and CI (draft 2020-12)."""
    schema = Spec.model_json_schema()

    def visit(node: Any) -> Any:
        if isinstance(node, dict):
            node = {k: visit(v) for k, v in node.items()}
            mapping = node.get("discriminator", {}).get("mapping", {})
            if "lif" in mapping:  # neurons may also be written as a bare type name
                node = {"anyOf": [{"enum": list(NEURON_TYPES)}, node]}
            return node
        if isinstance(node, list):
            return [visit(v) for v in node]
        return node

    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "nspec spec", **visit(schema)}
