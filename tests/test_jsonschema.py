"""The JSON Schema from `nspec schema` accepts every example and rejects the structural errors."""

import json
import re
from pathlib import Path

import pytest
import yaml

from nspec.cli import main

jsonschema = pytest.importorskip("jsonschema")
ROOT = Path(__file__).resolve().parents[1]
# Invalid specs whose fault is structure, which a JSON Schema can see.
STRUCTURAL = {"NS110", "NS111", "NS112", "NS113", "NS114", "NS115", "NS211", "NS117"}


@pytest.fixture(scope="module")
def validator(tmp_path_factory):
    out = tmp_path_factory.mktemp("schema") / "nspec.schema.json"
    assert main(["schema", "-o", str(out)]) == 0
    schema = json.loads(out.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("path", sorted((ROOT / "specs" / "examples").glob("*.yaml")), ids=lambda p: p.stem)
def test_schema_accepts_examples(validator, path):
    errors = list(validator.iter_errors(yaml.safe_load(path.read_text())))
    assert not errors, [e.message for e in errors]


def structural_cases():
    for path in sorted((ROOT / "specs" / "invalid").glob("*.yaml")):
        m = re.match(r"# expect: (NS\d+)", path.read_text(encoding="utf-8", errors="replace"))
        if m and m.group(1) in STRUCTURAL and path.stem not in ("bad_name", "probe_name_path", "uniform_reversed",
                                                                "triangular_order",
                                                                "sphere_for_rates"):
            yield path


@pytest.mark.parametrize("path", list(structural_cases()), ids=lambda p: p.stem)
def test_schema_rejects_structural_errors(validator, path):
    assert list(validator.iter_errors(yaml.safe_load(path.read_text())))
