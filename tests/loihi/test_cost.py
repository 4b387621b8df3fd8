"""The loihi cost model: event counts against a hand count, the estimate's arithmetic, determinism, cost.json."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.diagnostics import NSpecError
from nspec.targets.loihi import chip as chips
from nspec.targets.loihi import energy
from nspec.targets.loihi import profile as profiles

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from helpers import PES, channel  # noqa: E402

LOIHI1 = (Path(nspec.__file__).parent / "targets/loihi/profiles/loihi1.yaml").read_text()
# 4 compartments a core and one core a tile: an 8-neuron ensemble spans two cores one hop apart
TINY = LOIHI1.replace("compartments: 1024", "compartments: 4").replace("cores_per_tile: 4", "cores_per_tile: 1") \
    .replace("tiles_x: 8", "tiles_x: 16").replace("tiles_y: 4", "tiles_y: 8").replace("name: loihi1", "name: tiny")

SMALL = """
nspec: 1
name: small
seed: 3
inputs:
  u: {function: "0.8 * sin(2 * pi * 3 * t)"}
ensembles:
  a: {n_neurons: 8, dimensions: 1}
connections:
  - {from: u, to: a}
probes:
  a: {of: a, synapse: 0.01}
targets:
  loihi: {profile: tiny.yaml}
"""


def _hand_count(sim, steps: int) -> dict:
    """Step the emulator and count from the chip IR and the spikes alone: every spike of source j sends one
    message into each table with a nonzero weight in column j and reaches that column's nonzero weights
    (these tables are small and fully nonzero, so dense and sparse layouts store the same synapses)."""
    chip = sim.chip
    core_of = {b: i for i, c in enumerate(chip.placement.cores) for b in c.blocks}
    xy = {i: (c.core % 16, c.core // 16) for i, c in enumerate(chip.placement.cores)}
    groups = {g.name: g for g in chip.groups}
    comp_core = np.zeros(chip.n_compartments, int)
    for b in chip.blocks:
        comp_core[groups[b.group].offset + b.lo:groups[b.group].offset + b.hi] = core_of[b.name]
    n = len(chip.placement.cores)
    hand = {"synops": np.zeros(n, int), "active": np.zeros(n, int), "out": np.zeros(n, int), "hops": 0,
            "messages": 0, "host": 0}
    for _ in range(steps):
        sim.step()
        sv = sim.sv.copy()
        live = (sim.acc != 0) | (sim.u != 0) | (sim.v != 0)
        np.add.at(hand["active"], comp_core[live], 1)
        for t in chip.synapses:
            assert t.learned or np.all(t.w != 0) or not np.any(t.w != 0)
            off = groups[t.pre].offset if t.pre_kind == "group" else next(i.offset for i in chip.inputs
                                                                           if i.name == t.pre)
            dst = core_of[t.block]
            for k in np.flatnonzero(sv[off:off + t.w.shape[1]]):
                hand["synops"][dst] += np.count_nonzero(t.w[:, k])
                hand["messages"] += 1
                if t.pre_kind == "group":
                    src = comp_core[off + k]
                    hand["out"][src] += 1
                    hand["hops"] += abs(xy[src][0] - xy[dst][0]) + abs(xy[src][1] - xy[dst][1])
                else:
                    hand["host"] += 1
                    hand["hops"] += xy[dst][0] + xy[dst][1]  # the host enters at tile (0, 0)
    return hand


def test_counts_equal_a_hand_count_across_cores_and_hops(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    spec = tmp_path / "s.yaml"
    spec.write_text(SMALL)
    sim = nspec.compile(str(spec), "loihi").simulator()
    chip = sim.chip
    assert chip.placement.n_cores >= 3  # a's two blocks, its readout
    hand = _hand_count(sim, 400)
    got = sim.counter.counts()
    assert got["steps"] == 400
    assert got["per_core"]["synops"] == hand["synops"].tolist()
    assert got["per_core"]["updates_active"] == hand["active"].tolist()
    cap = np.array([c.use.compartments for c in chip.placement.cores])
    assert got["per_core"]["updates_idle"] == (400 * cap - hand["active"]).tolist()
    assert got["per_core"]["spikes_out"] == hand["out"].tolist()
    assert got["messages"] == hand["messages"] and got["host_to_chip_messages"] == hand["host"]
    assert got["hops_x"] + got["hops_y"] == hand["hops"] > 0
    assert got["chip_to_host_values"] == 400 * 1 and got["host_to_chip_errors"] == 0
    assert sum(hand["synops"]) > 0 and sum(hand["out"]) > 0


def test_learning_updates_and_error_values_are_counted_each_weight_epoch():
    sim = nspec.compile(nspec.loads(PES + "targets:\n  loihi: {}\n", path="pes.yaml"), "loihi").simulator()
    chip = sim.chip
    sim.run(0.1)
    got = sim.counter.counts()
    core_of = {b: i for i, c in enumerate(chip.placement.cores) for b in c.blocks}
    want = np.zeros(len(chip.placement.cores), int)
    for t in chip.synapses:
        if t.learned:
            want[core_of[t.block]] += t.w.size * (100 // 4)  # a weight epoch every 4 steps
    assert want.sum() > 0 and got["per_core"]["learning_updates"] == want.tolist()
    assert got["host_to_chip_errors"] == 2 * (100 // 4)  # the 2-D error, each epoch


def test_the_estimate_weighs_the_counts_with_the_profile_table():
    sim = nspec.compile(nspec.loads(channel(0), path="c.yaml"), "loihi").simulator()
    sim.run(0.2)
    counts, prof = sim.counter.counts(), sim.prof
    cost = sim.cost()
    pc = {k: np.sum(v) / 200 for k, v in counts["per_core"].items()}
    c = prof.cost
    dyn = (pc["synops"] * c("synop_energy") + pc["updates_active"] * c("update_active_energy")
           + pc["updates_idle"] * c("update_idle_energy") + pc["learning_updates"] * c("learn_energy")
           + (counts["messages"] * c("spike_energy") + counts["hops_x"] * c("hop_x_energy")
              + counts["hops_y"] * c("hop_y_energy")) / 200 + c("barrier_energy")
           + (counts["host_to_chip_messages"] * c("io_spike_energy")
              + (counts["host_to_chip_errors"] + counts["chip_to_host_values"]) * c("io_message_energy")) / 200)
    assert cost["dynamic_energy_per_step_nJ"] == pytest.approx(dyn / 1e3, rel=1e-12)
    static = c("static_power") * 1e-3 * 0.001 * 1e9  # mW -> W, x dt, J -> nJ
    assert cost["static_energy_per_step_nJ"] == pytest.approx(static, rel=1e-12)
    assert cost["mean_power_mW"] == pytest.approx((dyn / 1e3 + static) * 1e-9 / 0.001 * 1e3, rel=1e-12)
    assert cost["chip_time_per_step_us"] > c("barrier_time_one_tile") / 1e3 and cost["real_time"]
    assert cost["cost_table"]["synop_energy"]["source"].startswith("Davies")
    io_us = (counts["host_to_chip_messages"] * c("io_spike_time")
             + (counts["host_to_chip_errors"] + counts["chip_to_host_values"]) * c("io_message_time")) / 200 / 1e3
    assert cost["host_io"]["time_per_step_us"] == pytest.approx(io_us, rel=1e-12)
    assert cost["step_time_us"] == pytest.approx(cost["chip_time_per_step_us"] + io_us, rel=1e-12)
    # at the chip's own rate the steps run back to back: the same dynamic energy over the step time
    assert cost["own_rate"]["steps_per_s"] == pytest.approx(1e6 / cost["step_time_us"], rel=1e-12)
    assert cost["own_rate"]["dynamic_power_mW"] == pytest.approx(dyn / cost["step_time_us"] / 1e3, rel=1e-12)
    assert cost["static_power_mW"] == c("static_power")


def test_the_real_time_verdict_counts_host_io():
    """A chip step well inside dt, with host I/O that is not: the step does not keep real time."""
    data = profiles.load("loihi1").data
    slow_io = {**data, "cost": {**data["cost"], "io_spike_time": {"value": 2e6, "source": "a test's"}}}
    art = nspec.compile(nspec.loads(channel(0), path="c.yaml"), "loihi")
    sim = art.simulator()
    sim.run(0.1)
    fast = sim.cost()
    slow = energy.estimate(sim.chip, profiles.from_data(slow_io), sim.counter.counts())
    assert fast["real_time"] and slow["chip_time_per_step_us"] == fast["chip_time_per_step_us"] < 1e3
    assert not slow["real_time"] and slow["step_time_us"] > 1e3 and "slower than real time" in energy.text(slow)


def test_loihi2_borrows_each_cost_from_loihi1_and_says_so():
    one, two = profiles.load("loihi1")["cost"], profiles.load("loihi2")["cost"]
    assert one.keys() == two.keys()
    for key in one:
        assert two[key]["value"] == one[key]["value"], key
        assert two[key]["source"].startswith("assumed equal to Loihi 1's"), key


def test_estimates_are_deterministic():
    art = nspec.compile(nspec.loads(channel(0), path="c.yaml"), "loihi")
    runs = []
    for _ in range(2):
        sim = art.simulator()
        sim.run(0.1)
        runs.append(json.dumps(sim.cost(), sort_keys=True))
    sim.reset()
    sim.run(0.1)
    assert runs[0] == runs[1] == json.dumps(sim.cost(), sort_keys=True)
    from nspec.targets.loihi.board import predicted_cost

    again = nspec.compile(nspec.loads(channel(0), path="c.yaml"), "loihi", cache=False)
    assert json.dumps(predicted_cost(art.graph)) == json.dumps(predicted_cost(again.graph))


SYNOP = 'synop_energy: {value: 23.6, source: "Davies Table 2: energy per synaptic spike op (min)"}'


@pytest.mark.parametrize("old, new, where", [
    (SYNOP, "synop_energy: 23.6", "cost.synop_energy"),  # no source
    (SYNOP, 'synop_energy: {value: 23.6, source: ""}', "cost.synop_energy"),
    (SYNOP, 'synop_energy: {value: -1, source: "x"}', "cost.synop_energy"),
    (SYNOP, SYNOP + '\n  bogus: {value: 1, source: "x"}', "cost.bogus"),
    ("tiles_y: 4", "tiles_y: 3", "mesh"),  # 96 places for 128 cores
])
def test_a_bad_cost_table_or_mesh_is_ns403(old, new, where):
    bad = LOIHI1.replace(old, new)
    assert bad != LOIHI1
    with pytest.raises(NSpecError) as e:
        profiles.check(nspec.schema.loader.load_text(bad, "p.yaml").data, "p.yaml")
    assert e.value.codes == ["NS403"] and where in e.value.diagnostics[0].message


def test_run_writes_cost_json_and_report_prints_it(tmp_path, capsys):
    from nspec.cli import main

    spec = tmp_path / "c.yaml"
    spec.write_text(channel(0))
    assert main(["run", str(spec), "--target", "loihi", "--duration", "0.05", "-o", str(tmp_path / "r"),
                 "--quiet"]) == 0
    cost = json.loads((tmp_path / "r" / "cost.json").read_text())
    assert cost["format"] == energy.FORMAT and cost["steps"] == 50 and (tmp_path / "r" / "cost.png").is_file()
    capsys.readouterr()
    assert main(["report", str(tmp_path / "r")]) == 0
    assert f"{cost['energy_per_step_nJ']:.4g} nJ" in capsys.readouterr().out
    for bad in ("{}", "[" * 100000 + "]" * 100000, '{"format": "nspec-loihi-cost/1", "energy_nJ": 3}'):
        (tmp_path / "r" / "cost.json").write_text(bad)
        assert main(["report", str(tmp_path / "r")]) == 1
        assert "NS450" in capsys.readouterr().err


def test_the_compile_report_predicts_the_counted_energy_within_25_percent():
    art = nspec.compile(nspec.loads(channel(0), path="c.yaml"), "loihi")
    sim = art.simulator()
    sim.run(1.0)
    counted = sim.cost()["dynamic_energy_per_step_nJ"]
    chip = chips.get(art.graph)
    from nspec.targets.loihi.board import predicted_cost

    predicted = predicted_cost(art.graph)["dynamic_energy_per_step_nJ"]
    assert abs(predicted / counted - 1) < 0.25
    assert "predicted from firing rates" in art.report() and chip.placement.n_cores == 1


# -- the Loihi 2 profile ----------------------------------------------------------------------
EXAMPLES = sorted((HERE.parent.parent / "specs" / "examples").glob("*.yaml"))


def _cores(path, profile: str) -> int | None:
    try:
        art = nspec.compile(str(path), "loihi", options={"profile": profile})
    except NSpecError as e:
        assert set(e.codes) == {"NS401"}, e.codes  # a feature the chip lacks, on either profile
        return None
    return chips.get(art.graph).placement.n_cores


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_compiles_for_loihi2_on_no_more_cores_than_loihi1(path):
    one, two = _cores(path, "loihi1"), _cores(path, "loihi2")
    assert (one is None) == (two is None)
    assert one is None or two <= one


def test_loihi2_runs_the_emulator_and_the_cost_model():
    art = nspec.compile(nspec.loads(channel(0, n=3000), path="c.yaml"), "loihi", options={"profile": "loihi2"})
    one = nspec.compile(nspec.loads(channel(0, n=3000), path="c.yaml"), "loihi")
    assert chips.get(art.graph).placement.n_cores < chips.get(one.graph).placement.n_cores
    sim = art.simulator()
    sim.run(0.05)
    cost = sim.cost()
    assert cost["profile"] == "loihi2" and cost["per_step"]["synops"] > 0
    assert "not published" in cost["cost_table"]["synop_energy"]["source"]


@pytest.mark.slow
def test_rover_full_needs_fewer_cores_on_loihi2():
    path = HERE.parent.parent / "specs" / "rover" / "rover_full.yaml"
    assert _cores(path, "loihi2") < _cores(path, "loihi1")


# -- nspec lint: the cost before running -----------------------------------------------------------
COMPILES = ["channel", "functions", "pes", "rover_sketch"]  # the examples that compile for loihi


@pytest.mark.parametrize("name", COMPILES)
def test_the_predicted_energy_is_within_25_percent_of_the_count(name):
    """What W113 and the compile report predict, against what the emulator counts over 0.3 s."""
    from nspec.targets.loihi.board import predicted_cost

    art = nspec.compile(str(HERE.parent.parent / "specs" / "examples" / f"{name}.yaml"), "loihi")
    predicted = predicted_cost(art.graph)["dynamic_energy_per_step_nJ"]
    sim = art.simulator()
    sim.run(0.3)
    counted = sim.cost()["dynamic_energy_per_step_nJ"]
    assert abs(predicted / counted - 1) < 0.25, (predicted, counted)


def test_w113_notes_the_predicted_cost_at_the_targets_line():
    from nspec.lint import Settings, lint_spec
    from nspec.targets.loihi.board import predicted_cost

    text = channel(0) + "targets:\n  loihi: {}\n"
    notes = lint_spec(nspec.loads(text, path="c.yaml"), Settings(select=frozenset({"W113"})))
    assert [(d.code, d.severity, d.loc.line) for d in notes] == [("W113", "note", text_line(text, "  loihi: {}"))]
    want = predicted_cost(nspec.compile(nspec.loads(text, path="c.yaml"), "loihi").graph)
    assert f"{want['dynamic_energy_per_step_nJ']:.4g} nJ a step" in notes[0].message
    assert lint_spec(nspec.loads(channel(0), path="c.yaml"), Settings(select=frozenset({"W113"}))) == []


def test_w114_when_the_chip_cannot_keep_real_time():
    from nspec.lint import Settings, lint_spec

    slow = channel(0, n=1000).replace("seed: 0", "seed: 0\ndt: 0.00001") + "targets:\n  loihi: {}\n"
    fast = channel(0) + "targets:\n  loihi: {}\n"
    only = Settings(select=frozenset({"W113", "W114"}))
    codes = lambda text: [(d.code, d.loc.line) for d in lint_spec(nspec.loads(text, path="c.yaml"), only)]  # noqa
    assert ("W114", text_line(slow, "  loihi: {}")) in codes(slow)
    assert "W114" not in [c for c, _ in codes(fast)]


def text_line(text: str, line: str) -> int:
    return text.splitlines().index(line) + 1


@pytest.mark.mujoco
def test_host_io_fitted_on_the_keyword_spotter_holds_out_of_sample_on_the_arm():
    """bench/bench_cost.py's fit and checks, rerun with a shorter arm run (1,000 steps): the profile's host I/O is
    the keyword spotter's fit (0.5%), which gives back its published figures (in sample, 0.98-1.02) and lands the
    arm's 170 us and the reverse fit within 2x (out of sample), as docs/cost.md states."""
    pytest.importorskip("mujoco")  # the arm's recorded reach
    sys.path.insert(0, str(HERE.parent.parent / "bench"))
    import bench_cost

    d = bench_cost.measure(100, 1000, None)  # the fit's 100 inferences, as bench_cost.py runs them
    for c in d["checks"]:
        lo, hi = bench_cost.BANDS[c["sample"]]
        assert lo <= c["ratio"] <= hi, c
    for key, entry in d["profile_io"].items():
        fitted = d["fit"]["io_time_ns"] if key.endswith("time") else d["fit"]["io_energy_pJ"]
        assert entry["value"] == pytest.approx(fitted, rel=0.005), key
