"""Issue #13, reads: every file a spec names is confined to the project root, read only when it is a
regular file of bounded size, judged by its headers before any data is decompressed, checked finite,
and never quoted when it is not what the spec says it is."""

from __future__ import annotations

import io
import os
import signal
import zipfile
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.diagnostics import Diagnostic, NSpecError, SourceLoc, render_text
from nspec.schema import check_files

SECRET = "AWS_SECRET=hunter2hunter2"

SPEC = """\
nspec: 1
name: reads
inputs:
  u: {value: [0.5]}
ensembles:
  a: {n_neurons: 20, dimensions: 1}
connections:
  - {from: u, to: a, transform: {file: TRANSFORM}}
"""
TRANSFORM_LINE = 8

STACK = """\
nspec: 1
name: stack
inputs:
  u: {value: [0.5, 0.2]}
layers:
  l:
    input: u
    weights: WEIGHTS
    neuron: relu
    stack:
      - {type: dense, units: 2}
"""
WEIGHTS_LINE = 8


@pytest.fixture(autouse=True)
def no_hang():
    """A read that blocks (a FIFO) fails the test instead of hanging the run."""
    def fail(*_):
        raise TimeoutError("a read blocked")
    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture
def proj(tmp_path) -> Path:
    """A project folder (marked by nspec.toml) inside tmp_path; tmp_path itself is outside it."""
    p = tmp_path / "proj"
    p.mkdir()
    (p / "nspec.toml").write_text("")
    return p


def diags_of(path: Path, root=None) -> list[Diagnostic]:
    _, diags, _ = check_files([str(path)], **({"root": root} if root else {}))
    return [d for d in diags if d.is_error]


def spec_with_transform(proj: Path, name: str) -> Path:
    s = proj / "s.yaml"
    s.write_text(SPEC.replace("TRANSFORM", name))
    return s


def spec_with_weights(proj: Path, name: str) -> Path:
    s = proj / "s.yaml"
    s.write_text(STACK.replace("WEIGHTS", name))
    return s


def one(diags: list[Diagnostic], code: str, line: int) -> Diagnostic:
    assert [(d.code, d.loc and d.loc.line) for d in diags] == [(code, line)], diags
    return diags[0]


# --------------------------------------------------------------------------- the project root


def test_project_root_is_the_nearest_marked_folder(proj):
    from nspec import files

    (proj / "a" / "b").mkdir(parents=True)
    assert files.project_root(proj / "a" / "b") == proj.resolve()


def test_a_file_outside_the_root_is_ns125_at_the_spec_line(proj):
    np.save(proj.parent / "w.npy", np.ones((1, 1)))
    one(diags_of(spec_with_transform(proj, "../w.npy")), "NS125", TRANSFORM_LINE)
    one(diags_of(spec_with_transform(proj, str(proj.parent / "w.npy"))), "NS125", TRANSFORM_LINE)


def test_a_symlink_out_of_the_root_is_ns125(proj):
    np.save(proj.parent / "w.npy", np.ones((1, 1)))
    (proj / "w.npy").symlink_to(proj.parent / "w.npy")
    one(diags_of(spec_with_transform(proj, "w.npy")), "NS125", TRANSFORM_LINE)


def test_root_widens_the_project_in_the_api_and_the_cli(proj):
    np.save(proj.parent / "w.npy", np.ones((1, 1)))
    s = spec_with_transform(proj, "../w.npy")
    with pytest.raises(NSpecError) as e:
        nspec.load(s)
    assert e.value.codes == ["NS125"]
    assert nspec.load(s, root=proj.parent).spec.name == "reads"
    from nspec.cli import main

    assert main(["validate", str(s)]) == 1
    assert main(["validate", str(s), "--root", str(proj.parent)]) == 0


# --------------------------------------------------------------------------- regular files only


def test_a_fifo_or_device_as_the_spec_is_ns126_without_blocking(proj):
    fifo = proj / "fifo.yaml"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero"), proj):
        with pytest.raises(NSpecError) as e:
            nspec.load(path)
        assert e.value.codes == ["NS126"]


def test_a_fifo_as_an_array_file_is_ns126_without_blocking(proj):
    os.mkfifo(proj / "w.npz")
    one(diags_of(spec_with_weights(proj, "w.npz")), "NS126", WEIGHTS_LINE)
    one(diags_of(spec_with_transform(proj, "w.npz")), "NS126", TRANSFORM_LINE)


def test_the_caret_line_never_reads_a_device_or_fifo(proj):
    os.mkfifo(proj / "fifo")
    for f in ("/dev/zero", str(proj / "fifo")):
        text = render_text([Diagnostic("NS102", "x", SourceLoc(f, 1, 1))])
        assert text.count("\n") == 0  # no source line was shown


def test_the_caret_line_reads_only_a_bounded_file(proj, monkeypatch):
    import nspec.diagnostics as dg

    small = proj / "small.yaml"
    small.write_text("a: 1\n" * 10)
    assert "| a: 1" in render_text([Diagnostic("NS102", "x", SourceLoc(str(small), 3, 1))])
    monkeypatch.setattr(dg, "MAX_SOURCE_BYTES", 100)
    big = proj / "big.yaml"
    big.write_text("a: 1\n" * 1000)
    assert "|" not in render_text([Diagnostic("NS102", "x", SourceLoc(str(big), 3, 1))])


# --------------------------------------------------------------------------- .npy / .npz headers


def npy_header(shape, dtype="<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def test_a_npy_header_claiming_1e12_rows_is_ns105_not_memoryerror(proj):
    (proj / "w.npy").write_bytes(npy_header((10**12, 1)) + b"\0" * 64)
    one(diags_of(spec_with_transform(proj, "w.npy")), "NS105", TRANSFORM_LINE)


def test_a_npy_header_larger_than_its_data_is_truncated(proj):
    (proj / "w.npy").write_bytes(npy_header((100, 1)) + b"\0" * 64)
    one(diags_of(spec_with_transform(proj, "w.npy")), "NS210", TRANSFORM_LINE)


def test_a_zip_bomb_is_refused_from_its_declared_sizes(proj, monkeypatch):
    from nspec import files

    monkeypatch.setattr(files, "MAX_ARRAY_BYTES", 10**6)  # read at call time: a 4 MB bomb in the test
    with zipfile.ZipFile(proj / "w.npz", "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("layer0.kernel.npy", npy_header((2_000_000, 1)) + bytes(16_000_000))
    one(diags_of(spec_with_weights(proj, "w.npz")), "NS105", WEIGHTS_LINE)


def test_a_truncated_zip_is_ns210(proj):
    np.savez(proj / "w.npz", **{"layer0.kernel": np.ones((2, 2)), "layer0.bias": np.zeros(2)})
    data = (proj / "w.npz").read_bytes()
    (proj / "w.npz").write_bytes(data[: len(data) // 2])
    one(diags_of(spec_with_weights(proj, "w.npz")), "NS210", WEIGHTS_LINE)


def test_a_npy_where_a_npz_is_expected_and_a_key_on_a_npy(proj):
    np.save(proj / "w.npy", np.ones((2, 2)))
    one(diags_of(spec_with_weights(proj, "w.npy")), "NS210", WEIGHTS_LINE)
    s = proj / "k.yaml"
    s.write_text(SPEC.replace("TRANSFORM", "w.npy, key: k"))
    one(diags_of(s), "NS210", TRANSFORM_LINE)


def test_object_and_string_arrays_are_refused_unread(proj):
    (proj / "w.npy").write_bytes(npy_header((1, 1), "|O") + b"\0" * 64)
    one(diags_of(spec_with_transform(proj, "w.npy")), "NS210", TRANSFORM_LINE)
    np.save(proj / "w.npy", np.array([["a"]]))
    one(diags_of(spec_with_transform(proj, "w.npy")), "NS210", TRANSFORM_LINE)


def test_a_file_that_is_no_array_at_all_is_not_quoted(proj):
    (proj / "w.npz").write_text(SECRET + "\n")
    d = one(diags_of(spec_with_weights(proj, "w.npz")), "NS210", WEIGHTS_LINE)
    assert "hunter2" not in render_text([d])


# --------------------------------------------------------------------------- finite arrays


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_values_in_array_files_name_the_index(proj, bad):
    w = np.ones((1, 1))
    w[0, 0] = bad
    np.save(proj / "w.npy", w)
    d = one(diags_of(spec_with_transform(proj, "w.npy")), "NS210", TRANSFORM_LINE)
    assert "[0, 0]" in d.message
    k = np.ones((2, 2))
    k[1, 0] = bad
    np.savez(proj / "w.npz", **{"layer0.kernel": k, "layer0.bias": np.zeros(2)})
    d = one(diags_of(spec_with_weights(proj, "w.npz")), "NS210", WEIGHTS_LINE)
    assert "layer0.kernel" in d.message and "[1, 0]" in d.message


def test_training_data_is_read_through_the_same_checks(proj):
    from nspec.targets.torch.train import _data

    x = np.ones((10, 2))
    x[3, 1] = np.nan
    np.savez(proj / "d.npz", x=x, y=np.ones((10, 2)))
    with pytest.raises(NSpecError) as e:
        _data(str(proj / "d.npz"), 2, 2, 0.2, 0)
    assert e.value.codes == ["NS303"] and "[3, 1]" in e.value.diagnostics[0].message


# --------------------------------------------------------------------------- quiet: profiles, experiments, MJCF


def loihi_spec(proj: Path, profile: str) -> Path:
    s = proj / "s.yaml"
    s.write_text(SPEC.replace("transform: {file: TRANSFORM}", "transform: 1.0")
                 + f"targets:\n  loihi: {{profile: {profile}}}\n")
    return s


def test_a_profile_that_is_not_a_profile_is_named_not_quoted(proj):
    (proj / ".env").write_text(f"# x\n{SECRET}\n: [\n")
    with pytest.raises(NSpecError) as e:
        nspec.compile(loihi_spec(proj, "./.env"), "loihi")
    d = e.value.diagnostics[0]
    assert e.value.codes == ["NS403"] and d.loc.line == 10 and d.loc.file.endswith("s.yaml")
    assert "hunter2" not in str(e.value)


def test_a_profile_outside_the_root_is_ns125(proj):
    with pytest.raises(NSpecError) as e:
        nspec.compile(loihi_spec(proj, "/etc/passwd"), "loihi")
    assert e.value.codes == ["NS125"] and e.value.diagnostics[0].loc.line == 10
    assert "root:" not in str(e.value)


def experiment(proj: Path, spec: str) -> Path:
    x = proj / "x.yaml"
    x.write_text(f"nspec_experiment: 1\nname: x\nspec: {spec}\nduration: 0.05\n"
                 "metrics:\n  m: {timing: build_s}\n")
    return x


def test_an_experiments_spec_that_is_no_spec_is_named_not_quoted(proj):
    from nspec import experiments

    (proj / ".env").write_text(f"{SECRET}\n")
    (proj / "env.yaml").write_text("SECRET: hunter2hunter2\n")
    for name in (".env", "env.yaml"):
        with pytest.raises(NSpecError) as e:
            experiments.load(experiment(proj, name))
        assert e.value.codes == ["NS127"] and e.value.diagnostics[0].loc.line == 3
        assert "hunter2" not in str(e.value)
    with pytest.raises(NSpecError) as e:
        experiments.load(experiment(proj, "/etc/hostname"))
    assert e.value.codes == ["NS125"]


ROBOT = """\
nspec: 1
name: r
robot:
  mjcf: MJCF
  actuators:
    m: {actuator: m}
inputs:
  u: {value: [0.5]}
connections:
  - {from: u, to: m}
"""
MJCF = """<mujoco>
  INCLUDE
  <worldbody><body><joint name="j"/><geom size="0.1"/></body></worldbody>
  <actuator><motor name="m" joint="j"/></actuator>
</mujoco>
"""


def robot_spec(proj: Path, include: str = "") -> Path:
    (proj / "m.xml").write_text(MJCF.replace("INCLUDE", include))
    s = proj / "s.yaml"
    s.write_text(ROBOT.replace("MJCF", "m.xml"))
    return s


def robot_diags(s: Path) -> list[Diagnostic]:
    from nspec import robots

    return [d for d in robots.check(nspec.load(s)) if d.is_error]


def test_an_mjcf_include_outside_the_root_or_a_fifo_is_refused(proj):
    pytest.importorskip("mujoco")
    assert robot_diags(robot_spec(proj)) == []
    (proj.parent / "out.xml").write_text("<mujoco/>")
    one(robot_diags(robot_spec(proj, '<include file="../out.xml"/>')), "NS125", 4)
    os.mkfifo(proj / "fifo.xml")
    one(robot_diags(robot_spec(proj, '<include file="fifo.xml"/>')), "NS126", 4)
    (proj / "m.xml").write_text(SECRET)  # not XML: named, not quoted
    d = one(robot_diags(proj / "s.yaml"), "NS500", 4)
    assert "hunter2" not in render_text([d])


def test_the_artifact_carries_mjcf_files_at_normalised_paths(proj):
    pytest.importorskip("mujoco")
    from nspec.robots.artifact import from_spec

    (proj / "parts").mkdir()
    (proj / "parts" / "p.xml").write_text("<mujoco><worldbody><geom size='0.2'/></worldbody></mujoco>")
    ls = nspec.load(robot_spec(proj, '<include file="./parts//p.xml"/>'))
    section = from_spec(ls)
    assert sorted(section.files) == ["robot/m.xml", "robot/parts/p.xml"]
    ls = nspec.load(robot_spec(proj, '<include file="../proj/parts/p.xml"/>'))  # resolves inside, but the
    with pytest.raises(NSpecError) as e:  # artifact's copy would lie outside robot/: refused
        from_spec(ls)
    assert e.value.codes == ["NS500"] and e.value.diagnostics[0].loc.line == 4
