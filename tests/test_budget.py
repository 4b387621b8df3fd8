"""Budgets before allocation: memory and step estimates (NS405, NS406), bounded expression widths (NS234),
capped diagnostics output, and sweeps that list a large grid at once (NS407)."""

import json
import time
import tracemalloc
from pathlib import Path
from types import SimpleNamespace

import pytest

import nspec
from nspec import budget
from nspec.cli import main
from nspec.diagnostics import MAX_LINE_WIDTH, MAX_PER_FILE, NSpecError, render_json, render_sarif, render_text

ROOT = Path(__file__).resolve().parents[1]
CHANNEL = ROOT / "specs" / "examples" / "channel.yaml"
ROVER = ROOT / "specs" / "rover" / "rover_nef.yaml"
GIB = 2**30


def codes_and_lines(err: NSpecError) -> list[tuple[str, int | None, str | None]]:
    return [(d.code, d.loc.line if d.loc else None, d.path) for d in err.diagnostics]


def refused(text: str, **kw) -> list[tuple]:
    with pytest.raises(NSpecError) as e:
        nspec.loads(text, **kw)
    return codes_and_lines(e.value)


ONE_ENSEMBLE = """nspec: 1
name: big
ensembles:
  a: {{n_neurons: {n}, dimensions: 1{extra}}}
nodes:
  out: {{dimensions: 1}}
connections:
  - {{from: a, to: out}}
"""


# --------------------------------------------------------------------------- memory estimates of a spec


def test_declared_sizes_inside_the_schema_bounds_are_refused_at_the_field():
    assert refused(ONE_ENSEMBLE.format(n="1e7", extra="")) == [("NS405", 4, "ensembles.a.n_neurons")]
    assert refused(ONE_ENSEMBLE.format(n=100, extra=", n_eval_points: 1e9")) == [
        ("NS405", 4, "ensembles.a.n_eval_points")]


def test_a_huge_layer_is_refused_at_its_units():
    text = """nspec: 1
name: big
inputs:
  x: {host: 4}
layers:
  net:
    input: x
    stack:
      - {type: dense, units: 1e9}
"""
    assert refused(text) == [("NS405", 9, "layers.net.stack[0].units")]


def test_a_huge_camera_is_refused_at_its_size():
    text = """nspec: 1
name: cam
robot:
  mjcf: none.xml
  sensors:
    cams: {cameras: [a, b], size: [100000, 100000]}
nodes:
  n: {dimensions: 3}
connections:
  - {from: "cams[0:3]", to: n}
"""
    assert refused(text) == [("NS405", 6, "robot.sensors.cams.size")]


def test_full_weights_are_refused_at_solver_weights():
    text = """nspec: 1
name: w
ensembles:
  a: {n_neurons: 30000, dimensions: 1, n_eval_points: 10}
  b: {n_neurons: 30000, dimensions: 1}
connections:
  - {from: a, to: b, solver: {weights: true}}
"""
    assert refused(text, budget=budget.Budget(memory=20 * GIB)) == [("NS405", 7, "connections[0].solver.weights")]


def test_torch_copies_count_when_compiling_for_torch():
    text = ONE_ENSEMBLE.format(n=1000, extra="") + "targets:\n  torch: {batch: 1e9}\n"
    ls = nspec.loads(text)  # validate does not know the target
    with pytest.raises(NSpecError) as e:
        nspec.compile(ls, "torch")
    assert codes_and_lines(e.value) == [("NS405", 10, "targets.torch.batch")]


def test_refusing_allocates_nothing_and_is_quick():
    tracemalloc.start()
    start = time.perf_counter()
    refused(ONE_ENSEMBLE.format(n="1e7", extra=", n_eval_points: 1e9"))
    took = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 20 * 2**20 and took < 2


def test_estimates_are_near_the_measured_peak_and_far_from_the_default():
    # measured peak RSS of `nspec compile --no-cache`: channel 122 MiB, rover_nef 578 MiB (see bench/README.md)
    channel = budget.estimate_spec(nspec.load(CHANNEL)).total
    rover = budget.estimate_spec(nspec.load(ROVER)).total
    assert 61 * 2**20 < channel < 244 * 2**20
    assert 289 * 2**20 < rover < 1156 * 2**20


def test_max_memory_in_the_python_api_and_the_environment(monkeypatch):
    with pytest.raises(NSpecError) as e:
        nspec.compile(str(CHANNEL), max_memory="64M")
    assert e.value.codes == ["NS405"]
    monkeypatch.setenv("NSPEC_MAX_MEMORY", "64M")
    with pytest.raises(NSpecError) as e:
        nspec.load(CHANNEL)
    assert e.value.codes == ["NS405"]
    assert nspec.load(CHANNEL, budget=budget.Budget(memory=GIB)).spec.name == "channel"
    monkeypatch.setenv("NSPEC_MAX_MEMORY", "lots")
    with pytest.raises(NSpecError) as e:
        nspec.load(CHANNEL)
    assert e.value.codes == ["NS117"]


def test_parse_size():
    assert budget.parse_size("512M") == 512 * 2**20
    assert budget.parse_size("1.5G") == int(1.5 * GIB)
    assert budget.parse_size("1e7") == 10_000_000
    for bad in ("", "-1G", "1x", "nan", "inf", "0"):
        with pytest.raises(ValueError):
            budget.parse_size(bad)


def test_the_default_is_half_the_physical_memory(monkeypatch):
    monkeypatch.delenv("NSPEC_MAX_MEMORY", raising=False)
    assert budget.Budget.default().memory == budget.physical_memory() // 2


def test_the_default_respects_a_smaller_address_space_limit():
    """In a container or under ulimit -v the machine's RAM is not what the process may use."""
    import subprocess
    import sys

    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30)); "
            "from nspec.budget import physical_memory; print(physical_memory())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout) <= 6 << 30


def test_cli_max_memory(capsys):
    assert main(["validate", str(CHANNEL), "--max-memory", "64M", "--format", "json"]) == 1
    (d,) = json.loads(capsys.readouterr().out)["diagnostics"]
    assert d["code"] == "NS405" and d["path"].startswith("ensembles.")
    assert main(["validate", str(CHANNEL), "--max-memory", "4G"]) == 0
    with pytest.raises(SystemExit) as e:
        main(["validate", str(CHANNEL), "--max-memory", "plenty"])
    assert e.value.code == 2


# --------------------------------------------------------------------------- steps and probe buffers of a run

TINY = """nspec: 1
name: tiny
dt: {dt}
inputs:
  x: {{value: 1}}
nodes:
  n: {{dimensions: 1}}
connections:
  - {{from: x, to: n}}
probes:
  p: {{of: n}}
"""


@pytest.mark.parametrize("dt", ["1e-12", "1e-8", "1e300"])  # 1e300: not one step in the run (it ran 0 steps)
def test_a_dt_that_gives_no_sane_step_count_is_refused_before_the_run(tmp_path, capsys, dt):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(TINY.format(dt=dt))
    assert main(["run", str(spec), "-o", str(tmp_path / "out"), "--no-plots", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert f"{spec}:3:5: NS406" in err and "[dt]" in err
    assert not (tmp_path / "out").exists()


def test_probe_buffers_over_the_budget_are_refused_at_the_probe(tmp_path, capsys):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(TINY.format(dt="1e-12"))
    assert main(["run", str(spec), "-o", str(tmp_path / "out"), "--quiet", "--max-steps", "1e13"]) == 1
    err = capsys.readouterr().err
    assert f"{spec}:11:3: NS405" in err and "[probes.p]" in err


def _fake_art(dt: float, substeps: int | None, probes=()):
    robot = None if substeps is None else SimpleNamespace(robot=SimpleNamespace(substeps=substeps))
    graph = SimpleNamespace(dt=dt, of_type=lambda cls: list(probes))
    return SimpleNamespace(graph=graph, robot=robot)


def test_robot_substeps_count_as_steps():
    b = budget.Budget(memory=GIB)
    diags = budget.check_run(_fake_art(0.001, 10**9), 1.0, b)
    assert [(d.code, d.path) for d in diags] == [("NS406", "robot.substeps")]
    assert budget.check_run(_fake_art(0.001, 2), 60.0, b) == []
    assert [d.code for d in budget.check_run(_fake_art(0.001, None), float("inf"), b)] == ["NS406"]
    assert budget.check_run(_fake_art(0.001, None), float("nan"), b) == []


# --------------------------------------------------------------------------- expressions


def test_a_wide_node_function_is_refused_before_it_is_evaluated():
    text = "nspec: 1\nname: wide\nnodes:\n  a: {dimensions: 100000, function: \"[" + ",".join(["x"] * 600) + "]\"}\n"
    tracemalloc.start()
    codes = refused(text)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert codes == [("NS234", 4, "nodes.a.function")]
    assert peak < 50 * 2**20


def test_many_operations_on_a_wide_input_are_refused():
    text = "nspec: 1\nname: wide\nnodes:\n  a: {dimensions: 100000, function: \"sum(" + "*".join(["x"] * 40) + ")\"}\n"
    assert refused(text) == [("NS234", 4, "nodes.a.function")]


def test_expression_cost_counts_every_intermediate():
    f = nspec.expr.parse("[x, x[0:3], sum(x), x[0, 0, 1] * 2, t]", {"x", "t"})
    assert f.cost({"x": 10, "t": 1}) == (18, 70)
    assert f.output_size({"x": 10, "t": 1}) == 18


# --------------------------------------------------------------------------- diagnostics output


def test_diagnostics_are_capped_per_file_and_lines_are_cut():
    text = "nspec: 1\nname: many\ninputs:\n  u: {value: [" + ", ".join(["q"] * 10000) + "]}\n"
    with pytest.raises(NSpecError) as e:
        nspec.loads(text, path="many.yaml")
    diags = e.value.diagnostics
    assert len(diags) > MAX_PER_FILE and {d.loc.line for d in diags} == {4}
    out = render_text(diags, {"many.yaml": text})
    lines = out.splitlines()
    assert f"{len(diags) - MAX_PER_FILE} more diagnostic(s) not shown in many.yaml" == lines[-1]
    assert max(len(line) for line in lines) < MAX_LINE_WIDTH + 40
    assert len(out) < 200 * MAX_PER_FILE * 4
    doc = json.loads(render_json(diags, ["many.yaml"]))
    assert len(doc["diagnostics"]) == MAX_PER_FILE and doc["not_shown"] == {"many.yaml": len(diags) - MAX_PER_FILE}
    sarif = json.loads(render_sarif(diags, "0"))["runs"][0]
    assert len(sarif["results"]) == MAX_PER_FILE and sarif["properties"]["notShown"] == len(diags) - MAX_PER_FILE


def test_the_caret_stays_under_its_column_in_a_cut_line():
    from nspec.diagnostics import clip_line

    src = "".join(chr(ord("a") + i % 26) for i in range(5000))
    for col in (1, 150, 2500, 5000):
        line, at, _ = clip_line(src, col)
        assert line[at - 1] == src[col - 1] and len(line) <= MAX_LINE_WIDTH + 6


# --------------------------------------------------------------------------- sweeps


def test_a_large_grid_is_listed_at_once(tmp_path, capsys, monkeypatch):
    from nspec.experiments import experiment

    monkeypatch.setattr(experiment, "MAX_CHECKED", 20, raising=False)
    (tmp_path / "spec.yaml").write_text(CHANNEL.read_text())
    values = ", ".join(str(10 + i) for i in range(3000))
    exp = tmp_path / "exp.yaml"
    exp.write_text(f"nspec_experiment: 1\nname: big\nspec: spec.yaml\nduration: 0.1\ntargets: [cpu]\n"
                   f"grid:\n  ensembles.a.n_neurons: [{values}]\nmetrics:\n  build_s: {{timing: build_s}}\n")
    start = time.perf_counter()
    assert main(["sweep", str(exp), "--dry-run", "-o", str(tmp_path / "out")]) == 0
    assert time.perf_counter() - start < 10
    captured = capsys.readouterr()
    assert "NS407" in captured.err
    lines = captured.out.splitlines()
    assert len(lines) < 60 and "2950 more trial(s)" in captured.out and "3000 pending" in lines[-1]


@pytest.mark.mujoco
def test_a_dataset_over_the_budget_is_refused_before_recording(tmp_path):
    pytest.importorskip("mujoco")
    spec = str(ROOT / "specs" / "rover" / "rover_ideal.yaml")
    for extra in (["--frames", "1000000000"], ["--frames", "100000", "--max-memory", "1G"]):
        with pytest.raises(SystemExit) as e:
            main(["dataset", spec, "-o", str(tmp_path / "d.npz"), *extra])
        assert e.value.code == 2
    assert not (tmp_path / "d.npz").exists()


def test_a_budget_below_the_interpreter_is_reported_at_the_file():
    assert refused(TINY.format(dt=0.001), budget=budget.Budget(memory=2**20)) == [("NS405", 1, None)]


def test_the_recording_of_a_long_closed_loop_counts_without_probes():
    b = budget.Budget(memory=GIB, steps=10**12)
    diags = budget.check_run(_fake_art(0.001, 1), 1e7, b)
    assert [(d.code, d.path) for d in diags] == [("NS405", "dt")]
    diags = budget.check_run(_fake_art(0.001, 1), 1e4, b, video_bytes_per_s=240 * 320 * 3 * 30.0)
    assert [(d.code, d.path) for d in diags] == [("NS405", "robot")]
