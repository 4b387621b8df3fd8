"""Event counting for the cost model: what each core of the chip does, per step.

Read from the chip IR alone (blocks, synapse tables, inputs, readouts, learning,
placement), so it covers every kind of block and table the passes produce.

Routes. Every spike source (a compartment, or a host input generator) sends one
spike message per table it is wired into (an output axon: cost.py counts the
same). A message into table t's block costs, on that block's core,

  synaptic ops  the synapses stored for the source's column: the whole column
                (``hi - lo`` weights) when the column is stored dense, its
                nonzero weights when stored sparse (the cheaper layout, as in
                :func:`.cost.table_words`); a learned table stores every weight
  mesh hops     |dx| east-west and |dy| north-south tile hops between the
                source core's tile and the destination core's tile (tiles laid
                out by the profile's ``mesh``; the chips of a board in one row;
                host inputs enter at tile (0, 0) of chip 0)

Per step and core: synaptic ops received, compartments updated (``active``:
its input, u or v is nonzero after the step; else ``idle``), spike messages
sent, and, on every weight epoch of on-chip PES, one learning update per
weight of each learned table on the core. Host<->chip: host input spike
messages (counted), readout values (one a readout compartment a step) and
error values (one an error dimension a weight epoch).

The step's chip time: the slowest core's time plus the longest message's mesh
latency plus the barrier (:mod:`.energy` weighs the counts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import chip as chips

# per-core counters, the columns of Counts.per_core
COUNTERS = ("synops", "updates_active", "updates_idle", "spikes_out", "learning_updates")
SYN, ACT, IDLE, OUT, LEARN = range(len(COUNTERS))


@dataclass
class Routes:
    """CSR over spike sources: source j's messages are ptr[j] .. ptr[j + 1] - 1."""

    ptr: np.ndarray  # (sources + 1,) int64
    core: np.ndarray  # destination core (index into placement.cores)
    synops: np.ndarray  # synapses the message reaches
    hops_x: np.ndarray
    hops_y: np.ndarray
    src_core: np.ndarray  # (sources,) the sending core; -1: the host
    comp_core: np.ndarray  # (compartments,) the core holding each compartment
    learn_per_core: np.ndarray  # (cores,) weights of learned tables, updated each weight epoch
    n_cores: int
    n_tiles: int  # tiles holding at least one used core
    readout_values: int  # chip -> host values a step
    error_values: int  # host -> chip values a weight epoch
    weight_every: int


def core_tiles(chip: chips.Chip, prof) -> np.ndarray:
    """(n_cores, 2) tile coordinates (x, y) of each placed core on the board."""
    mesh, per_chip = prof["mesh"], prof.cores_per_chip
    out = np.zeros((chip.placement.n_cores, 2), np.int64)
    for i, c in enumerate(chip.placement.cores):
        tile = c.core // mesh["cores_per_tile"]
        out[i] = (c.chip * mesh["tiles_x"] + tile % mesh["tiles_x"], tile // mesh["tiles_x"])
    return out


def _column_synapses(t: chips.SynapseTable, prof) -> np.ndarray:
    """Synapses stored for each column of table t (0: the column is not wired)."""
    from .cost import _chunks_words

    cost, word = prof["synapse_cost"], prof["core"]["word_bits"]
    b, n_pre = t.w.shape
    if t.learned:
        return np.full(n_pre, b, np.int64)
    nz = np.count_nonzero(t.w, axis=0)
    idx = max(1, math.ceil(math.log2(max(b, 2))))
    dense = _chunks_words(np.full(n_pre, b), cost["weight_bits"], cost, word)
    sparse = _chunks_words(nz, cost["weight_bits"] + idx, cost, word)
    return np.where(nz == 0, 0, np.where(dense <= sparse, b, nz)).astype(np.int64)


def routes(chip: chips.Chip, prof) -> Routes:
    from .layers import column_synapses

    place = chip.placement
    core_of = {b: i for i, c in enumerate(place.cores) for b in c.blocks}
    groups = {g.name: g for g in chip.groups}
    inputs = {i.name: i for i in chip.inputs}
    xy = core_tiles(chip, prof)
    S = chip.n_sources
    comp_core = np.zeros(chip.n_compartments, np.int64)
    for b in chip.blocks:
        off = groups[b.group].offset
        comp_core[off + b.lo:off + b.hi] = core_of[b.name]
    src_core = np.concatenate([comp_core, np.full(S - chip.n_compartments, -1, np.int64)])
    src_xy = np.zeros((S, 2), np.int64)  # the host enters at tile (0, 0)
    src_xy[:chip.n_compartments] = xy[comp_core] if chip.n_compartments else src_xy[:0]
    per_src: list[list[tuple[int, int]]] = [[] for _ in range(S)]
    learn = np.zeros(place.n_cores, np.int64)
    for t in chip.synapses:
        dst = core_of[t.block]
        off = groups[t.pre].offset if t.pre_kind == "group" else inputs[t.pre].offset
        syn = column_synapses(t, prof)
        for k in np.flatnonzero(syn):
            per_src[off + k].append((dst, int(syn[k])))
        if t.learned:
            learn[dst] += t.w.size
    lens = [len(r) for r in per_src]
    ptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    flat = [m for r in per_src for m in r]
    core = np.array([m[0] for m in flat], np.int64)
    synops = np.array([m[1] for m in flat], np.int64)
    src = np.repeat(np.arange(S), lens)
    d = np.abs(xy[core] - src_xy[src]) if flat else np.zeros((0, 2), np.int64)
    errors = sum(len(L.error_index) if L.error_index else int(np.max(L.err_row)) + 1 for L in chip.learning)
    readouts = sum(g.n for g in chip.groups if g.kind == "readout")
    return Routes(ptr=ptr, core=core, synops=synops, hops_x=d[:, 0].copy(), hops_y=d[:, 1].copy(),
                  src_core=src_core, comp_core=comp_core, learn_per_core=learn, n_cores=place.n_cores,
                  n_tiles=len({tuple(p) for p in xy.tolist()}), readout_values=readouts, error_values=errors,
                  weight_every=int(prof["learning"]["weight_every"]))


@njit(cache=True, nogil=True)
def count_step(sv, acc, u, v, plan, fplan, work, epoch, n, m, c):
    """One step's events into ``work``; returns the step's chip time (ns) before the barrier: the slowest
    core plus the longest message's latency.

    Packed (one array each, so a call passes few arguments): ``plan`` (int64) holds comp_core (n
    compartments), src_core (s sources), ptr (s + 1), then per message (m) its core, synops, east-west and
    north-south hops, then per core (c) its learned weights and compartments; ``fplan`` (float64) holds
    each message's latency (m) and the ns of each counter (5). ``work`` (int64): the run's totals (c, 5),
    a scratch (c, 5), and [messages, east-west hops, north-south hops, host -> chip messages]."""
    s = sv.shape[0]
    comp_core = plan[:n]
    src_core = plan[n:n + s]
    ptr = plan[n + s:n + 2 * s + 1]
    o = n + 2 * s + 1
    core, synops, hops_x, hops_y = plan[o:o + m], plan[o + m:o + 2 * m], plan[o + 2 * m:o + 3 * m], plan[o + 3 * m:o + 4 * m]
    learn_per_core, cap = plan[o + 4 * m:o + 4 * m + c], plan[o + 4 * m + c:o + 4 * m + 2 * c]
    msg_time, core_w = fplan[:m], fplan[m:m + 5]
    totals = work[:5 * c].reshape((c, 5))
    step = work[5 * c:10 * c].reshape((c, 5))
    scalars = work[10 * c:]
    step[:, :] = 0
    for i in range(n):  # (branch-free, as the spike list below: who is active or spikes is unpredictable)
        step[comp_core[i], 1] += (acc[i] != 0) | (u[i] != 0) | (v[i] != 0)
    spiking = np.empty(s + 1, np.int64)
    n_spiking = 0
    for j in range(s):
        spiking[n_spiking] = j
        n_spiking += sv[j] != 0
    longest = 0.0
    for j in spiking[:n_spiking]:
        c0 = src_core[j]
        for k in range(ptr[j], ptr[j + 1]):
            step[core[k], 0] += synops[k]
            scalars[0] += 1
            scalars[1] += hops_x[k]
            scalars[2] += hops_y[k]
            if msg_time[k] > longest:
                longest = msg_time[k]
            if c0 >= 0:
                step[c0, 3] += 1
            else:
                scalars[3] += 1
    slowest = 0.0
    for q in range(c):
        step[q, 2] = cap[q] - step[q, 1]
        if epoch:
            step[q, 4] = learn_per_core[q]
        t = 0.0
        for k in range(5):
            totals[q, k] += step[q, k]
            t += step[q, k] * core_w[k]
        if t > slowest:
            slowest = t
    return slowest + longest
