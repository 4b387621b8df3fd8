"""Where nspec writes (issue #13, part writes): nothing it did not make is replaced, every write
stays under its output folder, names that become file names are names, and modes follow the umask."""

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.cli import main
from nspec.diagnostics import NSpecError
from nspec.outputs import OutputDir, write_file

SPEC = """nspec: 1
name: w
inputs:
  u: {function: "sin(t)"}
ensembles:
  a: {n_neurons: 10, dimensions: 1}
connections:
  - {from: u, to: a}
probes:
  a_out: {of: a, synapse: 0.01}
"""


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("NSPEC_CACHE_DIR", str(tmp_path / "cache"))


def spec_in(folder: Path, text: str = SPEC) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "spec.yaml").write_text(text)
    return folder / "spec.yaml"


def tree(folder: Path) -> dict:
    """Every entry under folder with its content (files) or None (folders): to see that nothing changed."""
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() and not p.is_symlink() else None
            for p in sorted(folder.rglob("*")) if p.relative_to(folder).parts[0] != "cache"}


def codes(capsys) -> list[str]:
    err = capsys.readouterr().err
    return [w for w in err.replace(":", " ").split() if w.startswith("NS") and w[2:].isdigit()]


# --------------------------------------------------------------------------- compile -o


@pytest.mark.parametrize("what", ["folder", "file", "cwd", "ancestor", "symlink"])
def test_compile_refuses_what_it_did_not_make(tmp_path, monkeypatch, capsys, what):
    spec = spec_in(tmp_path / "proj" / "sub")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("years of work")
    (tmp_path / "notes.txt").write_text("keep me")
    os.symlink(tmp_path / "mine", tmp_path / "link")
    monkeypatch.chdir(tmp_path / "proj" / "sub")
    dest = {"folder": tmp_path / "mine", "file": tmp_path / "notes.txt", "cwd": Path("."),
            "ancestor": tmp_path / "proj", "symlink": tmp_path / "link"}[what]
    before = tree(tmp_path)
    assert main(["compile", str(spec), "-o", str(dest)]) == 1
    assert codes(capsys) == ["NS120"]
    assert tree(tmp_path) == before  # nothing touched, no stray temporary folder


def test_compile_replaces_only_an_artifact_and_leaves_nothing_beside_it(tmp_path, capsys):
    spec = spec_in(tmp_path / "proj")
    (tmp_path / "empty").mkdir()
    assert main(["compile", str(spec), "-o", str(tmp_path / "empty")]) == 0
    assert main(["compile", str(spec), "-o", str(tmp_path / "empty")]) == 0  # an earlier artifact: replaced
    assert main(["compile", str(spec), "-o", str(tmp_path / "new" / "art")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "empty", "new", "proj"]
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["art"]
    assert json.loads((tmp_path / "empty" / "manifest.json").read_text())["name"] == "w"


def test_a_failed_build_leaves_the_old_artifact(tmp_path, monkeypatch):
    art = nspec.compile(spec_in(tmp_path / "proj"), cache=False)
    art.save(tmp_path / "art")
    before = tree(tmp_path / "art")
    monkeypatch.setattr(type(art), "report", lambda self: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        art.save(tmp_path / "art")
    assert tree(tmp_path / "art") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["art", "proj"]


# --------------------------------------------------------------------------- confined writes


def test_output_dir_keeps_every_write_inside(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", tmp_path / "out" / "robot")
    out = OutputDir(tmp_path / "out")
    for rel, code in [("../x.png", "NS121"), ("/tmp/x.png", "NS121"), ("a/../../x", "NS121"), ("", "NS121"),
                      ("robot/m.xml", "NS122")]:
        with pytest.raises(NSpecError) as e:
            out.write(rel, b"x")
        assert e.value.codes == [code], rel
    assert list((tmp_path / "elsewhere").iterdir()) == []
    os.symlink(tmp_path / "elsewhere" / "target", tmp_path / "out" / "f.txt")
    out.write("f.txt", "new")  # a symlink at the name is replaced, not written through
    assert not (tmp_path / "elsewhere" / "target").exists() and (tmp_path / "out" / "f.txt").read_text() == "new"


def test_probe_names_are_names(tmp_path):
    text = SPEC.replace("a_out:", '"../../x":')
    with pytest.raises(NSpecError) as e:
        nspec.load(spec_in(tmp_path, text))
    assert [(d.code, d.loc.line) for d in e.value.diagnostics] == [("NS117", 10)]


def test_tampered_probe_name_never_becomes_a_path(tmp_path, capsys):
    art = nspec.compile(spec_in(tmp_path / "proj"), cache=False)
    art.save(tmp_path / "art")
    m = json.loads((tmp_path / "art" / "manifest.json").read_text())
    text = json.dumps(m).replace('"probe:a_out"', '"probe:../../x"')
    assert text != json.dumps(m)
    (tmp_path / "art" / "manifest.json").write_text(text)
    rc = main(["run", str(tmp_path / "art"), "--duration", "0.01", "--quiet", "-o", str(tmp_path / "a" / "b")])
    assert rc == 1 and set(codes(capsys)) & {"NS121", "NS302"}
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "a").exists()  # refused before anything


# --------------------------------------------------------------------------- run -o


def test_run_writes_only_where_it_may(tmp_path, capsys):
    spec = spec_in(tmp_path / "proj")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "a_out.png").write_bytes(b"my figure")
    (tmp_path / "file").write_text("keep")
    before = tree(tmp_path)
    for dest in ("mine", "file"):
        assert main(["run", str(spec), "--duration", "0.01", "--quiet", "-o", str(tmp_path / dest)]) == 1
        assert codes(capsys) == ["NS120"]
    assert tree(tmp_path) == before
    out = tmp_path / "out"
    assert main(["run", str(spec), "--duration", "0.01", "--quiet", "-o", str(out)]) == 0
    (out / "stale.png").write_bytes(b"an earlier run's")  # listed as nspec's own: removed by the next run
    marker = json.loads((out / ".nspec-run.json").read_text())
    marker["files"].append("stale.png")
    (out / ".nspec-run.json").write_text(json.dumps(marker))
    (out / "readme.txt").write_text("the user's")  # not listed: kept
    assert main(["run", str(spec), "--duration", "0.01", "--quiet", "--no-plots", "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".nspec-run.json", "probes.npz", "readme.txt"]


# --------------------------------------------------------------------------- modes


@pytest.mark.parametrize("mask", [0o022, 0o002])
def test_files_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        art = nspec.compile(spec_in(tmp_path / "proj"))
        art.save(tmp_path / "art")
        write_file(tmp_path / "w" / "weights.npz", lambda f: np.savez(f, a=np.zeros(2)))
        assert main(["run", str(tmp_path / "art"), "--duration", "0.01", "--quiet", "-o", str(tmp_path / "o")]) == 0
    finally:
        os.umask(old)
    files = [*(tmp_path / "art").iterdir(), tmp_path / "w" / "weights.npz", *(tmp_path / "o").iterdir(),
             *(p for p in (tmp_path / "cache").rglob("*") if p.is_file())]
    assert {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o666 & ~mask}
    assert stat.S_IMODE((tmp_path / "art").stat().st_mode) == 0o777 & ~mask


# --------------------------------------------------------------------------- report, schema


def test_report_does_not_follow_a_symlink_out(tmp_path, capsys):
    art = nspec.compile(spec_in(tmp_path / "proj"), cache=False)
    art.save(tmp_path / "art")
    (tmp_path / "secret").write_text("API_KEY=hunter2")
    (tmp_path / "art" / "report.txt").unlink()
    os.symlink(tmp_path / "secret", tmp_path / "art" / "report.txt")
    assert main(["report", str(tmp_path / "art")]) == 1  # NS302: not a regular file inside the artifact
    out = capsys.readouterr()
    assert "hunter2" not in out.out + out.err


def test_schema_output(tmp_path, capsys):
    assert main(["schema", "-o", str(tmp_path / "missing" / "dir" / "s.json")]) == 0  # parents are made
    assert json.loads((tmp_path / "missing" / "dir" / "s.json").read_text())["type"] == "object"
    (tmp_path / "f").write_text("x")
    assert main(["schema", "-o", str(tmp_path / "f" / "s.json")]) == 1  # a file where a folder must be
    assert main(["schema", "-o", str(tmp_path / "missing")]) == 1  # a folder where the file must be
    assert codes(capsys) == ["NS123", "NS120"]


# --------------------------------------------------------------------------- robot files


def test_robot_files_are_stored_at_normalised_paths(tmp_path):
    """Files an MJCF names go under robot/ at their path below the MJCF; a name with '..' is refused
    (the copied MJCF would still name it by that path, outside the artifact)."""
    pytest.importorskip("mujoco")
    from nspec.robots.artifact import from_spec

    folder = tmp_path / "a" / "b"
    (folder / "parts").mkdir(parents=True)
    (folder / "parts" / "part.xml").write_text('<mujoco><worldbody><body name="p"><geom type="sphere" size="0.1"/>'
                                               "</body></worldbody></mujoco>")
    robot = ('<mujoco><include file="{}"/><worldbody><body name="base"><joint name="j" type="slide"/>'
             '<geom type="box" size="0.1 0.1 0.1"/></body></worldbody></mujoco>')
    spec = folder / "spec.yaml"
    spec.write_text("nspec: 1\nname: r\nrobot:\n  mjcf: robot.xml\n  sensors:\n    q: {joint: j, quantity: qpos}\n")
    (folder / "robot.xml").write_text(robot.format("parts/part.xml"))
    section = from_spec(nspec.load(spec))
    assert sorted(section.files) == ["robot/parts/part.xml", "robot/robot.xml"]
    (folder / "robot.xml").write_text(robot.format("../../a/b/parts/part.xml"))
    with pytest.raises(NSpecError) as info:
        from_spec(nspec.load(spec))
    assert [d.code for d in info.value.diagnostics] == ["NS500"]


# --------------------------------------------------------------------------- other output folders and files


def test_a_folder_without_the_run_marker_is_not_taken_for_a_run_output(tmp_path):
    """Only the marker says a folder is a run's: files that look like a run's output may be the user's."""
    spec = spec_in(tmp_path / "proj")
    out = tmp_path / "out"
    out.mkdir()
    (out / "probes.npz").write_bytes(b"mine")
    (out / "metrics.json").write_bytes(b"mine")
    assert main(["run", str(spec), "--duration", "0.01", "--quiet", "-o", str(out)]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "probes.npz"]
    assert (out / "metrics.json").read_bytes() == b"mine"


def test_sweep_results_go_only_into_a_results_folder(tmp_path):
    from nspec.experiments.results import Store

    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "results.csv").write_text("my table")
    with pytest.raises(NSpecError) as e:
        Store(tmp_path / "mine").lock()
    assert e.value.codes == ["NS120"] and (tmp_path / "mine" / "results.csv").read_text() == "my table"
    (tmp_path / "res").mkdir()
    os.symlink(tmp_path / "mine" / "results.csv", tmp_path / "res" / ".lock")
    with pytest.raises(NSpecError) as e:  # a .lock symlink does not make a results folder, and is not followed
        Store(tmp_path / "res").lock()
    assert e.value.codes == ["NS120"] and (tmp_path / "mine" / "results.csv").read_text() == "my table"
    s = Store(tmp_path / "new")
    s.lock()
    s.write_meta({"a": 1})
    s.unlock()
    Store(tmp_path / "new").lock()  # its own folder again


def test_summary_plots_go_only_into_a_plots_folder(tmp_path):
    from nspec.experiments.summary import draw

    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "paper.tex").write_text("mine")
    with pytest.raises(NSpecError) as e:
        draw({"metrics": [], "groups": []}, tmp_path / "mine")
    assert e.value.codes == ["NS120"]


def test_an_output_file_is_never_an_input(tmp_path):
    from nspec.outputs import refuse_inputs

    spec = spec_in(tmp_path)
    with pytest.raises(NSpecError) as e:
        refuse_inputs(tmp_path / "." / "spec.yaml", [spec])
    assert e.value.codes == ["NS120"]
    refuse_inputs(tmp_path / "w.npz", [spec])


def test_a_named_output_file_replaces_only_a_file_of_its_own_kind(tmp_path):
    """schema -o, plot -o, train and dataset outputs overwrite an earlier output of theirs, never a user's file."""
    mine = tmp_path / "notes.md"
    mine.write_text("precious")
    assert main(["schema", "-o", str(mine)]) == 1
    assert mine.read_text() == "precious"
    schema = tmp_path / "s.json"
    assert main(["schema", "-o", str(schema)]) == 0 and main(["schema", "-o", str(schema)]) == 0
    spec = spec_in(tmp_path / "proj")
    assert main(["plot", "tuning", str(spec), "a", "-o", str(mine)]) == 1
    assert main(["plot", "tuning", str(spec), "a", "-o", str(spec)]) == 1  # the input itself
    assert mine.read_text() == "precious" and spec.read_text().startswith("nspec: 1")
    png = tmp_path / "a.png"
    assert main(["plot", "tuning", str(spec), "a", "-o", str(png)]) == 0
    assert main(["plot", "tuning", str(spec), "a", "-o", str(png)]) == 0


def test_broken_pipe_is_quiet(tmp_path):
    import subprocess
    import sys

    p = subprocess.run(f"{sys.executable} -m nspec.cli schema | head -c 10", shell=True, capture_output=True,
                       text=True, cwd=Path(__file__).resolve().parents[1])
    assert p.stderr == "" and p.stdout.startswith("{")
