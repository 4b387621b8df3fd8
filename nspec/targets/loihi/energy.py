"""The cost model: energy, power and time per step of a model on the chip, from event counts.

Counts come from the emulator (:class:`Counter`, exact) or from predicted firing
rates (:func:`predict`, before anything runs); both go through :func:`estimate`
with the profile's ``cost`` table (pJ, ns, mW; every value with its source):

  core energy   synops E_syn + active updates E_act + idle updates E_idle + learning updates E_learn
  mesh energy   messages E_spike + east-west hops E_hop_x + north-south hops E_hop_y
  host I/O      injected spikes (host -> chip, one a spike and table) E_io_spike + values (chip -> host
                readouts, host -> chip errors) E_io_msg; time likewise with t_io_spike and t_io_msg
  step energy   the sum over cores, the mesh, the barrier and host I/O (dynamic); static power x chips x
                the step's duration apart
  core time     synops t_syn + active t_act + idle t_idle + spikes sent t_spike + learning t_learn
  chip time     the slowest core + the longest message (t_spike + hops t_hop) + the barrier
                (t_one_tile .. t_all_tiles, linear in the tiles used)
  step time     chip time + host I/O time; the step keeps real time when it is at most dt
  power         at real time: dynamic energy / dt, static apart; at the chip's own rate (steps back to
                back, one every step time): dynamic energy / step time, static apart

What it leaves out (docs/cost.md): congestion on the mesh, the host computer's
own energy, and the chip's embedded processors beyond the per-message I/O cost.
"""

from __future__ import annotations

import json
import math

import numpy as np

from . import chip as chips
from . import events
from .events import ACT, COUNTERS, IDLE, LEARN, OUT, SYN

FORMAT = "nspec-loihi-cost/1"


def _core_time_weights(prof) -> np.ndarray:
    c = prof.cost
    return np.array([c("synop_time"), c("update_active_time"), c("update_idle_time"), c("spike_time"),
                     c("learn_time")])


def _barrier_ns(prof, tiles: int) -> float:
    """Barrier time for ``tiles`` tiles: the published one-tile and whole-chip figures, linear between
    (and beyond, for boards of several chips)."""
    one, full = prof.cost("barrier_time_one_tile"), prof.cost("barrier_time_all_tiles")
    n = prof["mesh"]["tiles_x"] * prof["mesh"]["tiles_y"]
    return one if n <= 1 else one + (full - one) * (max(tiles, 1) - 1) / (n - 1)


def _count(*args) -> float:
    """events.count_step; after its first call, straight through its compiled entry point: the arguments'
    types never change, and numba's per-call type dispatch would cost more than the count itself."""
    global _count
    t = events.count_step(*args)
    sigs = events.count_step.signatures
    entry = getattr(events.count_step.overloads.get(sigs[0]), "entry_point", None) if len(sigs) == 1 else None
    if entry is not None:
        _count = entry
    return t


class Counter:
    """Counts the events of every emulator step (see :mod:`.events`); ``counts()`` gives the run's totals."""

    def __init__(self, chip: chips.Chip, prof):
        self.prof = prof
        self.r = r = events.routes(chip, prof)
        c = prof.cost
        cap = np.array([core.use.compartments for core in chip.placement.cores], np.int64)
        msg_time = c("spike_time") + r.hops_x * c("hop_x_time") + r.hops_y * c("hop_y_time")
        self.plan = np.concatenate([r.comp_core, r.src_core, r.ptr, r.core, r.synops, r.hops_x, r.hops_y,
                                    r.learn_per_core, cap]).astype(np.int64)
        self.fplan = np.concatenate([msg_time, _core_time_weights(prof)]).astype(np.float64)
        self.sizes = (len(r.comp_core), len(r.core), r.n_cores)
        self.barrier = _barrier_ns(prof, r.n_tiles) if r.n_cores else 0.0  # nothing on the chip: no step
        self.learns = bool(r.learn_per_core.any())
        self.reset()

    def reset(self) -> None:
        C = self.r.n_cores
        self.work = np.zeros(10 * C + 4, np.int64)
        self.totals = self.work[:5 * C].reshape(C, len(COUNTERS))  # views of work
        self.scalars = self.work[10 * C:]
        self.steps = 0
        self.epochs = 0
        self.time_sum = 0.0
        self.time_max = 0.0

    def step(self, sv, acc, u, v, n_steps: int) -> None:
        epoch = self.learns and n_steps % self.r.weight_every == 0
        n, m, c = self.sizes
        t = _count(sv, acc, u, v, self.plan, self.fplan, self.work, epoch, n, m, c) + self.barrier
        self.steps += 1
        self.epochs += int(epoch)
        self.time_sum += t
        if t > self.time_max:
            self.time_max = t

    def counts(self) -> dict:
        """The run's totals (plain numbers: it goes into cost.json as it is)."""
        r, s = self.r, self.scalars
        return {"source": "counted", "steps": self.steps,
                "per_core": {k: self.totals[:, i].tolist() for i, k in enumerate(COUNTERS)},
                "messages": int(s[0]), "hops_x": int(s[1]), "hops_y": int(s[2]),
                "host_to_chip_messages": int(s[3]),
                "host_to_chip_errors": r.error_values * (self.epochs if self.learns else 0),
                "chip_to_host_values": r.readout_values * self.steps,
                "chip_time_sum_ns": self.time_sum, "chip_time_max_ns": self.time_max}


def _ball(n: int, d: int, rng) -> np.ndarray:
    x = rng.standard_normal((n, d))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x * rng.uniform(0, 1, (n, 1)) ** (1.0 / d)


def predicted_rates(graph, chip: chips.Chip, points: int = 1000) -> np.ndarray:
    """Each spike source's expected rate (Hz) before anything runs: an ensemble's neurons averaged over
    inputs spread uniformly in its ball (its radius), each with the rate curve it runs with; decode
    neurons at the rate their bias gives (their on/off pairs move in opposite directions about it, as
    the on/off host inputs do about their base rate, which they get); readouts do not spike. A chip layer
    stack's rates depend on the images it sees, which the compile does not have: its host spike inputs and
    layer compartments get no rate here (only a run counts them)."""
    from ...ir import Ensemble
    from ...nef import neurons

    ens = {e.name: e for e in graph.of_type(Ensemble)}
    dt = chip.dt
    out = np.zeros(chip.n_sources)
    rng = np.random.default_rng(0)
    for g in chip.groups:
        s = slice(g.offset, g.offset + g.n)
        e = ens.get(g.source)
        if g.kind == "ensemble" and e is not None and e.gain is not None:
            x = _ball(points, e.encoders.shape[1], rng) * e.radius
            J = neurons.tuning_currents(e.gain, e.bias, e.encoders, x, e.radius)
            out[s] = neurons.rates(e.neuron.kind, J, e.neuron.params(), dt).mean(axis=0)
        elif g.spiking:  # decode neurons, or any integrating block: the rate its bias alone gives
            out[s] = neurons.rates("loihi_spiking_relu", np.maximum(np.asarray(g.bias, float), 0.0), None, dt)
    for i in chip.inputs:
        out[i.offset:i.offset + i.n] = i.rate
    return out


def unpredicted(graph, chip: chips.Chip) -> list[str]:
    """What :func:`predicted_rates` leaves at no spikes, one phrase per layer stack: the chip compartments
    of its layers and the host spikes it sends the chip (their rates depend on the images it sees)."""
    ops = graph.by_name()
    comps: dict[str, int] = {}
    host: dict[str, int] = {}
    for g in chip.groups:
        if g.kind == "layer":
            stack = getattr(ops.get(g.source), "stack", "") or g.source
            comps[stack] = comps.get(stack, 0) + g.n
    for i in chip.inputs:
        if i.spikes:
            stack = i.conn.split(".")[0]
            host[stack] = host.get(stack, 0) + i.n
    out = []
    for stack in sorted(comps.keys() | host.keys()):
        parts = ([f"{comps[stack]:,} chip compartments"] if stack in comps else []) + (
            [f"{host[stack]:,} host spike inputs"] if stack in host else [])
        out.append(f"layer stack {stack} ({' and '.join(parts)})")
    return out


def predict(chip: chips.Chip, prof, rates: np.ndarray, steps: int = 1000) -> dict:
    """Expected counts over ``steps`` steps when source j fires at ``rates[j]`` Hz (compartments, then
    host generators; readouts 0). Compartments with a bias or an input table are taken as active every
    step. The chip time is the slowest core's expected time plus the longest route used plus the barrier."""
    r = events.routes(chip, prof)
    dt = chip.dt
    p = np.clip(np.asarray(rates, float) * dt, 0.0, 1.0)  # at most one spike a step
    src = np.repeat(np.arange(p.size), np.diff(r.ptr))
    pm = p[src]
    per = np.zeros((r.n_cores, len(COUNTERS)))
    np.add.at(per[:, SYN], r.core, pm * r.synops)
    cs = r.src_core
    on_chip = cs[src] >= 0
    np.add.at(per[:, OUT], cs[src][on_chip], pm[on_chip])
    fed = np.zeros(chip.n_compartments, bool)
    groups = {g.name: g for g in chip.groups}
    inputs = {i.name: i for i in chip.inputs}
    for t in chip.synapses:
        g = groups[t.post]
        pre = groups[t.pre] if t.pre_kind == "group" else inputs[t.pre]
        if np.any(p[pre.offset:pre.offset + pre.n] > 0):  # a table from silent sources feeds nothing
            fed[g.offset + t.lo:g.offset + t.hi] = True
    for g in chip.groups:
        fed[g.offset:g.offset + g.n] |= np.asarray(g.bias) != 0
    np.add.at(per[:, ACT], r.comp_core, fed.astype(float))
    cap = np.array([core.use.compartments for core in chip.placement.cores], float)
    per[:, IDLE] = cap - per[:, ACT]
    learns = bool(r.learn_per_core.any())
    per[:, LEARN] = r.learn_per_core / r.weight_every if learns else 0.0
    c = prof.cost
    msg_time = c("spike_time") + r.hops_x * c("hop_x_time") + r.hops_y * c("hop_y_time")
    longest = float(msg_time[pm > 0].max()) if np.any(pm > 0) else 0.0
    t = float((per @ _core_time_weights(prof)).max()) + longest + _barrier_ns(prof, r.n_tiles) if r.n_cores else 0.0
    return {"source": "predicted from firing rates", "steps": steps,
            "per_core": {k: (per[:, i] * steps).tolist() for i, k in enumerate(COUNTERS)},
            "messages": float(pm.sum() * steps), "hops_x": float((pm * r.hops_x).sum() * steps),
            "hops_y": float((pm * r.hops_y).sum() * steps),
            "host_to_chip_messages": float(pm[~on_chip].sum() * steps),
            "host_to_chip_errors": r.error_values * (steps // r.weight_every if learns else 0),
            "chip_to_host_values": r.readout_values * steps,
            "chip_time_sum_ns": t * steps, "chip_time_max_ns": t}


def estimate(chip: chips.Chip, prof, counts: dict) -> dict:
    """cost.json: energy per step, mean power at real time, chip time per step, host I/O, per core."""
    c, dt, n = prof.cost, chip.dt, max(int(counts["steps"]), 1)
    pc = {k: np.asarray(v, float) / n for k, v in counts["per_core"].items()}
    core_e = {"synops": pc["synops"] * c("synop_energy"),
              "updates_active": pc["updates_active"] * c("update_active_energy"),
              "updates_idle": pc["updates_idle"] * c("update_idle_energy"),
              "learning": pc["learning_updates"] * c("learn_energy")}
    mesh = (counts["messages"] * c("spike_energy") + counts["hops_x"] * c("hop_x_energy")
            + counts["hops_y"] * c("hop_y_energy")) / n
    spikes_n = counts["host_to_chip_messages"] / n  # injected spikes, one a spike and table
    values_n = (counts["host_to_chip_errors"] + counts["chip_to_host_values"]) / n
    n_chips = chip.placement.n_chips
    parts = {k: float(v.sum()) for k, v in core_e.items()}
    parts.update(mesh=mesh, barrier=c("barrier_energy"),
                 host_io=spikes_n * c("io_spike_energy") + values_n * c("io_message_energy"),
                 static=c("static_power") * 1e9 * n_chips * dt)  # mW x s -> pJ: 1e9
    dynamic = sum(v for k, v in parts.items() if k != "static")
    total = dynamic + parts["static"]
    chip_us = counts["chip_time_sum_ns"] / n / 1e3
    io_us = (spikes_n * c("io_spike_time") + values_n * c("io_message_time")) / 1e3
    step_us = chip_us + io_us
    w = _core_time_weights(prof)
    per_core = []
    for i, core in enumerate(chip.placement.cores):
        row = {k: float(pc[k][i]) for k in COUNTERS}
        row.update(chip=core.chip, core=core.core, blocks=list(core.blocks),
                   energy_nJ={k: float(v[i]) / 1e3 for k, v in core_e.items()},
                   time_ns=float(sum(pc[k][i] * w[j] for j, k in enumerate(COUNTERS))))
        per_core.append(row)
    return {
        "format": FORMAT, "profile": chip.profile, "counts": counts["source"], "steps": int(counts["steps"]),
        "dt": dt, "cores": chip.placement.n_cores, "chips": n_chips,
        "energy_per_step_nJ": total / 1e3, "dynamic_energy_per_step_nJ": dynamic / 1e3,
        "static_energy_per_step_nJ": parts["static"] / 1e3,
        "mean_power_mW": total / dt / 1e9, "dynamic_power_mW": dynamic / dt / 1e9,
        "static_power_mW": c("static_power") * n_chips,
        "chip_time_per_step_us": chip_us, "chip_time_max_us": counts["chip_time_max_ns"] / 1e3,
        "host_io": {"spikes_per_step": spikes_n, "values_per_step": values_n, "time_per_step_us": io_us,
                    "energy_per_step_nJ": parts["host_io"] / 1e3},
        "step_time_us": step_us, "real_time": bool(step_us * 1e-6 <= dt),
        "own_rate": _own_rate(dynamic, step_us),
        "energy_nJ": {k: v / 1e3 for k, v in parts.items()},
        "per_step": {"synops": float(pc["synops"].sum()), "updates_active": float(pc["updates_active"].sum()),
                     "updates_idle": float(pc["updates_idle"].sum()), "spikes_out": float(pc["spikes_out"].sum()),
                     "learning_updates": float(pc["learning_updates"].sum()), "messages": counts["messages"] / n,
                     "hops": (counts["hops_x"] + counts["hops_y"]) / n},
        "per_core": per_core,
        "cost_table": prof["cost"],
    }


def _own_rate(dynamic_pJ: float, step_us: float) -> dict:
    """The chip stepping back to back, as fast as its chip time and host I/O allow (not at real time)."""
    if step_us <= 0:
        return {"steps_per_s": None, "dynamic_power_mW": None}
    return {"steps_per_s": 1e6 / step_us, "dynamic_power_mW": dynamic_pJ / step_us / 1e3}  # pJ / us = uW


def text(cost: dict) -> str:
    """The estimate as the report prints it."""
    e = cost["energy_nJ"]
    io = cost["host_io"]
    how = f"counted over {cost['steps']} steps" if cost["counts"] == "counted" else cost["counts"]
    lines = [f"cost on {cost['profile']} ({how}, dt {cost['dt'] * 1e3:g} ms, "
             f"{cost['cores']} core(s) on {cost['chips']} chip(s)):",
             f"  energy per step {cost['dynamic_energy_per_step_nJ']:.4g} nJ dynamic + "
             f"{cost['static_energy_per_step_nJ']:.4g} nJ static = {cost['energy_per_step_nJ']:.4g} nJ; dynamic power "
             f"{cost['dynamic_power_mW']:.4g} mW at real time" + _own_rate_text(cost) + "; static power "
             f"{cost['static_power_mW']:.4g} mW apart",
             "  dynamic energy per step (nJ): " + ", ".join(f"{k} {v:.3g}" for k, v in e.items() if k != "static"),
             f"  chip time per step {cost['chip_time_per_step_us']:.4g} us (slowest core + mesh + barrier; "
             f"max {cost['chip_time_max_us']:.4g} us); host I/O {io.get('spikes_per_step', 0):.4g} spikes and "
             f"{io['values_per_step']:.4g} values, {io['time_per_step_us']:.4g} us a step; step "
             f"{cost['step_time_us']:.4g} us: "
             + ("keeps real time" if cost["real_time"] else f"slower than real time (dt {cost['dt'] * 1e6:g} us)")
             + (" without the spikes below" if cost.get("not_predicted") else ""),
             "  per step: " + ", ".join(f"{k} {v:.4g}" for k, v in cost["per_step"].items())]
    if cost.get("not_predicted"):
        lines.append("  not included: the spikes of " + "; ".join(cost["not_predicted"]) + ": their rates depend on "
                     "the images the stack sees, which a compile does not have; a run counts them")
    return "\n".join(lines) + "\n"


def _own_rate_text(cost: dict) -> str:
    own = cost.get("own_rate") or {}
    if not own.get("steps_per_s"):
        return ""
    return (f", {own['dynamic_power_mW']:.4g} mW at the chip's own rate ({own['steps_per_s']:.4g} steps/s, "
            "back to back)")


def figure(cost: dict):
    """Energy per step of each core, stacked by kind of event, and the mesh's."""
    from ...plots import new_figure

    fig = new_figure(width=max(5.0, 0.35 * len(cost["per_core"]) + 3), height=3.4)
    ax = fig.add_subplot()
    labels = [f"{c['chip']}.{c['core']}" for c in cost["per_core"]] + ["mesh"]
    bottom = np.zeros(len(labels))
    for k in ("updates_idle", "updates_active", "synops", "learning"):
        vals = np.array([c["energy_nJ"][k] for c in cost["per_core"]] + [0.0])
        if vals.any():
            ax.bar(labels, vals, bottom=bottom, label=k.replace("_", " "))
            bottom += vals
    ax.bar(labels, [0.0] * (len(labels) - 1) + [cost["energy_nJ"]["mesh"]], bottom=bottom, label="spikes on the mesh")
    ax.set_ylabel("energy per step (nJ)")
    ax.set_xlabel("chip.core")
    ax.set_title(f"{cost['profile']}: dynamic {cost['dynamic_energy_per_step_nJ']:.3g} nJ a step "
                 f"(+ static {cost['static_energy_per_step_nJ']:.3g} nJ), {cost['mean_power_mW']:.3g} mW at real time "
                 f"({cost['counts']})", fontsize=8)
    ax.legend(fontsize=7)
    if len(labels) > 16:
        ax.tick_params(axis="x", labelrotation=90, labelsize=6)
    return fig


def dumps(cost: dict) -> str:
    """cost.json's text; NS450 (never Infinity or NaN in the file) when the estimate is not what :func:`check`
    accepts."""
    why = check(cost)
    if why:
        from ...diagnostics import Diagnostic, NSpecError

        raise NSpecError([Diagnostic("NS450", f"the cost estimate cannot be written: {why}", notes=(
            "the profile's costs are too large for the counts; check its cost section",))])
    return json.dumps(cost, indent=1, allow_nan=False)


_NUMBERS = ("dt", "energy_per_step_nJ", "dynamic_energy_per_step_nJ", "static_energy_per_step_nJ", "mean_power_mW",
            "dynamic_power_mW", "static_power_mW", "chip_time_per_step_us", "chip_time_max_us", "step_time_us")
_COUNTS = {"steps": 0, "cores": 1, "chips": 1}  # integers and their least values
MAX_TEXT = 200


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0


def _text(v) -> bool:
    return isinstance(v, str) and len(v) <= MAX_TEXT and v.isprintable()


def _table(v, keys=None) -> bool:
    """A mapping of at most 64 short names to finite numbers >= 0 (with exactly ``keys`` when given)."""
    return isinstance(v, dict) and len(v) <= 64 and all(_text(k) and _number(x) for k, x in v.items()) and (
        keys is None or set(v) == set(keys))


def check(cost) -> str | None:
    """Why ``cost`` (cost.json's data, untrusted when read back) is not an estimate nspec writes, or None: every
    number :func:`text` prints finite and >= 0, counts whole, texts short and printable."""
    if not isinstance(cost, dict) or cost.get("format") != FORMAT:
        return f"it is not a {FORMAT} report"
    bad = [k for k in ("profile", "counts") if not _text(cost.get(k))]
    bad += [k for k in _NUMBERS if not _number(cost.get(k))]
    bad += [k for k, least in _COUNTS.items() if not (isinstance(cost.get(k), int) and not isinstance(cost.get(k), bool)
                                                       and least <= cost[k] < 2 ** 63)]
    if not (_number(cost.get("dt")) and cost["dt"] > 0):
        bad.append("dt")
    io = cost.get("host_io")
    if not _table(io, ("spikes_per_step", "values_per_step", "time_per_step_us", "energy_per_step_nJ")):
        bad.append("host_io")
    own = cost.get("own_rate")
    if not (isinstance(own, dict) and set(own) == {"steps_per_s", "dynamic_power_mW"}
            and all(v is None or _number(v) for v in own.values())):
        bad.append("own_rate")
    bad += [k for k in ("energy_nJ", "per_step") if not _table(cost.get(k))]
    if not isinstance(cost.get("real_time"), bool):
        bad.append("real_time")
    extra = cost.get("not_predicted", [])
    if not (isinstance(extra, list) and len(extra) <= 64 and all(_text(x) for x in extra)):
        bad.append("not_predicted")
    return f"{', '.join(dict.fromkeys(bad))} missing or out of range" if bad else None
