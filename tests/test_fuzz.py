"""Fuzzing through the schema: generated specs validate to a spec or to located diagnostics, never a traceback.

The generators are in tests/fuzzing.py (valid specs from the schema, and one-field mutations of them);
bench/fuzz.py runs the same generators at 100,000 cases. Each case runs in a worker process under a
memory cap and a time limit, in a case folder beside a sentinel folder that must stay untouched.
Examples are derandomized, so every run checks the same cases.
"""

import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzzing as F  # noqa: E402


def fuzz_settings(n: int):
    return settings(max_examples=n, derandomize=True, database=None, deadline=None,
                    phases=[Phase.explicit, Phase.generate],  # a failure is reported as generated, not shrunk
                    suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    p = F.Pool(tmp_path_factory.mktemp("fuzz"), jobs=1, mem_bytes=1 << 30, limit_s=30, warm=False)
    yield p
    p.close()


def outcome(pool, case: F.Case, stage: str) -> F.Outcome:
    [(_, _, out, _, _)] = list(pool.map([(case, stage)], minimize_failures=False))
    return out


def explain(case: F.Case, out: F.Outcome) -> str:
    return f"{out.status}: {out.detail} at {out.where}\nmutation: {case.what}\n{case.text[:3000]}"


@fuzz_settings(100)
@given(F.valid_specs())
def test_yaml_text_is_the_dict(spec):
    assert yaml.safe_load(F.to_yaml(spec)) == spec


@fuzz_settings(200)
@given(F.valid_specs())
def test_valid_specs_validate(pool, spec):
    case = F.Case(F.to_yaml(spec), "valid", None, spec)
    out = outcome(pool, case, "validate")
    assert out.status == "ok", explain(case, out)


@fuzz_settings(300)
@given(F.mutated_cases())
def test_mutated_specs_give_a_spec_or_located_diagnostics(pool, case):
    out = outcome(pool, case, "validate")
    assert out.status in ("ok", "rejected"), explain(case, out)


@fuzz_settings(30)
@given(F.valid_specs())
def test_valid_specs_compile_and_run_finite(pool, spec):
    case = F.Case(F.to_yaml(spec), "valid", None, spec)
    out = outcome(pool, case, "compile")
    assert out.status == "ok", explain(case, out)


def test_the_sandbox_sees_writes_outside_the_case_folder(tmp_path, monkeypatch):
    for name in ("NSPEC_CACHE_DIR", "NSPEC_MAX_STEPS", "NSPEC_MAX_MEMORY"):  # a sandbox sets them: restored after
        monkeypatch.delenv(name, raising=False)
    box = F.Sandbox(tmp_path)
    assert box.escaped() == ""
    (tmp_path / "x.png").write_text("stray")
    assert "x.png" in box.escaped()
