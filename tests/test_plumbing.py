"""Plumbing: named seed streams, one projection, typed target options, --pipeline, and the layering."""

import ast
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec import seeds, targets
from nspec.cli import main
from nspec.diagnostics import NSpecError
from nspec.passes import PASSES, Context, check_pipeline
from nspec.schema import models as m
from nspec.schema.options import options_class, resolve

ROOT = Path(__file__).resolve().parents[1]
NSPEC = ROOT / "nspec"
EXAMPLES = ROOT / "specs" / "examples"


def codes(excinfo) -> list[str]:
    return [d.code for d in excinfo.value.diagnostics]


# --------------------------------------------------------------------------- seeds


@pytest.mark.parametrize("seed", [0, 7, 2 ** 63 - 1])
def test_streams_are_the_spawned_children(seed):
    """A stream (i,) is SeedSequence(seed).spawn(n)[i] for every n > i: the numbers of before the names."""
    for n, i in [(4, 0), (4, 3), (5, 4), (6, 5)]:
        old = np.random.default_rng(np.random.SeedSequence(seed).spawn(n)[i]).uniform(size=8)
        np.testing.assert_array_equal(seeds.rng(seed, i).uniform(size=8), old)
    old = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1, 3))).uniform(size=4)
    np.testing.assert_array_equal(seeds.rng(seed, seeds.RESET_LAYERS, 3).uniform(size=4), old)


def test_ensemble_streams_are_distinct_and_fixed():
    keys = [seeds.MAX_RATES, seeds.INTERCEPTS, seeds.ENCODERS, seeds.EVAL_POINTS, seeds.INITIAL_VOLTAGES,
            seeds.CHIP_SAMPLE_POINTS]
    assert keys == list(range(6))  # never renumbered: every seeded result depends on them
    assert (seeds.RESET_ENSEMBLES, seeds.RESET_LAYERS) == (0, 1)


def test_no_stream_is_derived_outside_seeds():
    for path in NSPEC.rglob("*.py"):
        if path.name != "seeds.py":
            text = path.read_text()
            assert ".spawn(" not in text and "SeedSequence(" not in text, path.relative_to(ROOT)


def test_rounding_state_matches_its_seed_sequence():
    ss = np.random.SeedSequence([12345 & 0xFFFFFFFF, 2, 0x10141])
    assert seeds.rounding_state(12345, 2)[0] == ss.generate_state(1, np.uint64)[0]


# --------------------------------------------------------------------------- projection


def test_one_projection_for_numpy_and_torch():
    torch = pytest.importorskip("torch")
    from nspec.nef.projection import project, to_sphere

    rng = np.random.default_rng(3)
    x, means, scales = rng.uniform(-3, 3, (50, 4)), rng.uniform(-1, 1, 4), rng.uniform(0.5, 2, 4)
    y = to_sphere(x, means, scales)
    T = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    np.testing.assert_array_equal(project(T(x), T(means), T(scales), xp=torch).numpy(), y)
    np.testing.assert_array_equal(to_sphere(x[0], means, scales), y[0])


def test_torch_engine_has_no_projection_of_its_own():
    text = (NSPEC / "targets" / "torch" / "engine.py").read_text()
    assert "def to_sphere" not in text and "torch.cos" not in text


# --------------------------------------------------------------------------- typed options


@pytest.mark.parametrize("target", ["cpu", "torch", "loihi"])
def test_options_are_the_schema_fields_frozen(target):
    model = m.Targets.model_fields[target].annotation
    opts = resolve(target)
    assert [f.name for f in dataclasses.fields(opts)] == list(model.model_fields)
    assert opts == options_class(target)(**model().model_dump())
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(opts, dataclasses.fields(opts)[0].name, None)


def test_unknown_and_bad_options():
    with pytest.raises(NSpecError) as e:
        resolve("torch", None, {"bach": 2})
    assert codes(e) == ["NS430"] and "batch" in e.value.diagnostics[0].notes[0]
    with pytest.raises(NSpecError) as e:
        resolve("torch", None, {"batch": 0})
    assert codes(e) == ["NS431"]
    with pytest.raises(NSpecError) as e:
        resolve("cpu", None, {"dtype": "float16"})
    assert codes(e) == ["NS431"]
    assert resolve("loihi", m.LoihiOptions(allocator="optimal"), {"emulator_seed": 4}).allocator == "optimal"


def test_compile_and_simulator_refuse_unknown_options():
    with pytest.raises(NSpecError) as e:
        nspec.compile(EXAMPLES / "pes.yaml", "cpu", options={"dtpye": "float32"})
    assert codes(e) == ["NS430"]
    art = nspec.compile(EXAMPLES / "pes.yaml", "cpu", options={"dtype": "float32"})
    assert art.options == {"dtype": "float32"}
    with pytest.raises(NSpecError) as e:
        art.simulator(batch=2)
    assert codes(e) == ["NS430"]


def test_context_options_are_typed():
    ctx = Context(target="loihi", options={"allocator": "optimal"})
    assert ctx.options.allocator == "optimal" and ctx.options.profile == "loihi1"
    assert Context().options == resolve("cpu")


def test_every_option_read_is_declared():
    declared = {f for t in m.Targets.model_fields for f in dataclasses.fields(options_class(t))}
    names = {f.name for f in declared}
    read = set()
    for path in NSPEC.rglob("*.py"):
        text = path.read_text()
        read |= set(re.findall(r"options\.get\(\"(\w+)\"", text))
        read |= set(re.findall(r"(?:ctx\.options|self\.opts)\.(\w+)", text))
    assert read and read <= names, read - names


# --------------------------------------------------------------------------- --pipeline

CPU = targets.get("cpu").pipeline({})


@pytest.mark.parametrize("names, code", [
    (["seed", "prnue", "nef_build"], "NS432"),
    (["seed", "loihi_split", "nef_build"], "NS433"),
    (["seed", "nef_build", "prune"], "NS433"),
    (["seed", "seed", "nef_build"], "NS433"),
    (["seed", "fold_linear"], "NS434"),
    (["nef_build"], "NS434"),
])
def test_bad_pipelines(names, code):
    with pytest.raises(NSpecError) as e:
        check_pipeline(names, "cpu", CPU)
    assert codes(e) == [code]


def test_unknown_pass_from_python():
    with pytest.raises(NSpecError) as e:
        nspec.passes.get("fold_lienar")
    assert codes(e) == ["NS432"]


def test_optional_passes_may_be_left_out():
    assert check_pipeline(["seed", "nef_build"], "cpu", CPU) == ["seed", "capabilities", "nef_build"]
    assert set(PASSES) >= set(CPU)


def test_custom_pipeline_compiles_and_runs(tmp_path):
    log = nspec.passes.PassLog()
    art = nspec.compile(EXAMPLES / "pes.yaml", "cpu", pipeline=["seed", "fold_linear", "nef_build"], log=log)
    assert [n for n, _ in log.timings] == ["seed", "fold_linear", "capabilities", "nef_build"]
    data = art.simulator().run(0.05)
    assert np.isfinite(data["t"]).all()


def test_cli_pipeline_and_option(tmp_path, capsys):
    spec = str(EXAMPLES / "pes.yaml")
    assert main(["compile", spec, "-o", str(tmp_path / "a"), "--pipeline", "seed,nef_build",
                 "--option", "dtype=float32"]) == 0
    assert main(["compile", spec, "-o", str(tmp_path / "b"), "--pipeline", "seed,prnue,nef_build"]) == 1
    assert "NS432" in capsys.readouterr().err
    assert main(["compile", spec, "-o", str(tmp_path / "c"), "--option", "batch=2"]) == 1
    assert "NS430" in capsys.readouterr().err


# --------------------------------------------------------------------------- layering


def _imports(path: Path) -> set[str]:
    """Absolute names of the nspec modules (and of argparse) that ``path`` imports, anywhere in it."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}
    return out


def _modules(folder: str):
    return sorted((NSPEC / folder).rglob("*.py")) if (NSPEC / folder).is_dir() else [NSPEC / folder]


def _hits(paths, forbidden: tuple[str, ...]) -> list[str]:
    return [f"{p.relative_to(ROOT)} imports {name}" for p in paths for name in sorted(_imports(p))
            if any(name == f or name.startswith(f + ".") for f in forbidden)]


CLI = ("nspec.cli", "nspec.commands")


@pytest.mark.parametrize("folder, forbidden", [
    ("robots", CLI + ("nspec.experiments",)),
    ("experiments", CLI),
    ("targets", CLI + ("nspec.experiments", "nspec.robots", "argparse")),
    ("passes", CLI + ("nspec.experiments", "nspec.robots", "nspec.targets", "argparse")),
    ("ir", CLI + ("nspec.schema", "nspec.passes", "nspec.targets", "pydantic")),
    ("schema", CLI + ("nspec.targets", "nspec.passes", "nspec.experiments", "nspec.robots")),
    ("diagnostics.py", ("nspec",)),
])
def test_layering(folder, forbidden):
    assert not _hits(_modules(folder), forbidden)


def test_nothing_below_the_cli_imports_it():
    below = [p for p in NSPEC.rglob("*.py") if p.name != "cli.py" and "commands" not in p.parts]
    assert not _hits(below, CLI)


def test_only_the_cli_layer_parses_arguments():
    users = {p.relative_to(NSPEC).as_posix() for p in NSPEC.rglob("*.py") if "argparse" in _imports(p)}
    assert users and all(u == "cli.py" or u.startswith("commands/") for u in users), users


def test_torch_training_loads_no_spec():
    assert not _hits([NSPEC / "targets" / "torch" / "train.py"], ("nspec.schema.loader", "nspec.schema.check"))
