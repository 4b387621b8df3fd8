"""Compartment groups and float synapse tables: the chip's part as the chip computes it, before fixed point.

Requires: a built graph (``nef_build``) and ``meta["loihi.chip"]`` with the
profile and partition (pass ``loihi_split``). Ensures: the chip's ``groups``
(numbered in order), ``inputs``, ``tables`` and ``readouts``:

- one group per chip ensemble (its chip neuron constants, input synapse tau);
- one group of 2 K d decode neurons (K on/off pairs a dimension, spiking ReLU)
  per chip -> chip decoded connection unless it goes as full weights
  (``chip_connections: weights``, or the connection's solver asks for weights;
  learned connections always use decode neurons);
- one group of d non-spiking readout compartments per chip -> host connection;
- layer stacks on chip (:mod:`..layers`): one group per neuron layer (its chip
  neuron constants, no input filter: a layer computes from this step's input),
  fed by the table of the linear ops before it (a shared-weight convolution, or
  their composed matrix) from the layer before or from the spikes of the host
  layer before the chip's part (an input of n spike sources), or, where the chip
  runs the stack from its first layer, from 2 n on/off generators of the stack's
  n input values (rate rho (1 +- x / r), r = layer_input_range; the table's
  columns +-W r / (2 rho); the first layer filters them with ONOFF_LAYER_SYNAPSE); the stack's
  linear readout folded into each connection to a chip ensemble (full weights,
  or a relay's decode neurons), and, where the host reads the stack's output, a
  readout group of its d values (no filter; the readout's bias added on the host);
- one input of 2 d on/off host spike generators per host -> chip connection
  (rate rho (1 +- y/radius) Hz, rho = io.input_rate, at most 1/(2 dt)); one
  input of 2 (D + 1) generators per projected ensemble (the host sends its
  projected input, filtered on chip by PROJECTED_SYNAPSE);
- for each PES op, what its learned table needs (on-chip PES: pre-trace
  constants, the error's scale and rows): the rule's ``range`` sizes the learned
  weights (decoders that reach twice the range where the pre ensemble is least
  active) and the error format (error_scale over the range, so errors up to
  1.27 range fit the chip's +-127).

Float model of each table (W in current per Hz of pre activity):
  host input  W[n, (i, on/off)] = +-gain_n E[n, i] / (2 rho)
  weights     W = diag(gain/radius) E[:, post_index] T D   (or the solver's weights)
  decode in   W[(i, k, on/off), j] = +-g_k (R/2) / radius_post (T D)[i, j],  bias g_k R / 2, R = 0.75/dt
  decode out  W[n, (i, k, on/off)] = +-gain_n E[n, i] / s,  s = decode_slope (about R sum_k g_k)
  readout     W = T D (value per Hz); the host reads u / S with the block scale S.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ....ir import PES, Connection, Ensemble, Graph
from ....nef import neurons
from ....ir.layers import LayerNeuron
from .. import chip as chips
from .. import fixed
from .. import layers as chip_layers
from ..sampling import Activity
from .loihi_neurons import NEURON_KERNELS

# the chip filter of a projected input's on/off spikes (the host filtered the connections before projecting;
# unfiltered, the spikes drive the arm's 1000 neurons to ~9x their rates)
PROJECTED_SYNAPSE = 0.005
# the chip filter of the on/off spikes that carry a stack's input values into its first layer (on the cpu the
# layer sees its input unfiltered): unfiltered, each step's input is one of -r, 0, +r a value, and the mean
# outputs of layers_lif.yaml as loihi_lif were 25% off the cpu's at one input (3 ms: 3%, 5 ms: 0.4%)
ONOFF_LAYER_SYNAPSE = 0.005
DECODE_RATE = 0.75  # decode neurons fire at most DECODE_RATE / dt: the best of 0.3-1.0 on the channel,
# and within 8% of the best on three other models (tests/loihi/test_decode_rate.py)


def decode_gains(k: int) -> np.ndarray:
    """Gains of the K on/off decode-neuron pairs of one dimension (different gains, different phases)."""
    return np.linspace(0.5, 1.0, k) if k > 1 else np.array([1.0])


def decode_slope(gk: np.ndarray, R: float, dt: float) -> float:
    """d/dz of sum_k (r_on,k - r_off,k), least squares over z in [-1, 1].

    A decode neuron resets to 0 and loses the overshoot above threshold: under
    spiking input its rate is about f(J) = J / (1 + J dt / 2), not J. The
    on - off difference cancels the even part of f; this slope corrects the gain.
    """
    z = np.linspace(-1, 1, 201)
    f = lambda J: J / (1 + J * dt / 2)  # noqa: E731
    H = sum(f(g * R * (1 + z) / 2) - f(g * R * (1 - z) / 2) for g in gk)
    return float(z @ H / (z @ z))


def _TD(c: Connection) -> np.ndarray:
    D = np.asarray(c.decoders)
    return np.asarray(c.transform) @ D if c.transform is not None else D


def _encoders(post: Ensemble, c: Connection) -> np.ndarray:
    E = np.asarray(post.encoders)
    return E if c.post_index is None else E[:, list(c.post_index)]


def _onoff(W: np.ndarray, axis: int) -> np.ndarray:
    """W with each column (entry along ``axis``) i replaced by the pair +W_i (on), -W_i (off)."""
    return np.repeat(W, 2, axis=axis) * np.resize([1.0, -1.0], W.shape[axis] * 2).reshape(
        [-1 if a == axis else 1 for a in range(W.ndim)])


class Builder:
    """Collects groups, inputs, float tables and readouts in chip order."""

    def __init__(self, graph: Graph, chip: chips.Chip, options):
        self.dt = graph.dt
        self.prof = chips.profile_of(chip)
        self.fmt = self.prof["formats"]
        self.opts = options
        self.ops = graph.by_name()
        self.split = chip.partition
        self.groups: list[chips.Group] = []
        self.inputs: list[chips.SpikeInput] = []
        self.tables: list[chips.FloatTable] = []
        self.readouts: list[chips.Readout] = []
        self.max_rate: dict[str, np.ndarray] = {}
        self.activity = Activity(self.ops, self.dt)
        self.pes = {o.connection: o for o in graph.of_type(PES)}
        self.graph = graph
        self.spike_inputs: list[chips.SpikeInput] = []
        self.stack_inputs: list[chips.SpikeInput] = []  # on/off inputs of stacks whose first layer is on chip
        self.rho = min(float(self.prof["io"]["input_rate"]), 0.5 / self.dt)
        self.stack_out: dict[str, tuple[str, np.ndarray, np.ndarray | None]] = {}  # stack -> (group, M per Hz, c)
        self.extra_bias: dict[str, np.ndarray] = {}  # ensemble -> current from folded readout biases

    def _group(self, name: str, kind: str, source: str, n: int, *, du: int, dv: int, ref: int, vmin: int,
               spiking: bool, cs: float, bias: np.ndarray, tau: float | None = None) -> None:
        offset = sum(g.n for g in self.groups)
        self.groups.append(chips.Group(
            name=name, kind=kind, source=source, n=int(n), offset=offset, du=int(du), dv=int(dv), ref=int(ref),
            vmin=int(vmin), spiking=bool(spiking), cs=float(cs), tau=tau, bias=chips.frozen(bias, float),
            max_rate=chips.frozen(self.max_rate[name], float) if name in self.max_rate else None))

    def _table(self, name: str, conn: Connection, pre: str, pre_kind: str, post: str, W: np.ndarray,
               learned: chips.FloatLearning | None = None) -> None:
        self.tables.append(chips.FloatTable(name=name, conn=conn.name, pre=pre, pre_kind=pre_kind, post=post,
                                            W=chips.frozen(W, float), learned=learned))

    def ensembles(self) -> None:
        taus: dict[str, float | None] = {}
        relayed = set(self.split.relayed)
        for name in self.split.host_to_chip + self.split.chip_to_chip:
            c = self.ops[name]
            if name in relayed:  # its relay filters it; the block's filter is another connection's
                continue
            taus.setdefault(c.post, PROJECTED_SYNAPSE if c.post in self.split.projected else c.synapse)
        for name in self.split.chip:
            e: Ensemble = self.ops[name]
            tau = taus.get(name)
            du = fixed.synapse_du(tau, self.dt)
            dv, ref, cs, vmin = NEURON_KERNELS[e.neuron.kind].config(e.neuron.params(), self.dt, self.fmt)
            J = np.asarray(e.gain) + np.asarray(e.bias)
            self.max_rate[name] = neurons.rates(e.neuron.kind, J, e.neuron.params(), self.dt)
            self._group(name, "ensemble", name, e.n_neurons, du=du, dv=dv, ref=ref, vmin=vmin, spiking=True,
                        cs=cs, bias=e.bias, tau=tau)

    def layers(self) -> None:
        """A group per chip neuron layer and the table into it (module docstring)."""
        by_stack: dict[str, list] = {}
        for name in self.split.layers:
            by_stack.setdefault(self.ops[name].stack, []).append(self.ops[name])
        writer = {o.output: o for o in self.graph.ops if isinstance(o, LayerNeuron)}
        for stack, chip_ops in by_stack.items():
            segs, readout = chip_layers.segments(chip_ops)
            first = segs[0][0][0].input if segs[0][0] else segs[0][1].input
            pre, pre_kind = f"in:{first}", "input"
            host: LayerNeuron | None = writer.get(first)  # the host's last layer: its spikes are the chip's input
            if host is not None:
                s_pre = host.scale
                self.spike_inputs.append(chips.SpikeInput(name=pre, conn=first, dims=host.size, n=host.size,
                                                          rate=0.0, inv_radius=0.0, offset=-1, spikes=True))
            else:  # the stack's input values as on/off spikes: x = r (a_on - a_off) / (2 rho), "s_pre" = 2 rho / r
                r = float(self.opts.layer_input_range)
                s_pre = 2.0 * self.rho / r
                d = int(self.graph.signal_sizes()[first])
                self.stack_inputs.append(chips.SpikeInput(name=pre, conn=first, dims=d, n=2 * d, rate=self.rho,
                                                          inv_radius=1.0 / r, offset=-1))
            for k, (seg, nrn) in enumerate(segs):
                dv, ref, cs, vmin = NEURON_KERNELS[nrn.neuron.kind].config(nrn.neuron.params(), self.dt, self.fmt)
                ratio = nrn.scale / s_pre
                onoff = k == 0 and host is None  # columns (value i, on/off): +-M[:, i]
                conv = chip_layers.single_conv(seg)
                bias = np.zeros(nrn.size)
                if conv is not None:
                    if conv.bias is not None:
                        bias = nrn.scale * np.tile(np.asarray(conv.bias, float), nrn.size // conv.out_shape[2])
                    kern, (H, W_, C) = ratio * np.asarray(conv.kernel, float), conv.in_shape
                    self.tables.append(chips.FloatConvTable(
                        name=f"{conv.name}:conv", conn=conv.name, pre=pre, pre_kind=pre_kind, post=nrn.name,
                        kernel=chips.frozen(_onoff(kern, axis=2) if onoff else kern),
                        in_shape=(H, W_, 2 * C) if onoff else tuple(conv.in_shape),
                        out_shape=tuple(conv.out_shape), strides=tuple(conv.strides), pads=tuple(conv.pads)))
                else:
                    M, c = chip_layers.compose(seg)
                    if c is not None:
                        bias = nrn.scale * c
                    self.tables.append(chips.FloatTable(name=f"{seg[0].name}:table", conn=seg[0].name, pre=pre,
                                                        pre_kind=pre_kind, post=nrn.name,
                                                        W=chips.frozen(_onoff(ratio * M, axis=1) if onoff
                                                                       else ratio * M, float)))
                tau = ONOFF_LAYER_SYNAPSE if onoff else None  # on/off spikes filtered: module docstring
                self._group(nrn.name, "layer", nrn.name, nrn.size, du=fixed.synapse_du(tau, self.dt), dv=dv, ref=ref,
                            vmin=vmin, spiking=True, cs=cs, bias=bias, tau=tau)
                pre, pre_kind, s_pre = nrn.name, "group", nrn.scale
            if readout:
                M, c = chip_layers.compose(readout)
            else:
                M, c = np.eye(segs[-1][1].size), None
            self.stack_out[stack] = (pre, M / s_pre, c)

    def stack_readouts(self) -> None:
        """A readout group of each chip stack whose output the host reads (probes, host connections)."""
        host = [self.ops[n] for n in self.split.host]
        for stack, (pre, M, c) in self.stack_out.items():
            if not any(stack in o.reads for o in host):
                continue
            d = M.shape[0]
            grp = f"out:{stack}"
            last = next(o for o in self.graph.ops if getattr(o, "output", None) == stack)
            self._group(grp, "readout", last.name, d, du=fixed.NO_FILTER_DU, dv=0, ref=1,
                        vmin=-(2 ** self.fmt["state_bits"]), spiking=False, cs=1.0, bias=np.zeros(d))
            self.tables.append(chips.FloatTable(name=f"{stack}:readout", conn=last.name, pre=pre, pre_kind="group",
                                                post=grp, W=chips.frozen(M, float)))
            self.readouts.append(chips.Readout(conn=stack, group=grp, source=f"{stack}:fromchip", size=d,
                                               offset=None if c is None else chips.frozen(c, float)))

    def host_inputs(self) -> None:
        rho = self.rho
        done = set()
        for name in self.split.host_to_chip:
            c: Connection = self.ops[name]
            post: Ensemble = self.ops[c.post]
            proj = post.projection if c.post in self.split.projected else None
            if proj is not None:  # one input for all the connections into the ensemble, named by it
                if c.post in done:
                    continue
                done.add(c.post)
                name, E = c.post, np.asarray(post.encoders)
            else:
                E = _encoders(post, c)
            d = E.shape[1]
            W = np.zeros((post.n_neurons, 2 * d))
            W[:, 0::2] = np.asarray(post.gain)[:, None] * E / (2 * rho)
            W[:, 1::2] = -W[:, 0::2]
            inp = f"in:{name}"
            if name in self.split.relayed:  # on/off spikes -> relay (its own filter) -> the post's block
                self.inputs.append(chips.SpikeInput(name=inp, conn=name, dims=d, n=2 * d, rate=rho,
                                                    inv_radius=1.0 / post.radius, offset=-1))
                K, R = int(self.prof["io"]["decode_pairs"]), DECODE_RATE / self.dt
                gk = decode_gains(K)
                sign, gain_rows, dim_rows = np.tile([1.0, -1.0], d * K), np.tile(np.repeat(gk, 2), d), \
                    np.repeat(np.arange(d), 2 * K)
                Win = np.zeros((2 * K * d, 2 * d))
                Win[np.arange(2 * K * d), 2 * dim_rows] = sign * gain_rows * R / (4 * rho)
                Win[np.arange(2 * K * d), 2 * dim_rows + 1] = -sign * gain_rows * R / (4 * rho)
                self._relay(c, post, f"rel:{name}", inp, "input", Win, None, fixed.synapse_du(c.synapse, self.dt),
                            E, dim_rows)
                continue
            self.inputs.append(chips.SpikeInput(
                name=inp, conn=name, dims=d, n=2 * d, rate=rho, inv_radius=1.0 / post.radius, offset=-1,  # build()
                means=None if proj is None else chips.frozen(proj.means, float),
                scales=None if proj is None else chips.frozen(proj.scales, float)))
            self._table(f"{inp}>{c.post}", c, inp, "input", c.post, W)

    def chip_to_chip(self) -> None:
        K = int(self.prof["io"]["decode_pairs"])
        gk = decode_gains(K)
        R = DECODE_RATE / self.dt
        for name in self.split.chip_to_chip:
            c: Connection = self.ops[name]
            post: Ensemble = self.ops[c.post]
            relay = name in self.split.relayed  # decode neurons that filter with the connection's own synapse
            if c.pre in self.stack_out:
                self._from_stack(c, post, relay, gk, K, R)
                continue
            full = c.weights is not None or (not relay and self.opts.chip_connections == "weights" and not c.learned)
            if full:
                if c.weights is not None:
                    W = np.asarray(c.weights)
                else:
                    W = (np.asarray(post.gain) / post.radius)[:, None] * (_encoders(post, c) @ _TD(c))
                self._table(f"{name}:weights", c, c.pre, "group", c.post, W)
                continue
            TD = _TD(c)
            d = TD.shape[0]
            sign = np.tile([1.0, -1.0], d * K)
            gain_rows = np.tile(np.repeat(gk, 2), d)
            dim_rows = np.repeat(np.arange(d), 2 * K)
            rho = sign * gain_rows * (R / 2) / post.radius
            learned = self._learned(c, rho, dim_rows) if c.learned else None
            self._relay(c, post, f"dec:{name}", c.pre, "group", rho[:, None] * TD[dim_rows], learned,
                        fixed.synapse_du(c.synapse, self.dt) if relay else fixed.NO_FILTER_DU,
                        _encoders(post, c), dim_rows)

    def _from_stack(self, c: Connection, post: Ensemble, relay: bool, gk: np.ndarray, K: int, R: float) -> None:
        """A chip stack's output into a chip ensemble: its readout folded into the connection's table."""
        pre, M, const = self.stack_out[c.pre]
        idx = list(c.pre_index) if c.pre_index is not None else slice(None)
        T = np.asarray(c.transform) if c.transform is not None else np.eye(M[idx].shape[0])
        TD = T @ M[idx]
        E = _encoders(post, c)
        if const is not None:  # y = M a / s + c: the constant's current joins the ensemble's bias
            b = (np.asarray(post.gain) / post.radius) * (E @ (T @ const[idx]))
            self.extra_bias[post.name] = self.extra_bias.get(post.name, 0.0) + b
        if not relay:
            W = (np.asarray(post.gain) / post.radius)[:, None] * (E @ TD)
            self._table(f"{c.name}:weights", c, pre, "group", c.post, W)
            return
        d = TD.shape[0]
        sign, gain_rows = np.tile([1.0, -1.0], d * K), np.tile(np.repeat(gk, 2), d)
        dim_rows = np.repeat(np.arange(d), 2 * K)
        rho = sign * gain_rows * (R / 2) / post.radius
        self._relay(c, post, f"dec:{c.name}", pre, "group", rho[:, None] * TD[dim_rows], None,
                    fixed.synapse_du(c.synapse, self.dt), E, dim_rows)

    def _relay(self, c: Connection, post: Ensemble, dec: str, pre: str, pre_kind: str, Win: np.ndarray,
               learned, du: int, E: np.ndarray, dim_rows: np.ndarray) -> None:
        """2 K d decode neurons (on/off pairs, K gains a dimension) fed by table Win with input filter du, and
        their table into ``post`` (module docstring: decode in / decode out)."""
        K, R = int(self.prof["io"]["decode_pairs"]), DECODE_RATE / self.dt
        gk = decode_gains(K)
        d = len(dim_rows) // (2 * K)
        sign, gain_rows = np.tile([1.0, -1.0], d * K), np.tile(np.repeat(gk, 2), d)
        self.max_rate[dec] = np.full(2 * K * d, gain_rows * R)
        self._group(dec, "decode", c.name, 2 * K * d, du=du, dv=0, ref=1, vmin=-(2 ** self.fmt["state_bits"]),
                    spiking=True, cs=self.dt, bias=gain_rows * R / 2)
        self._table(f"{c.name}:decode" if pre_kind == "group" else f"{pre}>{dec}", c, pre, pre_kind, dec, Win,
                    learned)
        Wout = (np.asarray(post.gain)[:, None] * E[:, dim_rows]) * sign[None, :] / decode_slope(gk, R, self.dt)
        self._table(f"{dec}>{c.post}", c, dec, "group", c.post, Wout)

    def chip_to_host(self) -> None:
        for name in self.split.chip_to_host:
            c: Connection = self.ops[name]
            TD = _TD(c)
            d = TD.shape[0]
            grp = f"out:{name}"
            self._group(grp, "readout", name, d, du=fixed.synapse_du(c.synapse, self.dt), dv=0, ref=1,
                        vmin=-(2 ** self.fmt["state_bits"]), spiking=False, cs=1.0, bias=np.zeros(d), tau=c.synapse)
            learned = self._learned(c, np.ones(d), np.arange(d)) if c.learned else None
            self._table(f"{name}:readout", c, c.pre, "group", grp, TD, learned)
            self.readouts.append(chips.Readout(conn=name, group=grp, source=f"{name}:fromchip", size=d))

    def _learned(self, c: Connection, rho: np.ndarray, err_row: np.ndarray) -> chips.FloatLearning:
        r: PES = self.pes[c.name]
        lf = self.prof["learning"]
        T = lf["trace_every"] * self.dt
        a2 = math.exp(-T / r.pre_synapse) if r.pre_synapse else 0.0
        rmax = 1.5 * max(float(np.max(self.max_rate[c.pre])), 1.0)
        imp = int(np.clip(math.floor(lf["trace_max"] * (1 - a2 ** (1.0 / (rmax * T)))), 1, lf["trace_max"]))
        q = imp * T / (1 - a2)  # trace units per Hz of pre activity
        mean_rate = max(float(np.mean(self.max_rate[c.pre])), 1.0)
        # Decoders of size w_est reach twice the rule's range where the pre ensemble is least active
        # (10th percentile of its summed rate over its sample points), and 8 x range for a dense ensemble.
        w_est = r.range * max(8.0 / (r.n_pre * mean_rate), 2.0 / self.activity.sparse_rate(c.pre))
        return chips.FloatLearning(
            pes=r.name, error=r.error, error_index=tuple(r.error_index) if r.error_index else None,
            rho=chips.frozen(rho, float), err_row=chips.frozen(err_row, np.int64), a2=float(a2), imp=imp,
            q=float(q), range=float(r.range), kappa=float(r.learning_rate), n_pre=int(r.n_pre), w_est=float(w_est),
            error_scale=float(self.prof["learning"]["error_scale"]) / r.range)

    def build(self, chip: chips.Chip) -> chips.Chip:
        self.ensembles()
        self.layers()
        self.host_inputs()
        self.chip_to_chip()
        self.chip_to_host()
        self.stack_readouts()
        self.groups = [dataclasses.replace(g, bias=chips.frozen(np.asarray(g.bias) + self.extra_bias[g.name], float))
                       if g.name in self.extra_bias else g for g in self.groups]
        src = sum(g.n for g in self.groups)
        inputs = []
        for i in self.inputs + self.stack_inputs + self.spike_inputs:  # on/off generators first, then host spikes
            inputs.append(dataclasses.replace(i, offset=src))
            src += i.n
        return dataclasses.replace(chip, groups=tuple(self.groups), inputs=tuple(inputs), tables=tuple(self.tables),
                                   readouts=tuple(self.readouts))


def run(graph: Graph, ctx) -> Graph:
    chip = chips.require(graph, "loihi_groups", "loihi_split", ctx.source)
    return chips.put(graph, Builder(graph, chip, ctx.options).build(chip), "loihi_groups")
