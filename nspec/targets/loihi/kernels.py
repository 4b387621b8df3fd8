"""Integer step kernels of the Loihi emulator (numba, cached on disk).

Per step, for every compartment i (all integers, int64 holding the chip's widths):

  wrap_N(x)  = ((x + 2^N) mod 2^(N+1)) - 2^N                  (N bits plus sign)
  decay(x,k) = sign(x) ((|x| k) >> 12)                         (truncates toward zero)
  acc_i  = wrap_A( sum over last step's spikes s_j of w_acc[i, j] )
  u_i   <- wrap_S( decay(u_i, 4095 - du_i) + acc_i )
  if the refractory counter c_i > 0:  c_i <- c_i - 1, v_i <- 0, no spike
  else: v_i <- max(wrap_S( decay(v_i, 4096 - dv_i) + wrap_S(u_i + bias_i) ), vmin_i)
        spike if v_i > vth_i: v_i <- 0, c_i <- refractory_i - 1
Non-spiking (readout) compartments keep only u. Host inputs: on/off generators
g <- g + rate dt (1 +- clip(y / radius, -1, 1)), spike when g >= 1 (g <- g - 1);
their spikes enter this step. Chip spikes enter the next step (one step a hop).

PES on chip (one learned table, weights m[k, j] with shift 7 + e):
  every step:            n_j += s_j                          (pre spikes since the last trace update)
  every trace_every:     x_j <- min(sr(x_j a2) + imp n_j, trace_max), n_j <- 0
  every weight_every:    m[k, j] <- clip(m[k, j] + sr(-F_k e_int[row_k] x_j), +-127)
with e_int = clip(round(error_scale err), +-error_clip) (error_scale: the profile's, over the rule's range) and sr(z) = floor(z + U),
U uniform in [0, 1) from a splitmix64 stream seeded per table.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_G = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@njit(cache=True, nogil=True, inline="always")
def _uniform(state):
    z = state[0] + _G
    state[0] = z
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return (z >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True, inline="always")
def _wrap(x, bits):
    lim = np.int64(1) << bits
    return ((x + lim) & (2 * lim - 1)) - lim


@njit(cache=True, nogil=True, inline="always")
def _decay(x, keep):
    p = x * keep
    return p >> 12 if p >= 0 else -((-p) >> 12)


@njit(cache=True, nogil=True)
def inputs_and_deliver(sv, y, gen_dim, gen_sign, gen_inv_r, gen_inc, gen_v, gen_offset, colptr, run_row, run_w,
                       run_len, wacc, spikes, acc):
    """Host generators write their spikes into sv; acc <- sum of static synapses over spiking sources.

    Source j's synapses are runs colptr[j] .. colptr[j + 1] - 1: run k adds wacc[run_w[k] .. run_w[k] + run_len[k]
    - 1] to acc[run_row[k] ..] as one contiguous slice (which vectorises). Runs of a shared-weight convolution
    point into one copy of its kernel (the F filters of one kernel offset and channel), so a spike reads
    weights from cache, not an expanded table from memory."""
    for m in range(gen_v.shape[0]):
        z = y[gen_dim[m]] * gen_inv_r[m]
        if z > 1.0:
            z = 1.0
        elif z < -1.0:
            z = -1.0
        g = gen_v[m] + gen_inc[m] * (1.0 + gen_sign[m] * z)
        if g >= 1.0:
            g -= 1.0
            sv[gen_offset + m] = 1
        else:
            sv[gen_offset + m] = 0
        gen_v[m] = g
    for i in range(acc.shape[0]):
        acc[i] = 0
    n = 0
    for j in range(sv.shape[0]):  # branch-free: who spikes is unpredictable (3-4x faster than a branch)
        spikes[n] = j
        n += sv[j] != 0
    for s in range(n):
        j = spikes[s]
        for k in range(colptr[j], colptr[j + 1]):
            r0, w0, m = run_row[k], run_w[k], run_len[k]
            a = acc[r0:r0 + m]
            w = wacc[w0:w0 + m]
            for q in range(m):
                a[q] += w[q]


@njit(cache=True, nogil=True)
def deliver_dense(sv, pre_off, w, shift, rows, acc):
    """acc[rows[k]] += sum_j w[k, j] 2^shift[k] over spiking pre j (a learned table)."""
    for j in range(w.shape[1]):
        if sv[pre_off + j] != 0:
            for k in range(w.shape[0]):
                acc[rows[k]] += w[k, j] << shift[k]


@njit(cache=True, nogil=True)
def compartments(sv, acc, u, v, cnt, ukeep, vkeep, bias, vth, ref, vmin, spiking, acc_bits, state_bits):
    for i in range(acc.shape[0]):
        ui = _wrap(_decay(u[i], ukeep[i]) + _wrap(acc[i], acc_bits), state_bits)
        u[i] = ui
        if spiking[i] == 0:
            continue
        if cnt[i] > 0:
            cnt[i] -= 1
            v[i] = 0
            sv[i] = 0
            continue
        vi = _wrap(_decay(v[i], vkeep[i]) + _wrap(ui + bias[i], state_bits), state_bits)
        if vi < vmin[i]:
            vi = vmin[i]
        if vi > vth[i]:
            sv[i] = 1
            vi = 0
            cnt[i] = ref[i] - 1
        else:
            sv[i] = 0
        v[i] = vi


@njit(cache=True, nogil=True)
def learn(sv, pre_off, step, w, err, err_row, F, trace, count, a2, imp, trace_max, trace_every, weight_every,
          error_scale, error_clip, wmax, rng):
    n = trace.shape[0]
    for j in range(n):
        count[j] += sv[pre_off + j]
    if step % trace_every == 0:
        for j in range(n):
            x = np.floor(trace[j] * a2 + _uniform(rng)) + imp * count[j]
            trace[j] = min(x, trace_max)
            count[j] = 0
    if step % weight_every == 0:
        for k in range(w.shape[0]):
            e = np.floor(err[err_row[k]] * error_scale + 0.5)
            if e > error_clip:
                e = error_clip
            elif e < -error_clip:
                e = -error_clip
            if e == 0.0:
                continue
            f = -F[k] * e
            for j in range(n):
                if trace[j] != 0.0:
                    m = w[k, j] + np.int64(np.floor(f * trace[j] + _uniform(rng)))
                    if m > wmax:
                        m = wmax
                    elif m < -wmax:
                        m = -wmax
                    w[k, j] = m
