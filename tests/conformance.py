"""Differential conformance: generated specs on every target, every pair compared at the tolerance it declares.

Used by tests/test_conformance.py (a derandomized subset) and bench/conformance.py (the full run).

For one generated spec (:func:`fuzzing.gen_valid` with ``conform=True``), :func:`check_spec` compiles it
for every target (a refusal is ``unsupported`` with its codes), runs each for ``STEPS`` steps on the same
host inputs, and compares:

- ``ref~cpu``, ``ref~torch`` (float64): every probe within ``FLOAT_TOL`` of max(1, its largest |value|),
  spike probes of spiking ensembles equal (tests/test_ref.py's tolerances);
- ``loihi~chipref``: the emulator's chip against :class:`nspec.targets.loihi.reference.ChipReference`,
  stepped on the same host values: every u, v, refractory counter, spike, generator state, learned
  weight, trace and readout value equal, every step;
- ``loihi~cpu``: each decoded output the loihi compile bounds (``chip_bounds``, the compile report's
  "conformance" lines) within its bound: the mean over the second half of a ``LONG_STEPS`` run;
- ``save~open:<target>``: the artifact saved, opened and rerun equals the in-memory run bit for bit
  (probes; on loihi cost() too).

A pair outside its tolerance is a divergence unless a declared deviation explains it
(``nspec.targets.loihi.DEVIATIONS``, the ``KNOWN`` table below for the work other changes do).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

import fuzzing as F

TARGETS = ("ref", "cpu", "torch", "loihi")
STEPS = 40
FLOAT_TOL = 1e-9


@dataclasses.dataclass
class Pair:
    pair: str  # "ref~cpu", "loihi~chipref", "save~open:cpu", ...
    status: str  # "ok", "divergence", "deviation:<name>", "skipped:<reason>"
    detail: str = ""


@dataclasses.dataclass
class SpecResult:
    seed: int
    compiled: dict  # target -> "ok" or "unsupported:NSxxx[,NSyyy]" or "error:<text>"
    pairs: list
    seconds: float = 0.0
    text: str = ""


# -- the chip in lockstep ------------------------------------------------------------------------------------------
def chip_lockstep(emu, steps: int, inputs: dict | None = None) -> str | None:
    """Step the emulator and a ChipReference on the same host values; the first difference, or None."""
    from nspec.targets.loihi.reference import ChipReference

    chip = emu.chip
    ref = ChipReference(chip, emu._seed)
    feed = emu._inputs.check(inputs) if inputs else None
    by_conn = {i.conn: i for i in chip.inputs if not i.spikes}
    layout, buf = emu.host.plan.layout, emu.host.plan.buf
    for n in range(1, steps + 1):
        outs = emu._advance(feed)
        values = {by_conn[sink.removesuffix(":tochip")].name: emu.y[s].copy() for sink, s, _ in emu.y_slices}
        spikes = {i.name: buf[layout.slice(i.conn)].copy() for i in chip.inputs if i.spikes}
        errors = {}
        for rule in chip.learning:
            sink, idx = emu.io["errors"][rule.pes]
            errors[rule.pes] = outs[sink] if idx is None else np.asarray(outs[sink])[list(idx)]
        reads = ref.step(values, spikes, errors, n)
        N = chip.n_compartments
        got_gen = np.zeros(chip.n_sources)
        got_gen[emu.gen_offset:emu.gen_offset + emu.gen_v.size] = emu.gen_v
        want_gen = np.zeros(chip.n_sources)
        for i in chip.inputs:
            if not i.spikes:
                want_gen[i.offset:i.offset + i.n] = ref.gen[i.name]
        checks = [("u", emu.u, ref.state["u"]), ("v", emu.v, ref.state["v"]), ("refractory", emu.cnt, ref.state["c"]),
                  ("spikes", emu.sv, ref.sources), ("generators", got_gen[N:], want_gen[N:])]
        checks += [(f"readout {k}", emu.fromchip[k], v) for k, v in reads.items()]
        for L, R in zip(emu.learners, ref.learn):
            checks += [(f"weights {R['pes']}", L["t"]["w"], R["w"]), (f"trace {R['pes']}", L["trace"], R["trace"])]
        for what, a, b in checks:
            if not np.array_equal(np.asarray(a), np.asarray(b)):
                d = np.flatnonzero(np.asarray(a) != np.asarray(b))
                return f"step {n}: {what} differs at {d[:5].tolist()} ({np.asarray(a)[d[:3]]} vs {np.asarray(b)[d[:3]]})"
    return None


# -- compiling and running -------------------------------------------------------------------------------------------
OPTIONS = {"torch": {"dtype": "float64"}}
KNOWN: dict[str, tuple[str, str]] = {}  # differences a change has yet to remove: (code in the message, why); skipped


def generate(seed: int) -> str:
    """The conformance spec of ``seed`` (the same text on every machine and run)."""
    return F.to_yaml(F.gen_valid(F.RandomDraw(f"conform-{seed}"), conform=True))


def host_inputs(graph) -> dict:
    """Constant host values for every host or sensor source (seeded by the graph's seed)."""
    from nspec import ir

    rng = np.random.default_rng(graph.seed & 0xFFFFFFFF)
    return {o.name: rng.uniform(-0.5, 0.5, o.size) for o in graph.of_type(ir.Source) if o.source in ("host", "sensor")}


def compile_all(text: str) -> tuple[dict, dict]:
    """(target -> artifact, target -> status): "ok" or "unsupported:<codes>"."""
    import nspec
    from nspec.diagnostics import NSpecError

    spec = nspec.loads(text, path="conform.yaml")
    arts, status = {}, {}
    for target in TARGETS:
        try:
            arts[target] = nspec.compile(spec, target, options=OPTIONS.get(target))
            status[target] = "ok"
        except NSpecError as e:
            status[target] = "unsupported:" + ",".join(sorted({d.code for d in e.diagnostics if d.is_error}))
    return arts, status


def run(art, steps: int, inputs: dict) -> dict:
    """The probes of a fresh simulator over ``steps`` steps (torch's batch axis dropped); loihi: its cost too."""
    with art.simulator() as sim:
        out = sim.run(steps * art.graph.dt, inputs=inputs or None)
        if art.target == "torch":
            out = {k: (v if k.endswith("t") and v.ndim == 1 else v[0]) for k, v in out.items()}
        if art.target == "loihi":
            out["cost()"] = sim.cost()
    return out


def float_pair(got: dict, want: dict, graph, tol: float = FLOAT_TOL) -> str | None:
    """None if every probe is within tol of max(1, its largest |value|) and spiking probes' spikes are equal."""
    from nspec import ir

    spiking = {o.name for o in graph.of_type(ir.Ensemble) if o.neuron.spiking}
    spikes = {p.name.removeprefix("probe:") for p in graph.of_type(ir.Probe)
              if p.what == "spikes" and p.target.removesuffix(".act") in spiking}
    for name, w in want.items():
        if name == "cost()":
            continue
        g = np.asarray(got[name])
        if g.shape != w.shape:
            return f"{name}: shape {g.shape} vs {w.shape}"
        scale = max(1.0, float(np.max(np.abs(w)))) if w.size else 1.0
        err = float(np.max(np.abs(g - w), initial=0.0))
        if not err <= tol * scale:
            return f"{name}: {err:.3g} > {tol:g} x {scale:.3g}"
        if name in spikes and not np.array_equal(g, w):
            return f"{name}: spikes differ at {int(np.sum(g != w))} entries"
    return None


def identical(a: dict, b: dict) -> str | None:
    """None if both runs hold the same probes, bit for bit (and the same cost on loihi)."""
    if set(a) != set(b):
        return f"probes {sorted(set(a) ^ set(b))}"
    for k in a:
        if k == "cost()":
            if a[k] != b[k]:
                return "cost() differs"
        elif not np.array_equal(a[k], b[k], equal_nan=True):
            return f"{k} differs"
    return None


def _known(text: str) -> str | None:
    return next((k for k, (code, _) in KNOWN.items() if code in text), None)


def roundtrip(art, probes: dict, steps: int, inputs: dict, folder: Path) -> Pair:
    """save, open, run: the same probes (and cost) bit for bit as the in-memory run."""
    import nspec
    from nspec.diagnostics import NSpecError

    pair = f"save~open:{art.target}"
    try:
        art.save(folder / art.target)
        again = nspec.open(folder / art.target)
    except NSpecError as e:
        text = " ".join(d.message for d in e.diagnostics)
        k = _known(text)
        return Pair(pair, f"skipped:known:{k}" if k else "divergence", text[:200])
    diff = identical(run(again, steps, inputs), probes)
    return Pair(pair, "divergence" if diff else "ok", diff or "")


# -- loihi against cpu: decoded readouts within the bound the loihi compile states -----------------------------------
LONG_STEPS = 400  # the loihi~cpu pair compares means over the second half (filters of <= 50 ms have settled)
SIGMAS = 4.0


def _decoding_error(graph, conn, ens_name: str, pts: np.ndarray) -> np.ndarray:
    """max over the points of |decoded - radius x[index]| per output of a probe's decode connection."""
    from nspec.nef.neurons import activities

    e = graph.by_name()[ens_name]
    c = graph.by_name()[conn]
    A = activities(e.neuron.kind, e.gain, e.bias, e.encoders, pts, e.neuron.params(), graph.dt)
    want = e.radius * (pts if c.pre_index is None else pts[:, list(c.pre_index)])
    got = A @ np.asarray(c.decoders, float).T
    if c.transform is not None:
        got, want = got @ np.asarray(c.transform, float).T, want @ np.asarray(c.transform, float).T
    return np.max(np.abs(got - want), axis=0)


def _std_error(y: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """The standard error of the mean of a filtered series: its variance over n / (1 + 2 tau / dt) samples."""
    n_eff = max(1.0, y.shape[0] / (1.0 + 2.0 * tau / dt))
    return np.sqrt(np.var(y, axis=0) / n_eff)


def _readout_probes(lg, chip) -> list[tuple]:
    """(probe name, readout, chip ensemble, why skipped or None) for every probe of a chip ensemble's decoded value."""
    ops = lg.by_name()
    host_fed = set(chip.partition.chip) - {ops[n].post for n in chip.partition.chip_to_chip}
    rows = []
    for r in chip.readouts:
        c = ops.get(r.conn)
        if c is None or not r.conn.endswith(":decode") or not r.conn.startswith("probe:"):
            continue
        probe = r.conn.removeprefix("probe:").removesuffix(":decode")
        why = None
        if c.pre not in host_fed:
            why = "chip->chip input (decode neurons or weights)"
        elif ops[c.pre].projection is not None:
            why = "input projection"
        elif any(p.pre == c.pre for p in lg.of_type(type(c)) if p.learned):
            why = "learning"
        rows.append((probe, r, c.pre, why))
    return rows


def loihi_vs_cpu(arts: dict, inputs: dict) -> list[Pair]:
    """For every probe of a chip ensemble's decoded value: |mean_loihi - mean_cpu| <= Q + D_loihi + D_cpu + 4 SE."""
    from nspec.targets.loihi import DEVIATIONS
    from nspec.targets.loihi import chip as chips
    from nspec.targets.loihi.bounds import readout_bounds
    from nspec.targets.loihi.sampling import points

    lg, cg = arts["loihi"].graph, arts["cpu"].graph
    chip = chips.get(lg)
    rows = _readout_probes(lg, chip)
    if not rows:
        return []
    Q = readout_bounds(lg)
    steps, half = LONG_STEPS, LONG_STEPS // 2
    with arts["loihi"].simulator() as emu:
        clip = 0.0
        inv_r = {i.conn: i.inv_radius for i in chip.inputs if not i.spikes}
        for _ in range(steps):
            emu.step(inputs or None)
            for sink, s, proj in emu.y_slices:
                if proj is None:
                    clip = max(clip, float(np.max(np.abs(emu.y[s]), initial=0.0)) * inv_r[sink.removesuffix(":tochip")])
        lp = {k: np.asarray(v) for k, v in emu.data.items()}
    cp = arts["cpu"].simulator().run(steps * lg.dt, inputs=inputs or None)
    out = []
    for probe, r, ens, why in rows:
        name = f"loihi~cpu:{probe}"
        if why is not None:
            out.append(Pair(name, f"skipped:{why if why.startswith('known') else 'scope:' + why}"))
            continue
        a, b = lp[probe][half:], np.asarray(cp[probe])[half:]
        c = lg.by_name()[r.conn]
        pts = points(lg.by_name()[ens], lg.dt)
        D = _decoding_error(lg, r.conn, ens, pts) + _decoding_error(cg, r.conn, ens, pts)
        p = lg.by_name().get(f"probe:{probe}")
        tau = sum(x for x in (c.synapse, getattr(p, "synapse", None), next(
            g.tau for g in chip.groups if g.name == ens)) if isinstance(x, float))
        se = np.sqrt(_std_error(a, tau, lg.dt) ** 2 + _std_error(b, tau, lg.dt) ** 2)
        tol = Q.get(r.source, np.zeros(a.shape[1])) + D + SIGMAS * se
        err = np.abs(a.mean(axis=0) - b.mean(axis=0))
        ok = bool(np.all(err <= tol))
        status = "ok" if ok else "deviation:input-clip" if clip > 1.0 and "input-clip" in DEVIATIONS else "divergence"
        out.append(Pair(name, status, (f"host values reached {clip:.3g} of the radius; " if clip > 1.0 else "") +
                        f"|mean diff| {np.round(err, 4).tolist()} vs tol {np.round(tol, 4).tolist()} (Q "
                        f"{np.round(Q.get(r.source, 0), 4).tolist()}, D {np.round(D, 4).tolist()}, se {np.round(se, 4).tolist()})"))
    return out


# -- one spec ----------------------------------------------------------------------------------------------------
FLOAT_PAIRS = (("ref", "cpu"), ("ref", "torch"))


def check_spec(seed: int, folder: Path | None = None, targets: tuple[str, ...] = TARGETS) -> SpecResult:
    """Every target and pair of the spec of ``seed`` (module docstring)."""
    t0 = time.perf_counter()
    text = generate(seed)
    try:
        arts, status = compile_all(text)
        arts = {k: v for k, v in arts.items() if k in targets}
        status = {k: v for k, v in status.items() if k in targets}
        pairs = _pairs(arts, folder)
    except Exception as e:  # noqa: BLE001 - a traceback is the finding
        status = {"harness": f"error:{type(e).__name__}: {e}"[:300]}
        pairs = [Pair("harness", "divergence", traceback.format_exc()[-1500:])]
    return SpecResult(seed, status, pairs, time.perf_counter() - t0, text)


def _pairs(arts: dict, folder: Path | None) -> list[Pair]:
    any_art = next(iter(arts.values()), None)
    if any_art is None:
        return []
    inputs = host_inputs(any_art.graph)
    runs = {t: run(a, STEPS, inputs) for t, a in arts.items()}
    pairs = []
    for a, b in FLOAT_PAIRS:
        if a in runs and b in runs:
            diff = float_pair(runs[b], runs[a], arts[a].graph)
            pairs.append(Pair(f"{a}~{b}", "divergence" if diff else "ok", diff or ""))
    if "loihi" in arts:
        with arts["loihi"].simulator() as emu:
            diff = chip_lockstep(emu, STEPS, inputs)
        pairs.append(Pair("loihi~chipref", "divergence" if diff else "ok", diff or ""))
        if "cpu" in arts:
            pairs += loihi_vs_cpu(arts, inputs)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        for t, a in arts.items():
            pairs.append(roundtrip(a, runs[t], STEPS, inputs, Path(tmp)))
    return pairs
