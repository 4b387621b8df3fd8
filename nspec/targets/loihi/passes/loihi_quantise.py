"""Quantisation: every block's fixed-point format and integer synapse tables, in the profile's number formats.

Requires: ``meta["loihi.chip"]`` with groups, float tables and blocks (passes
``loihi_groups``, ``loihi_blocks``). Ensures: every block has its scale (and,
if it spikes, threshold and bias mantissas); ``synapses`` holds one table per
(float table, post block) and ``learning`` one rule per learned table; the
float tables are dropped.

Per block (see :mod:`..fixed`): a spike of a pre at rate r adds
w_acc = scale W (1 - k) / dt, k the post synapse's keep per step, so u tracks
scale times the float lowpass of W a.

- spiking block: scale = vth cs, vth the largest threshold for which every
  bias mantissa, every table's largest weight and a bound on one step's
  accumulator sum (a pre at rate r counted as min(1, 4 r dt) spikes) fit;
- readout block: scale leaves room for the values it can reach (mean + 6 sd over
  the pre ensemble's sampled activity), not the worst case sum |W| max_rate,
  and keeps weights and one step's sum in range;
- tables: mantissas m = round(w_acc / 2^(7 + e)) with an exponent per pre column
  (its axon's synapse format), so a pre neuron with small weights keeps its 8
  bits (one exponent for the whole table left the typical decoder of the
  rover's steering 1-2 of 127); a learned table: one exponent, sized for its
  weights reaching w_est;
- learning: per row, the update factor F = scale (1 - k) / dt / 2^(7 + e)
  rho kappa (weight_every dt) / (n_pre error_scale q);
- a layer block (the neurons of a chip layer stack) has no rate bound for its
  inputs: one step's input is taken to reach at most LAYER_HEADROOM thresholds
  (above one a step, a layer neuron fires every step anyway), so vth leaves the
  weights their precision; a convolution (:class:`..chip.FloatConvTable`) keeps
  its kernel, with one exponent, per block.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ....ir import Graph
from ....ir import Ensemble
from .. import chip as chips
from .. import fixed
from .. import layers as chip_layers
from ..sampling import Activity

LAYER_HEADROOM = 4.0  # thresholds one step's input may reach in a layer block without wrapping the accumulator


def _block_W(t, b: chips.Block, factor: float):
    """Rows b.lo .. b.hi - 1 of a float table times ``factor``: dense, or sparse for a convolution."""
    if isinstance(t, chips.FloatConvTable):
        return chip_layers.conv_matrix(t.in_shape, t.out_shape, t.kernel, t.strides, t.pads, b.lo, b.hi) * factor
    return t.W[b.lo:b.hi] * factor


def _abs_max(W) -> float:
    return float(abs(W).max()) if W.shape[0] * W.shape[1] else 0.0


def readout_reach(A: np.ndarray, W: np.ndarray, keep: float, dt: float) -> float:
    """How far a readout's value goes: over the pre's sample points (rates A), max |mean| + 6 sd of one step's value.

    The sd is that of Poisson spikes through the readout's filter (keep per step); the
    worst case sum |W| max_rate is far larger and would waste the mantissas."""
    mean = A @ W.T
    var = (A @ (W ** 2).T) / dt * (1 - keep) / (1 + keep)
    return float(np.max(np.abs(mean) + 6.0 * np.sqrt(var)))


class Quantiser:
    def __init__(self, graph: Graph, chip: chips.Chip):
        self.dt = graph.dt
        self.chip = chip
        self.prof = chips.profile_of(chip)
        self.fmt = self.prof["formats"]
        self.activity = Activity(graph.by_name(), self.dt)
        self.ensembles = {e.name for e in graph.of_type(Ensemble)}
        self.max_rate = {g.name: g.max_rate for g in chip.groups if g.max_rate is not None}
        self.into: dict[str, list[chips.FloatTable]] = {g.name: [] for g in chip.groups}
        for t in chip.tables:
            self.into[t.post].append(t)
        self.synapses: list[chips.SynapseTable] = []
        self.learning: list[chips.Learning] = []

    def _per_hz(self, g: chips.Group, b: chips.Block, keep: float):
        """Each table's accumulator weights per unit scale, their largest, and one step's bound on the sum."""
        per_hz = {}
        step_sum = np.zeros(b.hi - b.lo)  # bound on one step's accumulator input, per unit scale
        for t in self.into[g.name]:
            W = _block_W(t, b, (1 - keep) / self.dt)
            rates = self.max_rate.get(t.pre, np.full(chip_layers.columns(t), 1.0 / self.dt))
            step_sum += abs(W) @ np.minimum(1.0, 4.0 * rates * self.dt)
            top = _abs_max(W)
            if t.learned:
                top = max(top, float(np.max(np.abs(t.learned.rho[b.lo:b.hi]))) * t.learned.w_est
                          * (1 - keep) / self.dt)
            per_hz[t.name] = (W, top)
        return per_hz, step_sum

    def block(self, g: chips.Group, b: chips.Block) -> chips.Block:
        fmt = self.fmt
        keep = fixed.synapse_keep(g.du)
        per_hz, step_sum = self._per_hz(g, b, keep)
        if g.kind == "readout":
            wlim = min(fmt["weight_mantissa"] * 2.0 ** (7 + fmt["weight_exp"][1]),
                       2.0 ** (fmt["accumulator_bits"] - 2))
            y_est = 2.0 * max([t.learned.range for t in self.into[g.name] if t.learned] + [1.0])
            for t in self.into[g.name]:
                if not t.learned and t.pre in self.ensembles:  # else a layer's: acc_lim bounds the worst case
                    y_est = max(y_est, readout_reach(self.activity(t.pre), t.W[b.lo:b.hi], keep, self.dt))
            top = max([v[1] for v in per_hz.values()] + [1e-300])
            acc_lim = 0.9 * 2.0 ** fmt["accumulator_bits"] / max(float(np.max(step_sum)), 1e-300)
            b = dataclasses.replace(b, scale=min(2.0 ** (fmt["state_bits"] - 2) / y_est, wlim / top, acc_lim))
        else:
            top = max([v[1] for v in per_hz.values()] + [0.0]) * g.cs
            bias = g.bias[b.lo:b.hi]
            max_sum = float(np.max(step_sum)) * g.cs if step_sum.size else 0.0
            if g.kind == "layer":
                max_sum = min(max_sum, LAYER_HEADROOM)
            vth = fixed.block_vth(g.cs, float(np.max(np.abs(bias))) if bias.size else 0.0, top, fmt, max_sum)
            scale = vth * g.cs
            mant, bexp = fixed.bias_parts(np.round(scale * bias), fmt)
            b = dataclasses.replace(b, scale=scale, vth=vth, vth_mant=vth >> fmt["vth_exp"],
                                    bias_mant=chips.frozen(mant), bias_exp=int(bexp))
        for t in self.into[g.name]:
            self.table(t, b, keep, *per_hz[t.name])
        return b

    def table(self, t: chips.FloatTable, b: chips.Block, keep: float, W: np.ndarray, top_hz: float) -> None:
        fmt = self.fmt
        if isinstance(t, chips.FloatConvTable):
            acc = b.scale * np.asarray(t.kernel) * (1 - keep) / self.dt
            e = int(fixed.table_exponent(float(np.max(np.abs(acc), initial=0.0)), fmt))
            self.synapses.append(chips.ConvSynapseTable(
                name=f"{t.name}@{b.index}", conn=t.conn, pre=t.pre, pre_kind=t.pre_kind, post=t.post, block=b.name,
                lo=b.lo, hi=b.hi, exp=chips.frozen(e, np.int64),
                kernel=chips.frozen(fixed.quantise_weights(acc, e, fmt)),
                in_shape=t.in_shape, out_shape=t.out_shape, strides=t.strides, pads=t.pads))
            return
        acc = b.scale * W
        if t.learned:
            e = fixed.table_exponent(b.scale * top_hz, fmt)
        else:
            e = fixed.table_exponent(np.max(np.abs(acc), axis=0, initial=0.0), fmt)
            e = int(e[0]) if e.size and np.all(e == e[0]) else e
        w = fixed.quantise_weights(acc, e, fmt)
        name = f"{t.name}@{b.index}"
        self.synapses.append(chips.SynapseTable(
            name=name, conn=t.conn, pre=t.pre, pre_kind=t.pre_kind, post=t.post, block=b.name, lo=b.lo, hi=b.hi,
            exp=chips.frozen(e, np.int64), w=chips.frozen(w), learned=t.learned is not None))
        if t.learned:
            L, lf = t.learned, self.prof["learning"]
            F = (b.scale * (1 - keep) / self.dt / 2.0 ** (7 + e)) * L.rho[b.lo:b.hi] * L.kappa * (
                lf["weight_every"] * self.dt) / (L.n_pre * L.error_scale * L.q)
            self.learning.append(chips.Learning(
                pes=L.pes, table=name, error=L.error, error_scale=L.error_scale, error_index=L.error_index,
                err_row=chips.frozen(L.err_row[b.lo:b.hi]), F=chips.frozen(F, float), a2=L.a2, imp=L.imp, q=L.q))

    def build(self) -> chips.Chip:
        groups = {g.name: g for g in self.chip.groups}
        blocks = tuple(self.block(groups[b.group], b) for b in self.chip.blocks)
        return dataclasses.replace(self.chip, blocks=blocks, tables=(), synapses=tuple(self.synapses),
                                   learning=tuple(self.learning))


def run(graph: Graph, ctx) -> Graph:
    chip = chips.require(graph, "loihi_quantise", "loihi_blocks", ctx.source)
    return chips.put(graph, Quantiser(graph, chip).build(), "loihi_quantise")
