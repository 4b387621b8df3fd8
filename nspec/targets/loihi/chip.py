"""The chip IR: what the loihi target puts on the chip, as typed, frozen objects.

One :class:`Chip` lives in ``graph.meta["loihi.chip"]``; each loihi pass fills
in its part (``dataclasses.replace``), and the pass driver verifies it
(:mod:`.verify`) and prints it (``--print-after-each``) after every pass:

  loihi_split     profile, partition
  loihi_groups    groups, inputs, float tables, readouts
  loihi_blocks    blocks (spans of compartments)
  loihi_quantise  block formats, synapse tables, learning (float tables dropped)
  loihi_allocate  placement

Numbering. Compartments: the groups in order, group g holding
``g.offset .. g.offset + g.n - 1``. Spike sources: every compartment, then the
host inputs' generators from each input's ``offset`` (on/off inputs first, then
the spikes of host layer neurons). A table's ``pre`` names a
group (``pre_kind == "group"``) or an input (``"input"``); its columns are the
pre's compartments or generators in order.

Like the graph's ops, objects hold fields only (tuples, read-only arrays);
sizes that follow from fields are properties. The serializer stores them in
the artifact (registered by class name in :data:`nspec.ir.serialize.VALUE_TYPES`).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ...diagnostics import Diagnostic, NSpecError
from ...ir import serialize
from . import profile as profiles
from .profile import RESOURCES

TYPES: list[type] = []


def chip_type(cls):
    """Frozen, slotted, keyword-only; registered for the artifact serializer."""
    cls = dataclasses.dataclass(frozen=True, slots=True, kw_only=True, eq=False)(cls)
    if cls.__name__ in serialize.VALUE_TYPES:  # a second class of one name would decode as the first
        raise TypeError(f"chip IR type {cls.__name__} is defined twice")
    serialize.VALUE_TYPES[cls.__name__] = cls
    TYPES.append(cls)
    return cls


@chip_type
class OnHost:
    """An object the chip could hold that runs on the host: an ensemble, a layer stack, or the input
    projection of a chip ensemble (``what``), with the reason; ``forced``: named in ``on_host``."""

    name: str
    path: str
    what: str  # "ensemble", "layers" (a whole stack), "layer" (``stack.layerI``) or "projection"
    reason: str
    forced: bool


@chip_type
class Partition:
    """Where each object runs (pass ``loihi_split``, :mod:`.split`). On chip: the ensembles the chip can run and
    the connections between them; the rest on the host, ``moved`` saying why for each object that could
    have been on the chip.

    Interface connections: host -> chip (sent as on/off spikes), chip -> host (read
    out of non-spiking compartments), chip -> chip (decode neurons or full weights).
    ``projected``: chip ensembles whose input projection the host computes (their
    host -> chip connections are summed, filtered and projected on the host, and
    sent as one spike input of dimensions + 1).
    """

    chip: tuple[str, ...]  # ensembles
    host: tuple[str, ...]  # ops run by the cpu engine
    host_to_chip: tuple[str, ...]
    chip_to_host: tuple[str, ...]
    chip_to_chip: tuple[str, ...]
    chip_probes: tuple[str, ...]  # spikes / voltage of chip ensembles
    learning: tuple[str, ...]  # PES ops run on chip
    projected: tuple[str, ...] = ()
    moved: tuple[OnHost, ...] = ()
    # connections into a chip ensemble with a synapse other than its block's: through relay compartments
    relayed: tuple[str, ...] = ()
    # layer ops of stacks on chip (the rest of each stack runs on the host, before them: :mod:`.layers`)
    layers: tuple[str, ...] = ()


@chip_type
class Group:
    """n compartments with one configuration (kernels.compartments gives the integer step).

      u <- u (4095 - du) / 4096 + input,   v <- v (4096 - dv) / 4096 + u + bias,  v >= vmin
      spiking: v > vth fires, resets v to 0 and holds it for ref steps; else u is read out.

    kind: ``ensemble`` (a chip ensemble), ``decode`` (the 2 K d on/off decode neurons
    of a chip -> chip connection ``source``), ``readout`` (the d non-spiking
    compartments of a chip -> host connection ``source``, or of a chip layer stack's
    output), ``layer`` (the neurons of a layer of a stack, ``source`` its LayerNeuron op). Float model: current
    J = bias + sum_tables W a with threshold 1; cs = c / vth, the current scale of
    its blocks (:mod:`.fixed`); max_rate (Hz) bounds its spikes (None: readouts).
    """

    name: str
    kind: str
    source: str  # the graph op it implements
    n: int
    offset: int
    du: int
    dv: int
    ref: int
    vmin: int
    spiking: bool
    cs: float
    tau: float | None  # input synapse (s); None: one step
    bias: np.ndarray  # (n,) float model
    max_rate: np.ndarray | None = None  # (n,)


@chip_type
class SpikeInput:
    """2 d host spike generators of a host -> chip connection: for y in dimension i,
    on/off pairs fire at rate rho (1 +- y inv_radius) Hz, rho = ``rate``."""

    name: str
    conn: str
    dims: int
    n: int  # 2 dims
    rate: float
    inv_radius: float
    offset: int  # first spike source
    # a projected ensemble's input (``conn`` is then the ensemble): the host sends
    # to_sphere(y, means, scales) (nspec.nef.projection) of its summed input y
    means: np.ndarray | None = None
    scales: np.ndarray | None = None
    # spikes of host neurons (a host layer of a stack, signal ``conn``): n = dims sources, each firing when
    # its neuron spiked on the host this step (no on/off coding, no rate)
    spikes: bool = False


@chip_type
class FloatLearning:
    """What the quantiser needs of a PES op on a decode or readout table (see pass loihi_groups).

    Pre trace: x <- a2 x + imp per spike, every trace_every steps; q trace units per Hz.
    rho, err_row: per post row, its error scale and the error dimension it learns from.
    """

    pes: str
    error: str  # the error signal
    error_index: tuple[int, ...] | None
    rho: np.ndarray  # (rows,)
    err_row: np.ndarray  # (rows,) int64
    a2: float
    imp: int
    q: float
    range: float
    kappa: float  # learning rate
    n_pre: int
    w_est: float  # size of the decoders the learned weights may reach
    error_scale: float


@chip_type
class FloatTable:
    """W (post.n, pre columns) in current per Hz of pre activity, before block splitting and fixed point."""

    name: str
    conn: str
    pre: str
    pre_kind: str  # "group" or "input"
    post: str  # group
    W: np.ndarray
    learned: FloatLearning | None = None


@chip_type
class FloatConvTable:
    """A convolution with shared weights from ``pre`` (an image in_shape (H, W, C), channels last) into
    ``post`` (out_shape (OH, OW, F)): row (i OW + j) F + f takes, in current per Hz of pre activity,

      sum_{p, q, c} K[p, q, c, f] a[i sh + p - top, j sw + q - left, c]   (outside the image: nothing)

    The kernel is stored once (Loihi's population axons: one axon a pre pixel, its channel the atom),
    not as a (post, pre) matrix; :mod:`.layers` expands it where a step or a count needs it."""

    name: str
    conn: str
    pre: str
    pre_kind: str
    post: str
    kernel: np.ndarray  # (kh, kw, C, F)
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    strides: tuple[int, int]
    pads: tuple[int, int, int, int]  # top, bottom, left, right
    learned: None = None


@chip_type
class Readout:
    """The host reads y = u / S (+ offset) of ``group`` (S its block's scale) into source ``source`` (size values)."""

    conn: str  # the connection, or the layer stack whose output the host reads
    group: str
    source: str
    size: int
    offset: np.ndarray | None = None  # added on the host (the bias of a stack's linear readout)


@chip_type
class Block:
    """Compartments ``lo .. hi - 1`` of ``group``: what one core holds of it.

    After quantisation (``scale`` set): every current is multiplied by scale = vth cs;
    a spiking block has threshold vth = vth_mant 2^vth_exp and integer biases
    bias_mant 2^bias_exp; a readout block has no threshold (its host value is u / scale).
    """

    name: str  # group[index]
    group: str
    index: int
    lo: int
    hi: int
    scale: float | None = None
    vth: int | None = None
    vth_mant: int | None = None
    bias_mant: np.ndarray | None = None  # (hi - lo,) int32
    bias_exp: int | None = None


@chip_type
class SynapseTable:
    """Weights from every column of ``pre`` into ``block`` (rows lo .. hi - 1 of ``post``).

    A spike of column k adds w[r, k] 2^(7 + exp[k]) to row r's accumulator; exp has
    shape () (one exponent for the table; always so when learned) or (columns,)
    (one synapse format per pre axon). |w| <= the profile's weight mantissa.
    """

    name: str
    conn: str
    pre: str
    pre_kind: str
    post: str
    block: str
    lo: int
    hi: int
    exp: np.ndarray  # int64
    w: np.ndarray  # (hi - lo, columns) int16
    learned: bool


@chip_type
class ConvSynapseTable:
    """Rows lo .. hi - 1 of a shared-weight convolution (a :class:`FloatConvTable`) on ``block``.

    A spike of pre (y, x, c) adds kernel[p, q, c, f] 2^(7 + exp) to row (i OW + j) F + f of every output
    (i, j) whose window holds (y, x) at offset (p, q); one exponent. |kernel| <= the weight mantissa."""

    name: str
    conn: str
    pre: str
    pre_kind: str
    post: str
    block: str
    lo: int
    hi: int
    exp: np.ndarray  # int64, shape ()
    kernel: np.ndarray  # (kh, kw, C, F) int16
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]
    strides: tuple[int, int]
    pads: tuple[int, int, int, int]
    learned: bool = False


@chip_type
class Learning:
    """On-chip PES of a learned table: per row the update factor F and error dimension err_row.

    The host sends the error (scaled by error_scale, clipped); traces follow FloatLearning's a2, imp.
    """

    pes: str
    table: str
    error: str
    error_scale: float
    error_index: tuple[int, ...] | None
    err_row: np.ndarray
    F: np.ndarray
    a2: float
    imp: int
    q: float


@chip_type
class Resources:
    """Per-core resource use or capacity (the profile's RESOURCES, all additive per block)."""

    compartments: int
    input_axons: int
    output_axons: int
    synapse_words: int
    compartment_configs: int
    threshold_configs: int
    synapse_configs: int
    trace_configs: int


if tuple(f.name for f in dataclasses.fields(Resources)) != RESOURCES:  # the report's columns are the fields
    raise TypeError("Resources' fields and RESOURCES differ")


@chip_type
class Core:
    """Core ``core`` of chip ``chip`` (global core index = chip cores_per_chip + core) and its blocks."""

    chip: int
    core: int
    blocks: tuple[str, ...]
    use: Resources


@chip_type
class Placement:
    """Blocks on cores: every block on exactly one core, every core within capacity."""

    allocator: str
    status: str
    lower_bound: int  # cores
    n_chips: int
    capacity: Resources
    block_use: tuple[Resources, ...]  # in block order
    cores: tuple[Core, ...]

    @property
    def n_cores(self) -> int:
        return len(self.cores)


@chip_type
class Chip:
    """Everything on the chip and at its interface (module docstring: which pass fills what)."""

    dt: float
    passes: tuple[str, ...]  # the passes that filled it, in order
    profile: str  # its name
    profile_data: str  # the checked profile file, as JSON
    partition: Partition
    groups: tuple[Group, ...] = ()
    inputs: tuple[SpikeInput, ...] = ()
    tables: tuple[FloatTable | FloatConvTable, ...] = ()
    readouts: tuple[Readout, ...] = ()
    blocks: tuple[Block, ...] = ()
    synapses: tuple[SynapseTable | ConvSynapseTable, ...] = ()
    learning: tuple[Learning, ...] = ()
    placement: Placement | None = None

    @property
    def n_compartments(self) -> int:
        return sum(g.n for g in self.groups)

    @property
    def n_sources(self) -> int:
        return self.n_compartments + sum(i.n for i in self.inputs)


KEY = "loihi.chip"


def get(graph) -> Chip | None:
    return graph.meta_dict().get(KEY)


def put(graph, chip: Chip, by: str):
    """The graph with ``chip`` as its chip IR, filled by pass ``by``."""
    chip = dataclasses.replace(chip, passes=tuple(p for p in chip.passes if p != by) + (by,))
    return dataclasses.replace(graph, meta=tuple((k, v) for k, v in graph.meta if k != KEY) + ((KEY, chip),))


def require(graph, by: str, needs: str, source: dict | None = None) -> Chip:
    """The graph's chip IR, which pass ``by`` needs filled by pass ``needs``; else NS310 (a custom pipeline)."""
    chip = get(graph)
    if not isinstance(chip, Chip) or needs not in chip.passes:
        raise NSpecError([Diagnostic("NS310", f"pass '{by}' needs pass '{needs}' before it", notes=(
            "the loihi passes run in the order loihi_split, loihi_neurons, nef_build, loihi_groups, loihi_blocks, "
            "loihi_quantise, loihi_allocate",))], source or {})
    return chip


def profile_of(chip: Chip) -> profiles.Profile:
    """The hardware profile the chip was built for (checked again: an artifact is untrusted)."""
    return profiles.from_data(json.loads(chip.profile_data))


def profile_json(prof: profiles.Profile) -> str:
    return json.dumps(prof.data)


def frozen(a, dtype=None) -> np.ndarray:
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


def resources(d: dict[str, int]) -> Resources:
    return Resources(**{r: int(d[r]) for r in RESOURCES})
