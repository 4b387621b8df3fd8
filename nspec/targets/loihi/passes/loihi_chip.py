"""Chip build: compartments, synapse tables, blocks and fixed-point values for the chip's part.

Requires: a built graph (``nef_build``) with ``meta["loihi.split"]`` and
``meta["loihi.profile"]`` (pass ``loihi_split``). Ensures: ``meta["loihi.chip"]``
holds, in the profile's number formats,

- groups: one per chip ensemble; one of 2 K d decode neurons (K on/off pairs a
  dimension, spiking ReLU) per chip -> chip decoded connection unless it goes as
  full weights (``chip_connections: weights``, or the connection's solver asks for
  weights; learned connections always use decode neurons); one of d non-spiking
  readout compartments per chip -> host connection;
- inputs: 2 d on/off host spike generators per host -> chip connection
  (rate rho (1 +- y/radius) Hz, rho = io.input_rate, at most 1/(2 dt));
- blocks: each group split into blocks that fit one core (compartments, input
  and output axons, synapse memory under the dense cost bound): whole blocks
  first, then the remainder, so that remainders can share cores;
- tables: one synapse table per (connection part, post block), integer
  mantissas scaled per block as in :mod:`..fixed`, with an exponent per pre
  column (its axon's synapse format), so a pre neuron with small weights keeps
  its 8 bits (one exponent for the whole table left the typical decoder of the
  rover's steering 1-2 of 127); a readout's scale leaves room for the values it
  can reach (mean + 6 sd over the ensemble's sampled activity), not the worst
  case sum |W| max_rate;
- learning: for each PES op, the learned table's per-row update factors and the
  pre-trace constants (REFERENCE section 2, "On-chip PES"); the rule's ``range``
  sizes the learned weights (their exponent: decoders that reach twice the range
  where the pre ensemble is least active) and the error format (error_scale over
  the range, so errors up to 1.27 range fit the chip's +-127).

Float model of each table (W in current per Hz of pre activity):
  host input  W[n, (i, on/off)] = +-gain_n E[n, i] / (2 rho)
  weights     W = diag(gain/radius) E[:, post_index] T D   (or the solver's weights)
  decode in   W[(i, k, on/off), j] = +-g_k (R/2) / radius_post (T D)[i, j],  bias g_k R / 2, R = 0.75/dt
  decode out  W[n, (i, k, on/off)] = +-gain_n E[n, i] / s,  s = decode_slope (about R sum_k g_k)
  readout     W = T D (value per Hz); the host reads u / S with the block scale S.
Raises NS402 when a group cannot be split to fit (fan-in over the input axons
of a core, synapse memory for one compartment), naming the spec line.
"""

from __future__ import annotations

import math

import numpy as np

from .... import seeds
from ....diagnostics import Diagnostic, NSpecError
from ....ir import PES, Connection, Ensemble, Graph
from ....nef import neurons
from ....passes.nef_build import build_ensemble
from .. import fixed, meta
from .. import profile as profiles
from ..cost import dense_words


DECODE_RATE = 0.75  # decode neurons fire at most DECODE_RATE / dt (0.75: measured best of 0.3-1.0 on the channel)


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


EVAL_POINTS = 2048  # points of an ensemble where its decoded values are estimated


class Builder:
    def __init__(self, graph: Graph, prof: profiles.Profile, options: dict, source: dict):
        self.g = graph
        self.dt = graph.dt
        self.prof = prof
        self.fmt = prof["formats"]
        self.opts = options
        self.source = source
        self.ops = graph.by_name()
        self.split = meta.get(graph, "loihi.split")
        self.groups: dict[str, dict] = {}
        self.inputs: list[dict] = []
        self.ftables: list[dict] = []
        self.readouts: list[dict] = []
        self.max_rate: dict[str, np.ndarray] = {}
        self._rates: dict[str, np.ndarray] = {}
        self._pts: dict[str, np.ndarray] = {}
        self.pes = {o.connection: o for o in graph.of_type(PES)}

    # -- groups -----------------------------------------------------------------
    def _group(self, name: str, kind: str, source: str, n: int, *, du: int, dv: int, ref: int, vmin: int,
               spiking: bool, cs: float, bias: np.ndarray, tau: float | None = None) -> dict:
        g = dict(name=name, kind=kind, source=source, n=int(n), du=int(du), dv=int(dv), ref=int(ref),
                 vmin=int(vmin), spiking=bool(spiking), cs=float(cs), bias=np.asarray(bias, float), tau=tau)
        self.groups[name] = g
        return g

    def _ensemble_groups(self) -> None:
        taus: dict[str, float | None] = {}
        for name in self.split["host_to_chip"] + self.split["chip_to_chip"]:
            c = self.ops[name]
            taus.setdefault(c.post, c.synapse)
        low = -(2 ** self.fmt["state_bits"])
        for name in self.split["chip"]:
            e: Ensemble = self.ops[name]
            tau = taus.get(name)
            du = fixed.synapse_du(tau, self.dt)
            if e.neuron.kind == "loihi_lif":
                dv = fixed.loihi_decay(e.neuron.tau_rc, self.dt)
                ref = min(fixed.loihi_refractory_steps(e.neuron.tau_ref, self.dt), self.fmt["refractory_max"])
                cs, vmin = dv / 4096.0, 0  # v >= 0 (as Nengo's LIF); also keeps v from wrapping
            else:  # loihi_spiking_relu: no leak, no hold, v >= 0 as on the cpu target
                dv, ref, cs, vmin = 0, 1, self.dt, 0
            self._group(name, "ensemble", name, e.n_neurons, du=du, dv=dv, ref=ref, vmin=vmin, spiking=True,
                        cs=cs, bias=e.bias, tau=tau)
            J = np.asarray(e.gain) + np.asarray(e.bias)
            self.max_rate[name] = neurons.rates(e.neuron.kind, J, e.neuron.params(), self.dt)

    # -- tables -----------------------------------------------------------------------
    def _table(self, name: str, conn: Connection, pre: str, pre_kind: str, post: str, W: np.ndarray,
               learned: dict | None = None) -> None:
        self.ftables.append(dict(name=name, conn=conn.name, pre=pre, pre_kind=pre_kind, post=post,
                                 W=np.asarray(W, float), learned=learned))

    @staticmethod
    def _TD(c: Connection) -> np.ndarray:
        D = np.asarray(c.decoders)
        return np.asarray(c.transform) @ D if c.transform is not None else D

    def _encoders(self, post: Ensemble, c: Connection) -> np.ndarray:
        E = np.asarray(post.encoders)
        return E if c.post_index is None else E[:, list(c.post_index)]

    def _host_inputs(self) -> None:
        rho = min(float(self.prof["io"]["input_rate"]), 0.5 / self.dt)
        for name in self.split["host_to_chip"]:
            c: Connection = self.ops[name]
            post: Ensemble = self.ops[c.post]
            E = self._encoders(post, c)
            d = E.shape[1]
            W = np.zeros((post.n_neurons, 2 * d))
            W[:, 0::2] = np.asarray(post.gain)[:, None] * E / (2 * rho)
            W[:, 1::2] = -W[:, 0::2]
            inp = f"in:{name}"
            self.inputs.append(dict(name=inp, conn=name, dims=d, n=2 * d, rate=rho, inv_radius=1.0 / post.radius))
            self._table(f"{inp}>{c.post}", c, inp, "input", c.post, W)

    def _chip_to_chip(self) -> None:
        K = int(self.prof["io"]["decode_pairs"])
        gk = decode_gains(K)
        R = DECODE_RATE / self.dt
        slope = decode_slope(gk, R, self.dt)
        for name in self.split["chip_to_chip"]:
            c: Connection = self.ops[name]
            post: Ensemble = self.ops[c.post]
            full = c.weights is not None or (self.opts.chip_connections == "weights" and not c.learned)
            if full:
                if c.weights is not None:
                    W = np.asarray(c.weights)
                else:
                    W = (np.asarray(post.gain) / post.radius)[:, None] * (self._encoders(post, c) @ self._TD(c))
                self._table(f"{name}:weights", c, c.pre, "group", c.post, W)
                continue
            TD = self._TD(c)
            d = TD.shape[0]
            sign = np.tile([1.0, -1.0], d * K)
            gain_rows = np.tile(np.repeat(gk, 2), d)
            dim_rows = np.repeat(np.arange(d), 2 * K)
            rho = sign * gain_rows * (R / 2) / post.radius
            dec = f"dec:{name}"
            self._group(dec, "decode", name, 2 * K * d, du=fixed.NO_FILTER_DU, dv=0, ref=1,
                        vmin=-(2 ** self.fmt["state_bits"]), spiking=True, cs=self.dt, bias=gain_rows * R / 2)
            self.max_rate[dec] = np.full(2 * K * d, gain_rows * R)
            learned = self._learned(c, rho, dim_rows) if c.learned else None
            self._table(f"{name}:decode", c, c.pre, "group", dec, rho[:, None] * TD[dim_rows], learned)
            E = self._encoders(post, c)
            Wout = (np.asarray(post.gain)[:, None] * E[:, dim_rows]) * sign[None, :] / slope
            self._table(f"{dec}>{c.post}", c, dec, "group", c.post, Wout)

    def _chip_to_host(self) -> None:
        for name in self.split["chip_to_host"]:
            c: Connection = self.ops[name]
            TD = self._TD(c)
            d = TD.shape[0]
            grp = f"out:{name}"
            self._group(grp, "readout", name, d, du=fixed.synapse_du(c.synapse, self.dt), dv=0, ref=1,
                        vmin=-(2 ** self.fmt["state_bits"]), spiking=False, cs=1.0, bias=np.zeros(d), tau=c.synapse)
            learned = self._learned(c, np.ones(d), np.arange(d)) if c.learned else None
            self._table(f"{name}:readout", c, c.pre, "group", grp, TD, learned)
            self.readouts.append(dict(conn=name, group=grp, source=f"{name}:fromchip", size=d))

    def _learned(self, c: Connection, rho: np.ndarray, err_row: np.ndarray) -> dict:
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
        w_est = r.range * max(8.0 / (r.n_pre * mean_rate), 2.0 / self._sparse_rate(c.pre))
        return dict(pes=r.name, error=r.error, error_index=list(r.error_index) if r.error_index else None,
                    rho=rho, err_row=err_row.astype(np.int64), a2=a2, imp=imp, q=q, range=r.range,
                    kappa=r.learning_rate, n_pre=r.n_pre, w_est=w_est,
                    error_scale=float(self.prof["learning"]["error_scale"]) / r.range)

    def _points(self, name: str) -> np.ndarray:
        """Points (in units of the radius) where a chip ensemble's activity is sampled to size its tables.

        Half are its eval points; without an input projection, half are uniform in the cube
        [-1, 1]^d, since the chip's on/off inputs clip each dimension at the radius, not the
        norm: the cube is where the chip ensemble can be driven."""
        if name not in self._pts:
            e: Ensemble = self.ops[name]
            _, built = build_ensemble(e, self.dt)
            m = EVAL_POINTS if e.projection is not None else EVAL_POINTS // 2
            pts = built.eval_points[:: max(1, len(built.eval_points) // m)][:m]
            if e.projection is None:
                rng = seeds.rng(e.seed, seeds.CHIP_SAMPLE_POINTS)
                pts = np.concatenate([pts, rng.uniform(-1, 1, size=(EVAL_POINTS - len(pts), e.represented))])
            self._pts[name] = pts
        return self._pts[name]

    def _activity(self, name: str) -> np.ndarray:
        """Rates (m, n) of a chip ensemble at its sample points (:meth:`_points`)."""
        if name not in self._rates:
            e: Ensemble = self.ops[name]
            self._rates[name] = neurons.activities(e.neuron.kind, e.gain, e.bias, e.encoders, self._points(name),
                                                   e.neuron.params(), self.dt)
        return self._rates[name]

    def _sparse_rate(self, name: str) -> float:
        """10th percentile over the ensemble's sample points of its summed rate (Hz)."""
        return max(float(np.percentile(self._activity(name).sum(axis=1), 10)), 1.0)

    def _readout_reach(self, t: dict, lo: int, hi: int, keep: float) -> float:
        """How far a readout's value goes: over the pre's sample points, max |mean| + 6 sd of one step's value.

        The sd is that of Poisson spikes through the readout's filter (keep per step); the
        worst case sum |W| max_rate is far larger and would waste the mantissas."""
        A = self._activity(t["pre"])  # a readout's pre is a chip ensemble
        W = t["W"][lo:hi]
        mean = A @ W.T
        var = (A @ (W ** 2).T) / self.dt * (1 - keep) / (1 + keep)
        return float(np.max(np.abs(mean) + 6.0 * np.sqrt(var)))

    # -- blocks ---------------------------------------------------------------------------
    def _fail(self, group: dict, msg: str, notes: list[str]) -> NSpecError:
        o = self.ops.get(group["source"])
        return NSpecError([Diagnostic("NS402", msg, o.loc if o else None, o.path if o else None, tuple(notes))],
                          self.source)

    def _pre_n(self, t: dict) -> int:
        return t["W"].shape[1]

    def _split_blocks(self) -> dict[str, list[tuple[int, int]]]:
        cap = self.prof.capacity
        cost = self.prof["synapse_cost"]
        into: dict[str, list[dict]] = {g: [] for g in self.groups}
        out_of: dict[str, list[dict]] = {g: [] for g in self.groups}
        for t in self.ftables:
            into[t["post"]].append(t)
            if t["pre_kind"] == "group":
                out_of[t["pre"]].append(t)
        size = {}
        for name, g in self.groups.items():
            fan_in = sum(self._pre_n(t) for t in into[name])
            label = self.ops[g["source"]].path if g["source"] in self.ops else name
            if fan_in > cap["input_axons"]:
                need = math.ceil(fan_in / cap["input_axons"])
                raise self._fail(g, f"{label}: fan-in of {fan_in:,} axons needs {need} cores of input axons; "
                                 f"the profile '{self.prof.name}' allows {cap['input_axons']:,} input axons a core",
                                 ["send it through decode neurons (targets: loihi: chip_connections: "
                                  "decode_neurons) or use fewer pre neurons"])

            def words(b: int) -> int:
                return sum(self._pre_n(t) * dense_words(b, cost, self.prof["core"]["word_bits"])
                           for t in into[name])

            hi = min(g["n"], cap["compartments"])
            if g["kind"] == "readout" or any(t["learned"] for t in into[name]):
                hi = g["n"]  # learned and readout groups stay one block
            if words(1) > cap["synapse_words"]:
                raise self._fail(g, f"{label}: one compartment needs {words(1):,} words of synapse memory; the "
                                 f"profile '{self.prof.name}' has {cap['synapse_words']:,} a core",
                                 ["use decode neurons or fewer pre neurons"])
            lo = 1
            while lo < hi:  # largest b with words(b) within the core
                mid = (lo + hi + 1) // 2
                lo, hi = (mid, hi) if words(mid) <= cap["synapse_words"] else (lo, mid - 1)
            size[name] = lo
        for _ in range(8):  # output axons: one per (compartment, post block)
            blocks = {n: math.ceil(self.groups[n]["n"] / size[n]) for n in self.groups}
            changed = False
            for name in self.groups:
                fanout = sum(blocks[t["post"]] for t in out_of[name])
                if fanout and size[name] * fanout > cap["output_axons"]:
                    size[name] = max(1, cap["output_axons"] // fanout)
                    changed = True
            if not changed:
                break
        for name, g in self.groups.items():
            if g["n"] > cap["compartments"] and size[name] < g["n"] and (
                    g["kind"] == "readout" or any(t["learned"] for t in into[name])):
                raise self._fail(g, f"{g['source']}: {g['n']} compartments of a learned or read-out connection do "
                                 f"not fit one core ({cap['compartments']})", [])
        return {n: [(lo, min(lo + size[n], self.groups[n]["n"])) for lo in range(0, self.groups[n]["n"], size[n])]
                for n in self.groups}

    # -- quantisation -------------------------------------------------------------------------
    def _quantise(self, spans: dict[str, list[tuple[int, int]]]) -> tuple[list[dict], list[dict], list[dict]]:
        fmt = self.fmt
        blocks, tables, learning = [], [], []
        wlim = min(fmt["weight_mantissa"] * 2.0 ** (7 + fmt["weight_exp"][1]), 2.0 ** (fmt["accumulator_bits"] - 2))
        into: dict[str, list[dict]] = {g: [] for g in self.groups}
        for t in self.ftables:
            into[t["post"]].append(t)
        for gname, g in self.groups.items():
            keep = fixed.synapse_keep(g["du"])
            for bi, (lo, hi) in enumerate(spans[gname]):
                per_hz = {}
                step_sum = np.zeros(hi - lo)  # bound on one step's accumulator input, per unit scale
                for t in into[gname]:
                    W = t["W"][lo:hi] * (1 - keep) / self.dt
                    rates = self.max_rate.get(t["pre"], np.full(self._pre_n(t), 1.0 / self.dt))
                    step_sum += np.abs(W) @ np.minimum(1.0, 4.0 * rates * self.dt)
                    top = float(np.max(np.abs(W))) if W.size else 0.0
                    if t["learned"]:
                        top = max(top, float(np.max(np.abs(t["learned"]["rho"][lo:hi]))) * t["learned"]["w_est"]
                                  * (1 - keep) / self.dt)
                    per_hz[t["name"]] = (W, top)
                block = dict(name=f"{gname}[{bi}]", group=gname, index=bi, lo=lo, hi=hi)
                if g["kind"] == "readout":
                    y_est = 2.0 * max([t["learned"]["range"] for t in into[gname] if t["learned"]] + [1.0])
                    for t in into[gname]:
                        if not t["learned"]:
                            y_est = max(y_est, self._readout_reach(t, lo, hi, keep))
                    top = max([v[1] for v in per_hz.values()] + [1e-300])
                    acc_lim = 0.9 * 2.0 ** fmt["accumulator_bits"] / max(float(np.max(step_sum)), 1e-300)
                    scale = min(2.0 ** (fmt["state_bits"] - 2) / y_est, wlim / top, acc_lim)
                    block.update(scale=scale, vth=None)
                else:
                    top = max([v[1] for v in per_hz.values()] + [0.0]) * g["cs"]
                    bias = g["bias"][lo:hi]
                    vth = fixed.block_vth(g["cs"], float(np.max(np.abs(bias))) if bias.size else 0.0, top, fmt,
                                          float(np.max(step_sum)) * g["cs"] if step_sum.size else 0.0)
                    scale = vth * g["cs"]
                    mant, bexp = fixed.bias_parts(np.round(scale * bias), fmt)
                    block.update(vth=vth, vth_mant=vth >> fmt["vth_exp"], bias_mant=mant, bias_exp=bexp, scale=scale)
                block["index_global"] = len(blocks)
                blocks.append(block)
                for t in into[gname]:
                    W, top_hz = per_hz[t["name"]]
                    acc = scale * W
                    if t["learned"]:
                        e = fixed.table_exponent(scale * top_hz, fmt)
                    else:
                        e = fixed.table_exponent(np.max(np.abs(acc), axis=0, initial=0.0), fmt)
                        e = int(e[0]) if e.size and np.all(e == e[0]) else e.tolist()
                    w = fixed.quantise_weights(acc, e, fmt)
                    entry = dict(name=f"{t['name']}@{bi}", conn=t["conn"], pre=t["pre"], pre_kind=t["pre_kind"],
                                 post=gname, block=block["name"], block_index=block["index_global"], lo=lo, hi=hi,
                                 exp=e, w=w, learned=bool(t["learned"]))
                    tables.append(entry)
                    if t["learned"]:
                        L = t["learned"]
                        lf = self.prof["learning"]
                        F = (scale * (1 - keep) / self.dt / 2.0 ** (7 + e)) * L["rho"][lo:hi] * L["kappa"] * (
                            lf["weight_every"] * self.dt) / (L["n_pre"] * L["error_scale"] * L["q"])
                        learning.append(dict(pes=L["pes"], table=entry["name"], error=L["error"],
                                             error_scale=L["error_scale"],
                                             error_index=L["error_index"], err_row=L["err_row"][lo:hi],
                                             F=np.asarray(F, float), a2=L["a2"], imp=L["imp"], q=L["q"]))
        return blocks, tables, learning

    def build(self) -> dict:
        self._ensemble_groups()
        self._host_inputs()
        self._chip_to_chip()
        self._chip_to_host()
        spans = self._split_blocks()
        blocks, tables, learning = self._quantise(spans)
        offset = 0
        for g in self.groups.values():
            g["offset"] = offset
            offset += g["n"]
        src = offset
        for i in self.inputs:
            i["offset"] = src
            src += i["n"]
        groups = [{k: v for k, v in g.items() if k != "bias"} for g in self.groups.values()]
        return dict(dt=self.dt, n_compartments=offset, n_sources=src, groups=groups, inputs=self.inputs,
                    blocks=blocks, tables=tables, readouts=self.readouts, learning=learning,
                    options={"chip_connections": self.opts.chip_connections})


def run(graph: Graph, ctx) -> Graph:
    prof = profiles.from_data(meta.get(graph, "loihi.profile"))
    chip = Builder(graph, prof, ctx.options, ctx.source).build()
    return meta.put(graph, "loihi.chip", chip)
