"""Specs from Python: loads(dict) and the Builder at the Python call site, to_yaml round trips,
and validate/lint on experiment files and with --format github."""

import glob
import inspect
import json
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(glob.glob(str(ROOT / "specs" / "examples" / "*.yaml")))
EXPERIMENTS = sorted(glob.glob(str(ROOT / "specs" / "experiments" / "*.yaml")))
HERE = str(Path(__file__).resolve())


def line() -> int:
    """The line of the caller."""
    return inspect.currentframe().f_back.f_lineno


def channel(**ens_a) -> nspec.Builder:
    b = nspec.Builder("osc", dt=0.001, seed=0)
    a = b.ensemble("a", n_neurons=100, dimensions=1, **ens_a)
    u = b.input("u", function="sin(2*pi*t)")
    b.connect(u, a, synapse=0.005)
    b.probe("a_out", a, synapse=0.01)
    return b


def test_builder_gives_the_spec_a_file_gives():
    text = """nspec: 1
name: osc
dt: 0.001
seed: 0
inputs: {u: {function: "sin(2*pi*t)"}}
ensembles: {a: {n_neurons: 100, dimensions: 1}}
connections: [{from: u, to: a, synapse: 0.005}]
probes: {a_out: {of: a, synapse: 0.01}}
"""
    built = channel().build()
    assert isinstance(built, nspec.LoadedSpec)
    assert built.spec.model_dump() == nspec.loads(text, path="osc.yaml").spec.model_dump()


def test_builder_diagnostic_points_at_the_call_that_made_the_object():
    b = nspec.Builder("bad")
    b.input("u", value=1.0)
    b.ensemble("a", n_neurons=0, dimensions=1); at = line()  # noqa: E702
    with pytest.raises(nspec.NSpecError) as e:
        b.build()
    (d,) = e.value.diagnostics
    assert (d.code, d.path, d.loc.file, d.loc.line, d.loc.col) == ("NS114", "ensembles.a.n_neurons", HERE, at, 5)
    assert f"{HERE}:{at}:5: NS114" in str(e.value) and "b.ensemble(" in str(e.value)  # the caret line


def test_builder_semantic_errors_at_their_calls():
    b = nspec.Builder("bad")
    b.input("u", value=[1.0, 2.0])
    b.ensemble("a", n_neurons=50, dimensions=1)
    b.connect("u", "a"); at_dims = line()  # noqa: E702
    b.connect("a", "nowhere"); at_ref = line()  # noqa: E702
    b.ensemble("a", n_neurons=5, dimensions=1); at_dup = line()  # noqa: E702
    with pytest.raises(nspec.NSpecError) as e:
        b.build()
    got = sorted((d.code, d.loc.line) for d in e.value.diagnostics)
    assert got == sorted([("NS103", at_dup), ("NS204", at_dims), ("NS201", at_ref)])
    assert all(d.loc.file == HERE for d in e.value.diagnostics)


def test_builder_accepts_numpy_and_tuples():
    b = nspec.Builder("np")
    b.input("u", value=np.array([0.5, -0.5]))
    b.ensemble("a", n_neurons=np.int64(60), dimensions=2, max_rates={"uniform": (100, 200)})
    b.connect("u", "a", transform=np.eye(2) * 0.5)
    ls = b.build()
    assert ls.spec.ensembles["a"].n_neurons == 60
    assert ls.spec.connections[0].transform is not None


def test_loads_dict_points_at_the_caller_and_the_dict_path():
    data = {"nspec": 1, "name": "x", "ensembles": {"a": {"n_neurons": -1, "dimensions": 1}}}
    with pytest.raises(nspec.NSpecError) as e:
        at = line() + 1
        nspec.loads(data)
    (d,) = e.value.diagnostics
    assert (d.code, d.path, d.loc.file, d.loc.line) == ("NS114", "ensembles.a.n_neurons", HERE, at)
    with pytest.raises(nspec.NSpecError) as e:
        at = line() + 1
        nspec.loads({"nspec": 1, "name": "x", "inputs": {"u": {"function": "sin(q)"}}})
    (d,) = e.value.diagnostics
    assert (d.code, d.path, d.loc.line, d.loc.col) == ("NS232", "inputs.u.function", at, 9)  # no shift into Python
    assert nspec.loads({"nspec": 1, "name": "ok"}).source.file == "<dict>"


def test_loads_dict_not_plain_data_is_located():
    with pytest.raises(nspec.NSpecError) as e:
        at = line() + 1
        nspec.loads({"nspec": 1, "name": "x", "params": {"k": object()}})
    assert e.value.codes == ["NS112"] and e.value.diagnostics[0].loc.line == at


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: Path(p).name)
def test_to_yaml_round_trips_every_example(path):
    ls = nspec.load(path)
    again = nspec.loads(ls.to_yaml(), path=path)
    assert again.spec.model_dump() == ls.spec.model_dump()
    assert nspec.loads(again.to_yaml(), path=path).to_yaml() == again.to_yaml()


def test_built_spec_runs_and_writes_back():
    ls = channel().build()
    data = nspec.compile(ls, "cpu", cache=False).simulator().run(0.5)
    t = data["t"]
    target = np.sin(2 * np.pi * t)
    rmse = float(np.sqrt(np.mean((data["a_out"][t > 0.1, 0] - target[t > 0.1]) ** 2)))
    assert rmse < 0.2, rmse  # 100 neurons, 15 ms of filtering: the lag dominates
    assert nspec.loads(ls.to_yaml()).spec.model_dump() == ls.spec.model_dump()


def test_validate_checks_experiment_files_as_experiments(capsys):
    assert main(["validate", *EXPERIMENTS, *EXAMPLES]) == 0
    assert "all valid" in capsys.readouterr().out


def test_validate_reports_a_bad_experiment_as_an_experiment(tmp_path, capsys):
    (tmp_path / "nspec.toml").write_text("")
    (tmp_path / "spec.yaml").write_text(Path(EXAMPLES[1]).read_text())  # channel.yaml
    bad = tmp_path / "exp.yaml"
    bad.write_text("nspec_experiment: 1\nname: e\nspec: spec.yaml\nduration: 0.1\n"
                   "grid: {ensembles.zz.n_neurons: [10, 20]}\n")
    assert main(["validate", "--format", "json", str(bad)]) == 1
    (d,) = json.loads(capsys.readouterr().out)["diagnostics"]
    assert (d["code"], d["line"]) == ("NS240", 5)


def test_lint_checks_experiment_files(capsys):
    assert main(["lint", "--format", "github", *EXPERIMENTS]) == 0
    assert capsys.readouterr().out == ""


def test_validate_format_github(capsys):
    bad = str(ROOT / "specs" / "invalid" / "unknown_key.yaml")
    assert main(["validate", "--format", "github", EXAMPLES[0]]) == 0
    assert capsys.readouterr().out == ""
    assert main(["validate", "--format", "github", bad]) == 1
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [l for l in out if l.startswith("::error ")] and f"file={bad},line=5,col=7,title=NS110" in out[0]


def test_pre_commit_hooks_pass_on_specs_and_experiments(capsys):
    """Each hook's entry, given the files its pattern picks (as pre-commit passes them), exits 0."""
    import re

    import yaml

    hooks = yaml.safe_load((ROOT / ".pre-commit-hooks.yaml").read_text())
    staged = [str(Path(p).relative_to(ROOT)) for p in [EXAMPLES[1], *EXPERIMENTS]]  # channel.yaml
    for hook in hooks:
        argv = hook["entry"].split()
        picked = [f for f in staged if re.search(hook["files"], f)]
        assert argv[0] == "nspec" and picked == staged
        assert main([*argv[1:], *(str(ROOT / f) for f in picked)]) == 0, hook["id"]


def test_a_call_over_several_lines_is_reported_at_its_first():
    b = nspec.Builder("multi")
    at = line() + 1
    b.ensemble(
        "a",
        n_neurons=0,
        dimensions=1,
    )
    with pytest.raises(nspec.NSpecError) as e:
        b.build()
    assert e.value.diagnostics[0].loc.line == at


def test_a_notebook_cell_gets_its_caret_line():
    """Cells are not files; their text is in linecache, as IPython puts it there."""
    import linecache

    src = 'import nspec\nb = nspec.Builder("x")\nb.ensemble("a", n_neurons=0, dimensions=1)\nb.build()\n'
    name = "/nonexistent/ipykernel_1/123.py"
    linecache.cache[name] = (len(src), None, src.splitlines(True), name)
    try:
        with pytest.raises(nspec.NSpecError) as e:
            exec(compile(src, name, "exec"), {"__name__": "__main__"})
    finally:
        linecache.cache.pop(name, None)
    (d,) = e.value.diagnostics
    assert (d.loc.file, d.loc.line) == (name, 3)
    assert '   3 | b.ensemble("a", n_neurons=0, dimensions=1)' in str(e.value)


@pytest.mark.parametrize("name", ["1e3", "-2e-4", ".5", "2001-12-14", "yes", "0b11", "null", "a: b"])
def test_strings_that_read_as_other_types_stay_strings(name):
    """A dict (and to_yaml) write strings the loader would read as a number or a YAML 1.1 form quoted."""
    ls = nspec.loads({"nspec": 1, "name": name, "inputs": {"u": {"function": "1e-3"}}})
    assert ls.spec.name == name and ls.spec.inputs["u"].function == "1e-3"
    again = nspec.loads(ls.to_yaml())
    assert again.spec.name == name and again.spec.inputs["u"].function == "1e-3"


def test_build_path_anchors_the_files_a_spec_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    b = nspec.Builder("files")
    b.ensemble("a", n_neurons=30, dimensions=2, encoders={"file": "data/encoders_30x2.npy"}); at = line()  # noqa: E702
    with pytest.raises(nspec.NSpecError) as e:  # relative to the working folder: not there
        b.build(root=tmp_path)
    assert [(d.code, d.loc.line) for d in e.value.diagnostics] == [("NS210", at)]
    ls = b.build(path=ROOT / "specs" / "examples" / "from_python.yaml")
    assert ls.base_dir == ROOT / "specs" / "examples" and ls.spec.ensembles["a"].n_neurons == 30
