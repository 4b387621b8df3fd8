"""Layer stacks on the chip: which layers a core can run, the linear maps between spiking layers, and
the shared-weight convolution tables.

A stack on the chip is a chain of spiking layers. Its neuron layers
(``loihi_spiking_relu``: non-leaky integrate-and-fire compartments, or
``loihi_lif``) are compartment groups; the linear ops between two of them
(conv2d, dense, avg_pool2d, flatten, a linear ``neuron: null`` layer) are one
synapse table, their composition. With J the post layer's current, a the pre
layer's spikes (Hz) and s each layer's ``scale_firing_rates``, the cpu's

  x_pre = a / s_pre,   u = M x_pre + c,   J = s_post u

is the table W = (s_post / s_pre) M (current per Hz) and the bias s_post c.
A segment that is one conv2d stays a convolution (:class:`.chip.FloatConvTable`:
the kernel stored once, as NengoLoihi maps convolutions with population axons);
any other segment is expanded into a matrix. The linear ops after the last
neuron layer (the readout, ``neuron: null``) compute y = M a / s_last + c: into
a chip ensemble they are folded into its table, W = diag(gain / radius) E T M /
s_last; into the host they are a readout group (:mod:`..passes.loihi_groups`).

Why shared weights for conv2d: expanded, conv1 of the rover's vision net
(12,288 inputs -> 1,920 outputs, 300 weights each) is 576,000 synapses, 4.4
cores of Loihi 1 synapse memory for the weights alone, and a block of its
outputs reads up to 2,560 input axons; shared, each core stores one weight set
per distinct border pattern (a few hundred words), so the layer costs
compartments and axons only and shares cores with the dense layers.

Table helpers (:func:`coo`, :func:`column_synapses`, :func:`words_and_axons`)
take either kind of quantised table (:class:`.chip.SynapseTable`,
:class:`.chip.ConvSynapseTable`), so the emulator, the event counts and the
resource model read every table the same way.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from ...ir import layers as L
from ...kinds.layers.avg_pool2d import AvgPool2D
from ...kinds.layers.conv2d import Conv2D
from ...kinds.layers.dense import Dense
from . import chip as chips

MAX_EXPANDED = 1 << 23  # entries of an expanded (post, pre) matrix: 64 MB of float64


def chip_refusal(o) -> str | None:
    """Why a core cannot run layer op ``o`` (None: it can)."""
    from .passes.loihi_neurons import NEURON_KERNELS

    if isinstance(o, L.LayerNeuron):  # a kind with a chip mapping runs as it (pass loihi_neurons), as in ensembles
        kind = o.neuron.kind
        if kind not in NEURON_KERNELS:
            return f"its {kind} neurons: " + (NEURON_KERNELS.refusal(kind) or "the chip has no compartment for them")
        return NEURON_KERNELS[kind].refusal(o.neuron.params())
    if isinstance(o, (Conv2D, Dense, AvgPool2D, L.Reshape)):
        return None
    return f"the chip has no mapping of {type(o).__name__} layers in this version of nspec"


# -- convolution geometry -------------------------------------------------------------------------------------
def conv_coo(in_shape, out_shape, kernel_hw, strides, pads, lo: int, hi: int):
    """Every synapse of output rows lo .. hi - 1 of a convolution: (row - lo, pre column, flat kernel index)."""
    H, W, C = in_shape
    OH, OW, F = out_shape
    kh, kw = kernel_hw
    (sh, sw), (top, _, left, _) = strides, pads
    r = np.arange(lo, hi)
    pos, f = np.divmod(r, F)
    i, j = np.divmod(pos, OW)
    p, q, c = np.arange(kh), np.arange(kw), np.arange(C)
    y = (i * sh - top)[:, None, None, None] + p[None, :, None, None]
    x = (j * sw - left)[:, None, None, None] + q[None, None, :, None]
    shape = (r.size, kh, kw, C)
    valid = np.broadcast_to((y >= 0) & (y < H) & (x >= 0) & (x < W), shape)
    col = np.broadcast_to((y * W + x) * C + c[None, None, None, :], shape)
    kidx = np.broadcast_to((((p[:, None] * kw + q[None, :])[None, :, :, None] * C + c[None, None, None, :]) * F
                            + f[:, None, None, None]), shape)
    rows = np.broadcast_to((r - lo)[:, None, None, None], shape)
    return rows[valid].astype(np.int64), col[valid].astype(np.int64), kidx[valid].astype(np.int64)


def conv_matrix(in_shape, out_shape, kernel: np.ndarray, strides, pads, lo: int = 0, hi: int | None = None):
    """Rows lo .. hi - 1 of a convolution as a sparse (rows, H W C) matrix."""
    hi = int(np.prod(out_shape)) if hi is None else hi
    r, col, k = conv_coo(in_shape, out_shape, kernel.shape[:2], strides, pads, lo, hi)
    return sp.csr_array((np.asarray(kernel, float).reshape(-1)[k], (r, col)),
                        shape=(hi - lo, int(np.prod(in_shape))))


# -- linear segments ------------------------------------------------------------------------------------------
def linear(o) -> tuple:
    """(M, c): the op as y = M x + c, M (out, in) sparse or dense, c (out,) or None."""
    if isinstance(o, L.Reshape):
        n = len(o.index) if o.index is not None else o.in_size
        cols = np.asarray(o.index if o.index is not None else np.arange(n), np.int64)
        return sp.csr_array((np.ones(n), (np.arange(n), cols)), shape=(n, o.in_size)), None
    if isinstance(o, Dense):
        return np.asarray(o.kernel, float).T, (None if o.bias is None else np.asarray(o.bias, float))
    if isinstance(o, Conv2D):
        c = None if o.bias is None else np.tile(np.asarray(o.bias, float), o.out_shape[0] * o.out_shape[1])
        return conv_matrix(o.in_shape, o.out_shape, o.kernel, o.strides, o.pads), c
    if isinstance(o, AvgPool2D):
        (H, W, C), (OH, OW, _) = o.in_shape, o.out_shape
        (ph, pw), (sh, sw) = o.pool, o.strides
        i, j, c, p, q = np.meshgrid(np.arange(OH), np.arange(OW), np.arange(C), np.arange(ph), np.arange(pw),
                                    indexing="ij")
        rows = ((i * OW + j) * C + c).ravel()
        cols = (((i * sh + p) * W + (j * sw + q)) * C + c).ravel()
        return sp.csr_array((np.full(rows.size, 1.0 / (ph * pw)), (rows, cols)), shape=(OH * OW * C, H * W * C)), None
    raise TypeError(f"no linear form for {type(o).__name__}")


def single_conv(ops: list) -> Conv2D | None:
    """The conv2d of a segment that is one conv2d (and identity reshapes): kept as a shared-weight table."""
    convs = [o for o in ops if isinstance(o, Conv2D)]
    rest = [o for o in ops if not isinstance(o, Conv2D)]
    if len(convs) == 1 and all(isinstance(o, L.Reshape) and o.index is None for o in rest):
        return convs[0]
    return None


def fan_in(ops: list) -> int:
    """Pre neurons the segment's composed table reads (its input size)."""
    return linear(ops[0])[0].shape[1]


def expanded_size(ops: list) -> int:
    """Entries of the segment's composed (out, in) matrix."""
    n_in = linear(ops[0])[0].shape[1]
    n_out = linear(ops[-1])[0].shape[0]
    return n_in * n_out


def compose(ops: list) -> tuple[np.ndarray, np.ndarray | None]:
    """(M dense (out, in), c or None): the segment's ops applied in order."""
    M, c = None, None
    for o in ops:
        A, b = linear(o)
        M = A if M is None else A @ M
        if c is not None:
            c = A @ c
        if b is not None:
            c = b if c is None else c + b
    M = M.toarray() if sp.issparse(M) else np.asarray(M)
    return M, (None if c is None or not np.any(c) else np.asarray(c, float))


def segments(chip_ops: list) -> tuple[list[tuple[list, L.LayerNeuron]], list]:
    """The chip ops of a stack, in order, as [(linear ops into it, neuron layer)] and the readout's ops."""
    out, seg = [], []
    for o in chip_ops:
        if isinstance(o, L.LayerNeuron):
            out.append((seg, o))
            seg = []
        else:
            seg.append(o)
    return out, seg


# -- quantised tables, either kind ------------------------------------------------------------------------------
def columns(t) -> int:
    """Pre columns of a float or quantised table."""
    if isinstance(t, (chips.FloatConvTable, chips.ConvSynapseTable)):
        return int(np.prod(t.in_shape))
    return int((t.W if isinstance(t, chips.FloatTable) else t.w).shape[1])


def coo(t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(rows within the block, pre columns, mantissas, exponents) of every stored synapse of table t."""
    if isinstance(t, chips.ConvSynapseTable):
        r, col, k = conv_coo(t.in_shape, t.out_shape, t.kernel.shape[:2], t.strides, t.pads, t.lo, t.hi)
        return r, col, np.asarray(t.kernel, np.int64).reshape(-1)[k], np.full(r.size, int(t.exp), np.int64)
    w = np.asarray(t.w, np.int64)
    r, k = np.nonzero(w)
    return r, k, w[r, k], np.broadcast_to(np.asarray(t.exp, np.int64), (w.shape[1],))[k]


def _conv_sets(t, lo: int, hi: int) -> tuple[int, np.ndarray, np.ndarray]:
    """(wired pixels, the block rows of each distinct weight set relative to its first (sets x L, -1 padded),
    the targets of each set) of rows lo .. hi - 1 of a conv table (float or quantised).

    A pixel's population axon carries its C channels; pixels whose targets have the same pattern relative
    to their first target (same kernel offsets, same block rows) share one weight set."""
    C = t.in_shape[2]
    r, col, k = conv_coo(t.in_shape, t.out_shape, t.kernel.shape[:2], t.strides, t.pads, lo, hi)
    first = col % C == 0
    r, pix, k = r[first], col[first] // C, k[first]
    if not r.size:
        return 0, np.zeros((0, 1), np.int64), np.zeros(0, np.int64)
    order = np.lexsort((r, pix))
    r, pix, k = r[order], pix[order], k[order]
    starts = np.flatnonzero(np.r_[True, pix[1:] != pix[:-1]])
    counts = np.diff(np.r_[starts, r.size])
    grp = np.repeat(np.arange(starts.size), counts)
    pos = np.arange(r.size) - starts[grp]
    L = int(counts.max())
    M = np.full((starts.size, 2 * L + 1), -1, np.int64)  # a pixel's pattern: relative rows, kernel entries, count
    M[grp, pos] = r - r[starts][grp]
    M[grp, L + pos] = k
    M[:, 2 * L] = counts
    M = M[np.lexsort(M.T[::-1])]
    sets = M[np.r_[True, np.any(M[1:] != M[:-1], axis=1)]]  # the distinct patterns
    return int(starts.size), sets[:, :L], sets[:, 2 * L]


def words_and_axons(t, cost: dict, word: int) -> tuple[int, int]:
    """(synapse words, wired input axons) of one quantised table on its block (see :mod:`.cost`).

    A convolution: one input axon a wired pre pixel (a population axon); each distinct weight set
    stores, for each of the C channels, its targets' weights with their compartment indices (the
    sparse chunk format, relative to the axon's compartment base)."""
    from .cost import table_words

    if isinstance(t, chips.ConvSynapseTable):
        return conv_words_and_axons(t, t.lo, t.hi, cost, word)
    return table_words(t.w, t.learned, cost, word)


def conv_words_and_axons(t, lo: int, hi: int, cost: dict, word: int) -> tuple[int, int]:
    """(synapse words, input axons) of rows lo .. hi - 1 of a convolution on one block (words_and_axons)."""
    from .cost import _chunks_words

    pixels, rel, n = _conv_sets(t, lo, hi)
    if not n.size:
        return 0, 0
    idx = max(1, math.ceil(math.log2(max(hi - lo, 2))))
    L = rel.shape[1]
    valid = np.arange(L)[None, :] < n[:, None]
    start = valid & np.c_[np.ones((len(n), 1), bool), np.diff(rel, axis=1) != 1]  # a run of consecutive rows begins
    run = np.cumsum(start, axis=1) - 1 + (np.arange(len(n)) * L)[:, None]
    lens = np.bincount(run[valid], minlength=len(n) * L).reshape(len(n), L)
    dense = _chunks_words(lens, cost["weight_bits"], cost, word).sum(axis=1)  # dense runs of compartments
    sparse = _chunks_words(n, cost["weight_bits"] + idx, cost, word)
    return int(t.in_shape[2] * np.minimum(dense, sparse).sum()), pixels


def output_axons(t, n_pre: int) -> int:
    """Output axons a block of ``n_pre`` pre compartments needs for table t (one a compartment; a
    convolution's pre sends one population axon a pixel, its C channels together)."""
    if isinstance(t, chips.ConvSynapseTable):
        return -(-n_pre // t.in_shape[2])
    return n_pre


def column_synapses(t, prof) -> np.ndarray:
    """Synapses each pre column reaches in table t (a message's synaptic ops; 0: not wired)."""
    if isinstance(t, chips.ConvSynapseTable):
        _, col, _, _ = coo(t)
        return np.bincount(col, minlength=columns(t)).astype(np.int64)
    from .events import _column_synapses

    return _column_synapses(t, prof)
