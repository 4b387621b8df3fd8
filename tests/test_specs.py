"""Every example spec is valid; every invalid spec gives the code and line it declares."""

import re
from pathlib import Path

import pytest

import nspec
from nspec.diagnostics import NSpecError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "specs" / "examples").glob("*.yaml"))
INVALID = sorted((ROOT / "specs" / "invalid").glob("*.yaml"))
EXPECT = re.compile(rb"^# expect: (NS\d{3}) line (\d+)")


def test_there_are_enough_cases():
    assert len(EXAMPLES) >= 6
    assert len(INVALID) >= 40


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_is_valid(path):
    loaded = nspec.load(path)
    assert loaded.spec.name
    assert not [d for d in loaded.warnings if d.is_error]


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_invalid_spec_reports_code_and_line(path):
    m = EXPECT.match(path.read_bytes())
    assert m, f"{path.name} must start with '# expect: NSxxx line N'"
    code, line = m.group(1).decode(), int(m.group(2))
    with pytest.raises(NSpecError) as info:
        nspec.load(path)
    found = [(d.code, d.loc.line if d.loc else None) for d in info.value.diagnostics]
    assert (code, line) in found, f"expected {code} at line {line}, got {found}"
    for d in info.value.diagnostics:
        assert d.loc is not None and d.loc.file == str(path)
