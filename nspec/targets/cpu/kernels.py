"""Compiled step kernels of the ``cpu`` target (numba, cached on disk).

Every kernel works on the engine's flat signal buffer ``buf`` through index
arrays planned once at build time; the plan strings them into a program that
one compiled call runs a step (:func:`run`). Sparse matrices are
column-compressed over buffer positions; spiking sources are visited through
the step's spike list, so they cost only their spikes.

Neurons: ``NEURON_KERNELS`` (nspec/targets/cpu/neurons.py, which a compile reads
without loading numba) registers each neuron kind the target runs: its kernel id
(its branch of :func:`step_neurons`), its constants for a given parameter set and
dt (at most ``N_CONST``, computed once at build time), and how many rows of extra
state it keeps besides the voltage. What each kind
computes is its definition in ``nspec.kinds.neurons``; the kernels compute the
same (tested against the reference steps), arranged to vectorise:

lif          the refractory clock r is kept as c = exp((r - dt)/tau_rc) (see the lif branch)
lif          v <- max(v, min_voltage) where it did not fire
loihi_lif    counter c: while c > 0: c -= 1, v = 0; else v <- max(v keep + J (1 - keep), min_voltage);
             spike if v > 1: output 1/dt, v <- 0, c <- round(tau_ref/dt)

Every compiled function that calls another lives in this file: numba's disk
cache notices changes to a function's own file only, so a kernel calling into
another file would go on running that file's old code after an edit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...kinds.neurons import NEURONS
from .neurons import NEURON_KERNELS, lif_constants  # noqa: F401 - the table, re-exported beside its kernels

# Reassociation lets numba vectorise the sums (no NaN/inf shortcuts are taken:
# only the reassociation and contraction flags are on). Results stay
# deterministic for a given machine, which is all bit-identical reruns need.
FAST = {"reassoc", "contract"}

# Filter states below this are set to 0: a decaying state would otherwise sink
# into subnormal floats, where every operation is tens of times slower.
TINY = 1e-30


# --------------------------------------------------------------------------- neurons
N_CONST = 6  # constants per ensemble (seg_p columns)
LIF, LIF_RATE, RELU, SPIKING_RELU, LOIHI_LIF, LOIHI_SPIKING_RELU, ADAPTIVE_LIF, ADAPTIVE_LIF_RATE = range(8)


def constants(kind: str, params: dict, dt: float) -> tuple[float, ...]:
    """The kind's kernel constants, padded with zeros to N_CONST (parameters left out take their defaults)."""
    c = tuple(float(x) for x in NEURON_KERNELS[kind].constants(NEURONS[kind].params(params), dt))
    return c + (0.0,) * (N_CONST - len(c))


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lif_rate(J, out, tau_rc, tau_ref):
    for i in range(J.shape[0]):
        out[i] = 1.0 / (tau_ref + tau_rc * math.log1p(1.0 / (J[i] - 1.0))) if J[i] > 1.0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _adapt(out, a, inc, adaptation):
    for i in range(out.shape[0]):
        adaptation[i] += a * (inc * out[i] - adaptation[i])


@njit(cache=True, nogil=True, error_model="numpy")
def step_neurons(kind, J, out, pos, v, s1, s2, p0, p1, p2, p3, p4, p5, dt, spikes, n_spikes):
    """One step of len(J) neurons of one kind; activities go to ``out``.

    v: voltages; s1, s2: the kind's extra state rows; p0..p5: its constants (see NEURON_KERNELS;
    scalars, not an array: a small ensemble's step is dominated by what a call costs).
    A spiking neuron i that fires appends pos + i (its buffer position) to ``spikes``
    (count in n_spikes[0]), which needs a slot for every spiking neuron of the step and
    one spare. J may be overwritten.
    """
    inv = 1.0 / dt
    n = J.shape[0]
    ns = n_spikes[0]
    if kind == LIF or kind == ADAPTIVE_LIF:  # s1: the lif clock; adaptive_lif: s2 the adaptation n
        if kind == ADAPTIVE_LIF:
            for i in range(n):
                J[i] -= s2[i]
        # s1 holds c = exp((r - dt) / tau_rc) for the refractory clock r (0 once r <= 0 is
        # reached), so that the clock's step r <- r - dt is c <- c k (k = exp(-dt/tau_rc)),
        # the partial integration 1 - exp(-(dt - r)/tau_rc) is 1 - c, and the clock set at a
        # spike, r = tau_ref + dt + tau_rc log1p(-(x - 1)/(J - 1)), is
        # c = exp(tau_ref/tau_rc) (J - x)/(J - 1): the same arithmetic as the clock in seconds
        # without a logarithm or exponential a spike. The pass over the neurons is then
        # branch-free and vectorises (branches on who spikes are unpredictable: a branchy
        # loop is 10x slower); a second, branch-free pass lists the spikes.
        for i in range(n):
            c = s1[i] * p1
            g = p0 if c <= p1 else (1.0 - c if c < 1.0 else 0.0)  # full, part of the step, none
            Ji = J[i]
            x = v[i] + (Ji - v[i]) * g
            x = p3 if x < p3 else x  # p3: the floor min_voltage (below 1: it never makes a spike)
            fire = x > 1.0
            out[i] = inv if fire else 0.0
            s1[i] = p2 * (Ji - x) / (Ji - 1.0) if fire else (c if c >= 1.0 else 0.0)
            v[i] = 0.0 if fire else x
        for i in range(n):
            spikes[ns] = pos + i  # the list keeps a spare last slot
            ns += out[i] != 0.0
        if kind == ADAPTIVE_LIF:
            _adapt(out, p4, p5, s2)
    elif kind == LIF_RATE:
        _lif_rate(J, out, p0, p1)
    elif kind == RELU:
        for i in range(n):
            out[i] = J[i] if J[i] > 0.0 else 0.0
    elif kind == SPIKING_RELU:  # (these passes are branch-free too, spikes listed after: 3-4x faster)
        for i in range(n):
            x = v[i] + (J[i] if J[i] > 0.0 else 0.0) * dt
            k = np.floor(x)  # a float: math.floor would make an int64 of an inf
            v[i] = x - k
            out[i] = k * inv
        for i in range(n):
            spikes[ns] = pos + i
            ns += out[i] > 0.0
    elif kind == LOIHI_LIF:  # s1: refractory steps left
        keep, steps, floor = p0, p1, p2
        for i in range(n):
            ref = s1[i] > 0.0
            x = v[i] * keep + J[i] * (1.0 - keep)
            x = floor if x < floor else x
            fire = (x > 1.0) & (not ref)
            out[i] = inv if fire else 0.0
            s1[i] = s1[i] - 1.0 if ref else (steps if fire else s1[i])
            v[i] = 0.0 if ref | fire else x
        for i in range(n):
            spikes[ns] = pos + i
            ns += out[i] != 0.0
    elif kind == LOIHI_SPIKING_RELU:
        for i in range(n):
            x = v[i] + J[i] * dt
            x = 0.0 if x < 0.0 else x
            fire = x >= 1.0
            out[i] = inv if fire else 0.0
            v[i] = 0.0 if fire else x
        for i in range(n):
            spikes[ns] = pos + i
            ns += out[i] != 0.0
    elif kind == ADAPTIVE_LIF_RATE:  # s1: the adaptation n
        for i in range(n):
            J[i] -= s1[i]
        _lif_rate(J, out, p0, p1)
        _adapt(out, p2, p3, s1)
    n_spikes[0] = ns


@njit(cache=True, nogil=True, fastmath=FAST)
def ensembles(kind, buf, seg_in, seg_dim, seg_row, seg_direct, seg_p, enc, bias, J, act_lo, v, state, dt,
              spikes, n_spikes):
    """Encode and step a group's ensembles (one neuron kind), one ensemble at a time.

    Ensemble s owns rows seg_row[s]:seg_row[s+1]; its current is
    J = bias + enc . buf[seg_in[s] : seg_in[s] + seg_dim[s]] (+ buf[seg_direct[s] + row]
    where seg_direct[s] >= 0: full-weight input). ``enc`` holds each ensemble's encoders
    (gain/radius folded in) transposed, (d, rows) row-major, one ensemble after another,
    so the inner loops run along neurons. seg_p[s] holds the kind's constants and
    ``state`` its extra state rows, each as long as J (see :mod:`.neurons`). Activities go to buf[act_lo + row]; a spiking neuron's buffer
    position is appended to ``spikes`` (count in n_spikes[0]) for event-driven decoding.
    (Inner loops index zero-based slices: that is what lets them vectorise.)
    """
    e = 0
    tot = J.shape[0]
    for s in range(seg_in.shape[0]):
        r0 = seg_row[s]
        r1 = seg_row[s + 1]
        n = r1 - r0
        Js = J[r0:r1]
        bs = bias[r0:r1]
        lo = seg_in[s]
        d = seg_dim[s]
        if d > 0:  # the bias and the first dimension in one pass
            x = buf[lo]
            es = enc[e:e + n]
            for i in range(n):
                Js[i] = bs[i] + es[i] * x
        else:
            Js[:] = bs
        e += n * min(d, 1)
        for k in range(1, d):
            x = buf[lo + k]
            if x != 0.0:
                es = enc[e:e + n]
                for i in range(n):
                    Js[i] += es[i] * x
            e += n
        d0 = seg_direct[s]
        if d0 >= 0:
            Js += buf[d0:d0 + n]
        step_neurons(kind, Js, buf[act_lo + r0:act_lo + r1], act_lo + r0, v[r0:r1], state[r0:r1],
                     state[tot + r0:tot + r1], seg_p[s, 0], seg_p[s, 1], seg_p[s, 2], seg_p[s, 3],
                     seg_p[s, 4], seg_p[s, 5], dt, spikes, n_spikes)


@njit(cache=True, nogil=True, fastmath=FAST)
def accumulate(buf, cols, colptr, rows, data, ev_lo, ev_span, ev_col, ev_ptr, ev_rows, ev_data, spikes, n_spikes,
               target):
    """target[rows[p]] += data[p] * buf[cols[j]] for each column j (column-compressed), then the same
    for the spiking columns, visited through this step's spikes: a spike at buffer position q,
    0 <= q - ev_lo < ev_span, is column ev_col[q - ev_lo] (-1: not in this matrix) of
    (ev_ptr, ev_rows, ev_data), or column q - ev_lo where ev_col is empty (every position
    of the span is a column)."""
    for j in range(cols.shape[0]):
        x = buf[cols[j]]
        if x != 0.0:
            for p in range(colptr[j], colptr[j + 1]):
                target[rows[p]] += data[p] * x
    mapped = ev_col.shape[0] > 0
    for s in range(n_spikes[0]):
        q = spikes[s]
        j = q - ev_lo
        if j < 0 or j >= ev_span:
            continue
        if mapped:
            j = ev_col[j]
            if j < 0:
                continue
        x = buf[q]
        for p in range(ev_ptr[j], ev_ptr[j + 1]):
            target[ev_rows[p]] += ev_data[p] * x


@njit(cache=True, nogil=True)
def deliver(buf, acc_lo, acc_hi, y, y_pos, n_spikes):
    """Start of a step: no spikes yet, accumulators <- 0, then each synapse state into its place."""
    n_spikes[0] = 0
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


@njit(cache=True, nogil=True)
def state_space(y, u, x, A, B, Cs, Ds, w):
    """Per synapse k (state x[k n:(k + 1) n]): y[k] = Cs.x + Ds u[k], then x <- A x + B u[k], u[k] <- 0.

    w (n) is scratch for the new state. Flushes as lowpass does (|value| <= TINY -> 0)."""
    n = B.shape[0]
    for k in range(y.shape[0]):
        s = x[k * n:(k + 1) * n]
        out = Ds * u[k]
        for i in range(n):
            out += Cs[i] * s[i]
        y[k] = out if abs(out) > TINY else 0.0
        for i in range(n):
            acc = B[i] * u[k]
            for j in range(n):
                acc += A[i, j] * s[j]
            w[i] = acc
        for i in range(n):
            s[i] = w[i] if abs(w[i]) > TINY else 0.0
        u[k] = 0.0


@njit(cache=True, nogil=True, fastmath=FAST)
def dense_out(buf, D, pre_lo, target, tpos, spikes, n_spikes, events):
    """target[tpos[k]] += sum_j D[k, j] buf[pre_lo + j] (a learned connection's decoders).

    With ``events`` (a spiking pre) only this step's spikes in pre_lo:pre_lo + n are visited."""
    n = D.shape[1]
    if events:
        for s in range(n_spikes[0]):
            j = spikes[s] - pre_lo
            if 0 <= j < n:
                x = buf[spikes[s]]
                for k in range(D.shape[0]):
                    target[tpos[k]] += D[k, j] * x
        return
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
def probe(buf, pos, decay, gain, state, row):
    """state <- decay state + (1 - decay) gain buf[pos]; row <- state."""
    for k in range(pos.shape[0]):
        x = decay[k] * state[k] + (1.0 - decay[k]) * (gain[k] * buf[pos[k]])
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


# -- the step program --------------------------------------------------------------------------
# The plan compiles into instructions over three arrays: the signal buffer ``buf``, an int
# pool ``I`` and a float pool ``F`` (constants, scratch and state the kernels keep). An
# instruction is one row of ``code``: an opcode and up to WIDTH - 1 arguments, mostly
# offsets into the pools. ``run`` executes a range of rows, so a step is one compiled call
# between the pieces of host Python (nodes, layers) a network may have.

WIDTH = 16
SOURCES, DELIVER, PROJECT, ENSEMBLES, ACCUMULATE, DENSE_OUT, LOWPASS, PES, PROBE, CHECK, STATE_SPACE = range(1, 12)


@njit(cache=True, nogil=True)
def run(code, I, F, buf, lo, hi, dt, sp, n_sp, ns, k, rec, i):
    """Execute code[lo:hi]; I[sp:sp + n_sp] holds the step's spike list, I[ns] its length.

    k: the row of the timed-source table this step reads; probes write row i of ``rec``.
    Returns False, having changed nothing, where a CHECK (the program's first
    instruction) finds a host input value that is NaN or inf."""
    spikes = I[sp:sp + n_sp]
    n_spikes = I[ns:ns + 1]
    for pc in range(lo, hi):
        c = code[pc]
        op = c[0]
        if op == SOURCES:  # table (rows of n), n, positions
            n = c[2]
            row = F[c[1] + k * n:c[1] + (k + 1) * n]
            pos = I[c[3]:c[3] + n]
            for j in range(n):
                buf[pos[j]] = row[j]
        elif op == PROBE:  # n, positions, decay, gain, state
            n = c[1]
            probe(buf, I[c[2]:c[2] + n], F[c[3]:c[3] + n], F[c[4]:c[4] + n], F[c[5]:c[5] + n], rec[i])
        elif op == DELIVER:  # acc_lo, acc_hi, y, n, y_pos
            deliver(buf, c[1], c[2], F[c[3]:c[3] + c[4]], I[c[5]:c[5] + c[4]], n_spikes)
        elif op == PROJECT:  # src, dst, d, means, scales
            project(buf, c[1], c[2], c[3], F[c[4]:c[4] + c[3]], F[c[5]:c[5] + c[3]])
        elif op == ENSEMBLES:  # kind, n_seg, segs, p, enc, n_enc, bias, n, J, act_lo, v_lo, state, state rows
            n_seg, s0, n = c[2], c[3], c[8]
            ensembles(c[1], buf, I[s0:s0 + n_seg], I[s0 + n_seg:s0 + 2 * n_seg], I[s0 + 2 * n_seg:s0 + 3 * n_seg + 1],
                      I[s0 + 3 * n_seg + 1:s0 + 4 * n_seg + 1],
                      F[c[4]:c[4] + N_CONST * n_seg].reshape((n_seg, N_CONST)),
                      F[c[5]:c[5] + c[6]], F[c[7]:c[7] + n], F[c[9]:c[9] + n], c[10], buf[c[11]:c[11] + n],
                      F[c[12]:c[12] + max(c[13], 1) * n], dt, spikes, n_spikes)
        elif op == ACCUMULATE:  # into F?, cols, n_cols, colptr, rows, data, nnz,
            #                     ev_lo, ev_col, n_ev_col, ev_ptr, ev_rows, ev_data, ev_nnz, ev_span
            target = F if c[1] else buf
            nc, ne = c[3], c[10]
            accumulate(buf, I[c[2]:c[2] + nc], I[c[4]:c[4] + nc + 1], I[c[5]:c[5] + c[7]], F[c[6]:c[6] + c[7]],
                       c[8], c[15], I[c[9]:c[9] + ne], I[c[11]:], I[c[12]:c[12] + c[14]],
                       F[c[13]:c[13] + c[14]], spikes, n_spikes, target)
        elif op == DENSE_OUT:  # into F?, D, k, n, pre_lo, tpos, events
            target = F if c[1] else buf
            k, n = c[3], c[4]
            dense_out(buf, F[c[2]:c[2] + k * n].reshape((k, n)), c[5], target, I[c[6]:c[6] + k], spikes, n_spikes,
                      c[7] != 0)
        elif op == LOWPASS:  # y, u, decay, n
            lowpass(F[c[1]:c[1] + c[4]], F[c[2]:c[2] + c[4]], F[c[3]:c[3] + c[4]])
        elif op == PES:  # D, k, n, trace, pre_lo, err, consts (decay, scale)
            k, n = c[2], c[3]
            pes(buf, F[c[1]:c[1] + k * n].reshape((k, n)), F[c[4]:c[4] + n], c[5], I[c[6]:c[6] + k], F[c[7]],
                F[c[7] + 1])
        elif op == CHECK:  # n, positions: the host inputs, finite before anything runs
            for j in range(c[2], c[2] + c[1]):
                if not math.isfinite(buf[I[j]]):
                    return False
        elif op == STATE_SPACE:  # y, u, x, m, n, A, B, Cs, Ds, scratch
            m, n = c[4], c[5]
            state_space(F[c[1]:c[1] + m], F[c[2]:c[2] + m], F[c[3]:c[3] + m * n], F[c[6]:c[6] + n * n].reshape((n, n)),
                        F[c[7]:c[7] + n], F[c[8]:c[8] + n], F[c[9]], F[c[10]:c[10] + n])
    return True


@njit(cache=True, nogil=True)
def neuron_layer(kind, buf, lo_in, lo_out, scale, J, v, state, p, dt, spikes, n_spikes):
    """out = G(scale * in) / scale on buf[lo_out:], G one step of the neuron kind; returns sum of G (Hz).

    spikes, n_spikes: the kernel's spike-list scratch (a layer's spikes are not listed)."""
    n = J.shape[0]
    for i in range(n):
        J[i] = scale * buf[lo_in + i]
    out = buf[lo_out:lo_out + n]
    n_spikes[0] = 0
    step_neurons(kind, J, out, 0, v, state[:n], state[n:], p[0], p[1], p[2], p[3], p[4], p[5], dt, spikes,
                 n_spikes)
    total = 0.0
    inv = 1.0 / scale
    for i in range(n):
        total += out[i]
        out[i] *= inv
    return total
