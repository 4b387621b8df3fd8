"""Compiled step kernels of the ``cpu`` target (numba, cached on disk).

Every kernel works on the engine's flat signal buffer ``buf`` through index
arrays planned once at build time, so a step is a handful of kernel calls
whatever the number of ops. Sparse matrices are column-compressed over buffer
positions, so a spiking source (mostly zeros) costs only its spikes.

The neuron models, per step of length dt (all of them write activities in Hz):

lif          refractory clock r <- r - dt; integration time d = clip(dt - r, 0, dt);
             v <- v + (J - v)(1 - exp(-d / tau_rc)); spike if v > 1: output 1/dt,
             spike time interpolated, r <- tau_ref + t_spike, v <- 0; v >= 0.
lif_rate     1 / (tau_ref + tau_rc log1p(1 / (J - 1))) for J > 1, else 0.
relu         max(J, 0).
spiking_relu v <- v + max(J, 0) dt; k = floor(v) spikes; v <- v - k; output k / dt.
loihi_lif    chip-like discrete LIF: while the refractory counter c > 0: c -= 1,
             v = 0; else v <- v keep + J (1 - keep), keep = 1 - dv/4095 (dv as on
             Loihi); spike if v > 1: output 1/dt, v <- 0, c <- round(tau_ref/dt).
             Its rate is exactly 1 / (dt ceil(period / dt)) (REFERENCE section 2).
loihi_spiking_relu  v <- max(v + J dt, 0); spike if v >= 1: output 1/dt, v <- 0.
             Its rate is exactly 1 / (dt ceil(1 / (J dt))).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Reassociation lets numba vectorise the sums (no NaN/inf shortcuts are taken:
# only the reassociation and contraction flags are on). Results stay
# deterministic for a given machine, which is all bit-identical reruns need.
FAST = {"reassoc", "contract"}

# Filter states below this are set to 0: a decaying state would otherwise sink
# into subnormal floats, where every operation is tens of times slower.
TINY = 1e-30

KIND_IDS = {"lif": 0, "lif_rate": 1, "relu": 2, "spiking_relu": 3, "loihi_lif": 4, "loihi_spiking_relu": 5}


@njit(cache=True, nogil=True, fastmath=FAST)
def encode(buf, seg_in, seg_dim, seg_row, enc, bias, jdirect, J):
    """J[i] = bias[i] + buf[jdirect[i]] + enc_i . buf[x_lo : x_lo + d] for each ensemble's rows.

    Ensemble s owns rows seg_row[s]:seg_row[s+1] and reads its d = seg_dim[s]
    inputs from buf[seg_in[s]:]. ``enc`` holds each ensemble's encoders (gain/radius
    folded in) transposed, (d, rows) row-major, one ensemble after another, so the
    inner loop runs along neurons.
    """
    for i in range(J.shape[0]):
        J[i] = bias[i] + buf[jdirect[i]]
    e = 0
    for s in range(seg_in.shape[0]):
        lo = seg_in[s]
        r0 = seg_row[s]
        n = seg_row[s + 1] - r0
        for k in range(seg_dim[s]):
            x = buf[lo + k]
            for i in range(n):
                J[r0 + i] += enc[e + i] * x
            e += n


@njit(cache=True, nogil=True)
def neurons(kind, J, out, v, ref, p1, p2, p3, dt):
    """One step of ``len(J)`` neurons of one kind; activities go to buf positions ``out``.

    p1, p2, p3 are per-neuron parameters: lif (1 - exp(-dt/tau_rc), tau_rc, tau_ref),
    lif_rate (tau_rc, tau_ref, -), loihi_lif (keep, refractory steps, -).
    """
    inv = 1.0 / dt
    n = J.shape[0]
    if kind == 0:
        for i in range(n):
            r = ref[i] - dt
            if r <= 0.0:
                g = p1[i]
            elif r >= dt:
                g = 0.0
            else:
                g = -math.expm1(-(dt - r) / p2[i])
            x = v[i] + (J[i] - v[i]) * g
            if x > 1.0:
                out[i] = inv
                r = p3[i] + dt + p2[i] * math.log1p(-(x - 1.0) / (J[i] - 1.0))
                x = 0.0
            else:
                out[i] = 0.0
                if x < 0.0:
                    x = 0.0
            v[i] = x
            ref[i] = r
    elif kind == 1:
        for i in range(n):
            out[i] = 1.0 / (p2[i] + p1[i] * math.log1p(1.0 / (J[i] - 1.0))) if J[i] > 1.0 else 0.0
    elif kind == 2:
        for i in range(n):
            out[i] = J[i] if J[i] > 0.0 else 0.0
    elif kind == 3:
        for i in range(n):
            x = v[i] + (J[i] if J[i] > 0.0 else 0.0) * dt
            k = math.floor(x)
            v[i] = x - k
            out[i] = k * inv
    elif kind == 4:
        for i in range(n):
            if ref[i] > 0.0:
                ref[i] -= 1.0
                v[i] = 0.0
                out[i] = 0.0
                continue
            x = v[i] * p1[i] + J[i] * (1.0 - p1[i])
            if x > 1.0:
                out[i] = inv
                x = 0.0
                ref[i] = p2[i]
            else:
                out[i] = 0.0
            v[i] = x
    else:
        for i in range(n):
            x = v[i] + J[i] * dt
            if x < 0.0:
                x = 0.0
            if x >= 1.0:
                out[i] = inv
                x = 0.0
            else:
                out[i] = 0.0
            v[i] = x


@njit(cache=True, nogil=True, fastmath=FAST)
def accumulate(buf, cols, colptr, rows, data, target):
    """target[rows[p]] += data[p] * buf[cols[j]] for each column j (column-compressed)."""
    for j in range(cols.shape[0]):
        x = buf[cols[j]]
        if x != 0.0:
            for p in range(colptr[j], colptr[j + 1]):
                target[rows[p]] += data[p] * x


@njit(cache=True, nogil=True)
def deliver(buf, acc_lo, acc_hi, y, y_pos):
    """Start of a step: accumulators <- 0, then each synapse state into its place."""
    for i in range(acc_lo, acc_hi):
        buf[i] = 0.0
    for k in range(y.shape[0]):
        buf[y_pos[k]] += y[k]


@njit(cache=True, nogil=True)
def lowpass(y, u, decay):
    """y <- decay y + (1 - decay) u, then u <- 0 (ready for the next accumulation)."""
    for k in range(y.shape[0]):
        x = decay[k] * y[k] + (1.0 - decay[k]) * u[k]
        y[k] = x if abs(x) > TINY else 0.0
        u[k] = 0.0


@njit(cache=True, nogil=True, fastmath=FAST)
def dense_out(buf, D, pre_lo, target, tpos):
    """target[tpos[k]] += sum_j D[k, j] buf[pre_lo + j] (a learned connection's decoders)."""
    n = D.shape[1]
    for k in range(D.shape[0]):
        acc = 0.0
        for j in range(n):
            acc += D[k, j] * buf[pre_lo + j]
        target[tpos[k]] += acc


@njit(cache=True, nogil=True, fastmath=FAST)
def pes(buf, D, trace, pre_lo, err, decay, scale):
    """trace <- decay trace + (1 - decay) a_pre;  D <- D - scale outer(error, trace)."""
    n = trace.shape[0]
    for j in range(n):
        x = decay * trace[j] + (1.0 - decay) * buf[pre_lo + j]
        trace[j] = x if abs(x) > TINY else 0.0
    for k in range(D.shape[0]):
        e = scale * buf[err[k]]
        if e != 0.0:
            for j in range(n):
                D[k, j] -= e * trace[j]


@njit(cache=True, nogil=True)
def probe(buf, pos, decay, state, row):
    """state <- decay state + (1 - decay) buf[pos]; row <- state."""
    for k in range(pos.shape[0]):
        x = decay[k] * state[k] + (1.0 - decay[k]) * buf[pos[k]]
        state[k] = x if abs(x) > TINY else 0.0
        row[k] = state[k]


@njit(cache=True, nogil=True)
def project(buf, src, dst, d, means, scales):
    """The hypersphere projection of buf[src:src+d] into buf[dst:dst+d+1] (nspec.nef.projection):
    z = clip((x - means) / scales, -1, 1), theta = pi (z + 1) / 2,
    y_k = prod_{j<k} sin(theta_j) cos(theta_k), y_d = prod_{j<d} sin(theta_j)."""
    prod = 1.0
    for k in range(d):
        z = (buf[src + k] - means[k]) / scales[k]
        z = -1.0 if z < -1.0 else (1.0 if z > 1.0 else z)
        theta = 0.5 * math.pi * (z + 1.0)
        buf[dst + k] = prod * math.cos(theta)
        prod *= math.sin(theta)
    buf[dst + d] = prod
