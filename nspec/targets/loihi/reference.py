"""The chip reference: Loihi 1's integer arithmetic stated plainly, one function per chip object.

This is to the emulator (:mod:`.emulator`, :mod:`.kernels`) what the ``ref``
target is to ``cpu``: plain numpy and Python, no numba, nothing shared with
the emulator's code but the chip IR (:mod:`.chip`) it reads. It follows the
Loihi 1 compartment model (Davies et al. 2018, IEEE Micro 38(1); the formats
of NengoLoihi's emulator). The emulator must equal it bit for bit on every
state variable, every step (tests/test_conformance.py, bench/conformance.py).

Notation: all chip quantities are integers; ``wrap_N`` keeps N bits plus sign.

- Block formats (:func:`block_thresholds`): vth = vth_mant 2^vth_exp, bias =
  bias_mant 2^bias_exp per compartment; a readout block has no threshold.
- Compartment groups (:func:`group_configs`): keep_u = 4096 - du - 1,
  keep_v = 4096 - dv, refractory delay ref (steps, counting the spike step),
  floor vmin, and whether the group spikes.
- Synapse tables (:func:`table_weights`, :func:`conv_table_weights`): the
  accumulator weight of pre column j into row r is m[r, j] 2^(7 + e_j).
- Host spike generators (:func:`generators`): on/off pair k of dimension i,
  g <- g + rate dt (1 +- clip(y_i / radius, -1, 1)), fires when g >= 1 (then g <- g - 1).
- Delivery (:func:`deliver`): acc_r = sum over sources j that fired of w_acc[r, j]
  (chip compartments: their spikes of the last step; host sources: this step's).
- Compartments (:func:`compartments`):
    u <- wrap_S(decay(u, keep_u) + wrap_A(acc)),   decay(x, k) = sign(x) ((|x| k) >> 12)
    refractory (c > 0): c <- c - 1, v <- 0, no spike;
    else v <- max(wrap_S(decay(v, keep_v) + wrap_S(u + bias)), vmin);
         v > vth: spike, v <- 0, c <- ref - 1.
  Non-spiking (readout, decode-input) compartments keep only u.
- Readouts (:func:`readout`): the host reads y = u / S, S the scale of the block
  holding the compartment.
- On-chip PES (:func:`pes_traces`, :func:`pes_weights`): pre spikes are counted
  n_j; every trace_every steps x_j <- min(sr(a2 x_j) + imp n_j, trace_max),
  n_j <- 0; every weight_every steps, for each row k with
  e = clip(round_half_up(error_scale err[err_row_k]), +-error_clip) != 0 and each
  j with x_j != 0: m[k, j] <- clip(m[k, j] + sr(-F_k e x_j), +-weight_mantissa).
  sr(z) = floor(z + U), U the next uniform of the rule's splitmix64 stream
  (:class:`SplitMix64`), drawn in the order written (traces j = 0..n-1, then rows
  k, columns j), seeded as the emulator's (``nspec.seeds.rounding_state``).
"""

from __future__ import annotations

import math

import numpy as np

from ... import seeds
from . import chip as chips

MASK64 = (1 << 64) - 1


def wrap(x, bits: int):
    """Two's complement of ``bits`` bits plus sign: x mod 2^(bits+1), into [-2^bits, 2^bits)."""
    lim = 1 << bits
    return ((np.asarray(x, np.int64) + lim) % (2 * lim)) - lim


def decay(x, keep):
    """sign(x) ((|x| keep) >> 12): the 12-bit decay, truncating toward zero."""
    x = np.asarray(x, np.int64)
    return np.sign(x) * ((np.abs(x) * np.asarray(keep, np.int64)) >> 12)


class SplitMix64:
    """Vigna's splitmix64: state += 0x9E3779B97F4A7C15, then two xor-shift-multiply rounds; U = top 53 bits / 2^53."""

    def __init__(self, state: int):
        self.state = int(state) & MASK64

    def uniform(self) -> float:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK64
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        z ^= z >> 31
        return (z >> 11) * (1.0 / 9007199254740992.0)


# -- configuration, one function per chip object -------------------------------------------------------------------
def group_configs(chip: chips.Chip) -> dict[str, np.ndarray]:
    """Per compartment, from its Group: keep_u = 4095 - du, keep_v = 4096 - dv, ref, vmin, spiking."""
    N = chip.n_compartments
    cfg = {k: np.zeros(N, np.int64) for k in ("keep_u", "keep_v", "ref", "vmin", "spiking")}
    for g in chip.groups:
        s = slice(g.offset, g.offset + g.n)
        cfg["keep_u"][s] = 4096 - g.du - 1
        cfg["keep_v"][s] = 4096 - g.dv
        cfg["ref"][s] = g.ref
        cfg["vmin"][s] = g.vmin
        cfg["spiking"][s] = int(g.spiking)
    return cfg


def block_thresholds(chip: chips.Chip, fmt: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per compartment, from its Block: (vth = vth_mant 2^vth_exp or None as -1, bias_mant 2^bias_exp, scale S)."""
    N = chip.n_compartments
    vth, bias, scale = np.full(N, -1, np.int64), np.zeros(N, np.int64), np.ones(N)
    offsets = {g.name: g.offset for g in chip.groups}
    for b in chip.blocks:
        s = slice(offsets[b.group] + b.lo, offsets[b.group] + b.hi)
        scale[s] = b.scale
        if b.vth_mant is not None:
            vth[s] = int(b.vth_mant) * 2 ** int(fmt["vth_exp"])
            bias[s] = np.asarray(b.bias_mant, np.int64) * 2 ** int(b.bias_exp)
    return vth, bias, scale


def table_weights(t: chips.SynapseTable) -> np.ndarray:
    """(rows, columns) accumulator weights m[r, j] 2^(7 + e_j) of a table (one exponent or one per column)."""
    m = np.asarray(t.w, np.int64)
    e = np.broadcast_to(np.asarray(t.exp, np.int64), (m.shape[1],))
    return m * (2 ** (7 + e))[None, :]


def conv_table_weights(t: chips.ConvSynapseTable) -> np.ndarray:
    """(rows lo..hi-1, H W C) accumulator weights of a shared-weight convolution, by its definition:
    output (i, j, f) (row (i OW + j) F + f) takes kernel[p, q, c, f] 2^(7 + exp) from pixel
    (y, x) = (i sh + p - top, j sw + q - left), channel c, where that pixel is inside the image."""
    H, W, C = t.in_shape
    OH, OW, F = t.out_shape
    kh, kw = t.kernel.shape[:2]
    (sh, sw), (top, _, left, _) = t.strides, t.pads
    k = np.asarray(t.kernel, np.int64) * 2 ** (7 + int(t.exp))
    full = np.zeros((OH * OW * F, H * W * C), np.int64)
    for i in range(OH):
        for j in range(OW):
            rows = (i * OW + j) * F + np.arange(F)
            for p in range(kh):
                for q in range(kw):
                    y, x = i * sh + p - top, j * sw + q - left
                    if 0 <= y < H and 0 <= x < W:
                        cols = (y * W + x) * C + np.arange(C)
                        full[np.ix_(rows, cols)] += k[p, q].T
    return full[t.lo:t.hi]


def source_offset(chip: chips.Chip, pre: str, pre_kind: str) -> int:
    """The first spike source of a table's pre: a group's first compartment, or an input's first generator."""
    pops = chip.groups if pre_kind == "group" else chip.inputs
    return next(p.offset for p in pops if p.name == pre)


def weight_matrix(chip: chips.Chip) -> np.ndarray:
    """(compartments, sources) accumulator weights of every fixed (not learned) table."""
    Wm = np.zeros((chip.n_compartments, chip.n_sources), np.int64)
    post_off = {g.name: g.offset for g in chip.groups}
    for t in chip.synapses:
        if t.learned:
            continue
        w = conv_table_weights(t) if isinstance(t, chips.ConvSynapseTable) else table_weights(t)
        r0, c0 = post_off[t.post] + t.lo, source_offset(chip, t.pre, t.pre_kind)
        Wm[r0:r0 + w.shape[0], c0:c0 + w.shape[1]] += w
    return Wm


# -- the step, one function per chip object ---------------------------------------------------------------------
def generators(g: np.ndarray, y: np.ndarray, inp: chips.SpikeInput, dt: float) -> np.ndarray:
    """One step of an on/off input's 2 d generators (state g, updated in place); returns their spikes.
    Generator 2 i is dimension i's "on" (sign +1), 2 i + 1 its "off" (sign -1)."""
    out = np.zeros(inp.n, np.int64)
    for m in range(inp.n):
        z = min(max(float(y[m // 2]) * inp.inv_radius, -1.0), 1.0)
        sign = 1.0 if m % 2 == 0 else -1.0
        v = g[m] + inp.rate * dt * (1.0 + sign * z)
        if v >= 1.0:
            v -= 1.0
            out[m] = 1
        g[m] = v
    return out


def deliver(Wm: np.ndarray, spikes: np.ndarray) -> np.ndarray:
    """acc = sum over sources that fired of their weights (exact integer sums)."""
    return Wm[:, spikes != 0].sum(axis=1)


def compartments(state: dict, acc: np.ndarray, cfg: dict, vth: np.ndarray, bias: np.ndarray, fmt: dict) -> np.ndarray:
    """One step of every compartment (module docstring's equations); returns the spikes (0/1)."""
    A, S = int(fmt["accumulator_bits"]), int(fmt["state_bits"])
    u = wrap(decay(state["u"], cfg["keep_u"]) + wrap(acc, A), S)
    v, c = state["v"].copy(), state["c"].copy()
    spikes = np.zeros(u.size, np.int64)
    live = cfg["spiking"] != 0
    held = live & (c > 0)
    c[held] -= 1
    v[held] = 0
    free = live & ~held
    vf = wrap(decay(v[free], cfg["keep_v"][free]) + wrap(u[free] + bias[free], S), S)
    vf = np.maximum(vf, cfg["vmin"][free])
    fire = vf > vth[free]
    idx = np.flatnonzero(free)
    spikes[idx[fire]] = 1
    vf[fire] = 0
    c[idx[fire]] = cfg["ref"][idx[fire]] - 1
    v[free] = vf
    state["u"], state["v"], state["c"] = u, v, c
    return spikes


def readout(u: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The host's value of readout compartments: y = u / S."""
    return u / scale


def error_int(err: float, error_scale: float, clip: float) -> float:
    """The error the chip gets: clip(floor(error_scale err + 1/2), +-clip)."""
    return min(max(math.floor(err * error_scale + 0.5), -clip), clip)


def pes_traces(L: dict, lf: dict, rng: SplitMix64) -> None:
    """A trace epoch: x_j <- min(sr(a2 x_j) + imp n_j, trace_max), n_j <- 0."""
    x, n = L["trace"], L["count"]
    for j in range(x.size):
        x[j] = min(math.floor(x[j] * L["a2"] + rng.uniform()) + L["imp"] * n[j], float(lf["trace_max"]))
        n[j] = 0.0


def pes_weights(L: dict, err: np.ndarray, lf: dict, wmax: int, rng: SplitMix64) -> None:
    """A weight epoch: m[k, j] <- clip(m[k, j] + sr(-F_k e_k x_j), +-wmax) where e_k != 0 and x_j != 0."""
    w, x = L["w"], L["trace"]
    for k in range(w.shape[0]):
        e = error_int(float(err[L["err_row"][k]]), L["error_scale"], float(lf["error_clip"]))
        if e == 0.0:
            continue
        f = -L["F"][k] * e
        for j in range(x.size):
            if x[j] != 0.0:
                w[k, j] = min(max(int(w[k, j]) + math.floor(f * x[j] + rng.uniform()), -wmax), wmax)


class ChipReference:
    """The chip of a compiled loihi graph, stepped by the functions above.

    ``step(values, spikes, errors)``: ``values[input]`` the host's vector for an on/off input (after any
    projection), ``spikes[input]`` a host layer's spikes (nonzero: fired) for a spike input, ``errors[pes]``
    the host's error vector of an on-chip PES rule; returns the readouts' values by readout source.
    """

    def __init__(self, chip: chips.Chip, seed: int):
        self.chip, self.dt = chip, chip.dt
        prof = chips.profile_of(chip)
        self.fmt, self.lf = prof["formats"], prof["learning"]
        self.cfg = group_configs(chip)
        self.vth, self.bias, self.scale = block_thresholds(chip, self.fmt)
        self.W = weight_matrix(chip)
        N = chip.n_compartments
        self.state = {"u": np.zeros(N, np.int64), "v": np.zeros(N, np.int64), "c": np.zeros(N, np.int64)}
        self.fired = np.zeros(N, np.int64)  # the compartments' spikes of the last step
        self.gen = {i.name: np.zeros(i.n) for i in chip.inputs if not i.spikes}
        self.learn = [self._rule(chip, L, seeds.rounding_state(seed, i)[0]) for i, L in enumerate(chip.learning)]
        self.sources = np.zeros(chip.n_sources, np.int64)  # every source's spikes of the last step
        offsets = {g.name: g.offset for g in chip.groups}
        self.readouts = [(r, slice(offsets[r.group], offsets[r.group] + r.size)) for r in chip.readouts]

    def _rule(self, chip: chips.Chip, L: chips.Learning, state) -> dict:
        t = next(t for t in chip.synapses if t.name == L.table)
        g = next(g for g in chip.groups if g.name == t.post)
        return {"pes": L.pes, "w": np.asarray(t.w, np.int64).copy(), "shift": 7 + int(t.exp),
                "rows": g.offset + t.lo, "pre": source_offset(chip, t.pre, t.pre_kind),
                "trace": np.zeros(t.w.shape[1]), "count": np.zeros(t.w.shape[1]), "F": np.asarray(L.F, float),
                "err_row": np.asarray(L.err_row, np.int64), "a2": float(L.a2), "imp": float(L.imp),
                "error_scale": float(L.error_scale), "rng": SplitMix64(int(state))}

    def step(self, values: dict, spikes: dict, errors: dict, n_step: int) -> dict[str, np.ndarray]:
        """Step number ``n_step`` (the first is 1): inputs, delivery, compartments, learning, readouts."""
        N = self.chip.n_compartments
        src = np.zeros(self.chip.n_sources, np.int64)
        src[:N] = self.fired
        for i in self.chip.inputs:
            s = slice(i.offset, i.offset + i.n)
            src[s] = (np.asarray(spikes[i.name]) != 0) if i.spikes else generators(self.gen[i.name], values[i.name],
                                                                                 i, self.dt)
        acc = deliver(self.W, src)
        for L in self.learn:
            w = L["w"] << L["shift"]
            acc[L["rows"]:L["rows"] + w.shape[0]] += w[:, src[L["pre"]:L["pre"] + w.shape[1]] != 0].sum(axis=1)
        self.fired = compartments(self.state, acc, self.cfg, self.vth, self.bias, self.fmt)
        src[:N] = self.fired
        self.sources = src
        for L in self.learn:
            L["count"] += src[L["pre"]:L["pre"] + L["w"].shape[1]]
            if n_step % int(self.lf["trace_every"]) == 0:
                pes_traces(L, self.lf, L["rng"])
            if n_step % int(self.lf["weight_every"]) == 0:
                pes_weights(L, errors[L["pes"]], self.lf, int(self.fmt["weight_mantissa"]), L["rng"])
        return {r.source: readout(self.state["u"][s], self.scale[s]) for r, s in self.readouts}
