"""Experiment files are checked like specs: codes and lines, never wording."""

from pathlib import Path

import pytest

import nspec
from nspec.experiments import load, loads

ROOT = Path(__file__).resolve().parents[2]

SPEC = """\
nspec: 1
name: chan
seed: 0
params: {k: 1.0}
inputs:
  u: {function: "sin(2 * pi * t)"}
ensembles:
  a: {n_neurons: 30, dimensions: 1}
  b: {n_neurons: 30, dimensions: 1}
connections:
  - {from: u, to: a}
  - {from: a, to: b, transform: k}
probes:
  b_out: {of: b, synapse: 0.01}
"""

HEAD = """\
nspec_experiment: 1
name: t
spec: chan.yaml
duration: 0.1
"""


@pytest.fixture
def write(tmp_path):
    (tmp_path / "chan.yaml").write_text(SPEC)

    def _write(body: str):
        p = tmp_path / "exp.yaml"
        p.write_text(HEAD + body)
        return p

    return _write


def diags(path):
    with pytest.raises(nspec.NSpecError) as e:
        load(path)
    return [(d.code, d.loc.line if d.loc else None) for d in e.value.diagnostics]


def test_examples_validate():
    for p in sorted((ROOT / "specs" / "experiments").glob("*.yaml")):
        exp = load(p)
        assert exp.trials(), p


def test_unknown_override_path_is_ns240_at_its_line(write):
    p = write("grid:\n  ensembles.a.n_neurons: [10, 20]\n  ensembles.a.n_neuron: [10]\n"
              "  ensembles.c.n_neurons: [10]\n  connections[5].synapse: [0.01]\n  dt.x: [1]\n")
    assert diags(p) == [("NS240", 7), ("NS240", 8), ("NS240", 9), ("NS240", 10)]


def test_ns240_notes_offer_the_valid_names(write):
    p = write("set:\n  ensembles.a.n_neuron: 10\n")
    with pytest.raises(nspec.NSpecError) as e:
        load(p)
    (d,) = e.value.diagnostics
    assert d.code == "NS240" and d.loc.line == 6 and any("n_neurons" in n for n in d.notes)


def test_fields_absent_from_the_spec_and_list_items_can_be_overridden(write):
    exp = load(write("grid:\n  ensembles.a.radius: [1.0, 2.0]\n  connections[1].synapse: [0.01]\n"
                     "  connections.0.synapse: [null]\n  targets.cpu.dtype: [float32]\n  params.k: [2.0]\n"))
    trials = exp.trials()
    assert len(trials) == 2
    data = trials[1].spec.data
    assert data["ensembles"]["a"]["radius"] == 2.0 and data["connections"][1]["synapse"] == 0.01
    assert data["connections"][0]["synapse"] is None and data["targets"] == {"cpu": {"dtype": "float32"}}


def test_bad_override_value_points_at_the_value_in_the_experiment(write):
    p = write("grid:\n  ensembles.a.n_neurons: [10,\n    0]\n  connections[1].transform: [zz]\n")
    assert sorted(diags(p)) == [("NS114", 7), ("NS216", 8)]


def test_sweep_shape_errors_are_ns241(write):
    p = write("seeds: [0, 1]\nset:\n  seed: 3\n  ensembles.a.n_neurons: 10\n"
              "grid:\n  ensembles.a.n_neurons: [10, 20]\n  ensembles.b.n_neurons: []\n")
    assert sorted(diags(p)) == [("NS241", 7), ("NS241", 10), ("NS241", 11)]


def test_metric_structure_errors(write):
    p = write("metrics:\n  q: {rmsee: b_out}\n  w: {timing: wall}\n")
    assert sorted(diags(p)) == [("NS113", 7), ("NS242", 6)]


def test_metric_meaning_errors(write):
    p = write("metrics:\n  r: {rmse: b_ou, reference: \"sin(t)\"}\n"
              "  s: {rmse: b_out, reference: \"sin(t) +\"}\n  x: {task: reach}\n"
              "  status: {final: b_out}\n  m: {mean: b_out, after: 0.5, until: 0.2}\n")
    assert sorted(diags(p)) == [("NS201", 6), ("NS230", 7), ("NS241", 8), ("NS241", 9), ("NS241", 10)]


def test_structure_errors_use_schema_codes(write, tmp_path):
    assert diags(write("what: 1\n")) == [("NS110", 5)]
    assert diags(write("seeds: {count: 0}\n")) == [("NS114", 5)]
    missing = tmp_path / "exp2.yaml"
    missing.write_text(HEAD.replace("chan.yaml", "nothere.yaml"))
    assert diags(missing) == [("NS100", 3)]


def test_unregistered_target_is_a_warning(write):
    exp = load(write("targets: [cpu, loihi_not_here]\n"))
    assert [(d.code, d.severity, d.loc.line) for d in exp.warnings] == [("NS400", "warning", 5)]
    assert [t.target for t in exp.trials()] == ["cpu", "loihi_not_here"]


def test_unknown_task_is_ns502(write):
    assert diags(write("task: {type: robot_reach}\n")) == [("NS502", 5)]


def test_trial_keys_depend_on_spec_target_and_settings(write):
    a = load(write("seeds: [0, 1]\ntargets: [cpu, torch]\n")).trials()
    assert len({t.key for t in a}) == 4
    b = load(write("seeds: [0, 1]\ntargets: [cpu, torch]\n# a comment changes nothing\n")).trials()
    assert [t.key for t in a] == [t.key for t in b]
    c = load(write("seeds: [0, 1]\ntargets: [cpu, torch]\nduration: 0.2\n".replace("duration: 0.2\n", "")
                   .replace("seeds", "duration: 0.2\nseeds") if False else "seeds: [0, 1]\ntargets: [cpu, torch]\n"
                   "metrics: {m: {final: b_out}}\n")).trials()
    assert not {t.key for t in a} & {t.key for t in c}


def test_loads_names_the_file():
    with pytest.raises(nspec.NSpecError) as e:
        loads("nspec_experiment: 2\nname: x\nspec: a.yaml\n", path="e.yaml")
    assert [(d.code, d.loc.file, d.loc.line) for d in e.value.diagnostics] == [("NS113", "e.yaml", 1)]
