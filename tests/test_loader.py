"""Tests for nspec.schema.loader: plain data, source positions, errors and limits."""

from __future__ import annotations

import os
import time

import pytest
import yaml

from nspec.diagnostics import NSpecError, SourceLoc
from nspec.schema import loader
from nspec.schema.loader import Limits, Loaded, Pos, load_file, load_text


@pytest.fixture(autouse=True, params=["libyaml", "python"])
def parser(request, monkeypatch):
    """Run every test with libyaml's parser (when built) and with PyYAML's pure-Python one."""
    if request.param == "libyaml":
        if not yaml.__with_libyaml__:
            pytest.skip("PyYAML built without libyaml")
    else:
        monkeypatch.setattr(loader, "_LOADER", yaml.SafeLoader)
        monkeypatch.setattr(loader, "_LIBYAML", False)
    return request.param


def error(text, limits=Limits(), **kw) -> NSpecError:
    with pytest.raises(NSpecError) as info:
        load_text(text, limits=limits, **kw)
    return info.value


def lc(loc: SourceLoc) -> tuple[int, int]:
    return loc.line, loc.col


BILLION_LAUGHS = "\n".join(
    ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    + [f"{c}: &{c} [{', '.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
) + "\n"


# --------------------------------------------------------------------------- data


def test_plain_data_matches_safe_load():
    text = """
name: arm
ints: [1, -2, 0x10, 0o17, 1_000, +3]
floats: [1e-4, 2.5, .inf, -.inf, 6.0e+3]
bools: [yes, no, true, False, on, off]
nulls: [~, null, ]
strs: ['1', "2", abc, "2001-01-01"]
block: |
  line one
  line two
"""
    loaded = load_text(text)
    expected = yaml.safe_load(text)
    assert expected["floats"][0] == "1e-4"  # YAML 1.1 leaves this as text;
    expected["floats"][0] = 1e-4  # nspec reads YAML 1.2 floats
    assert loaded.data == expected
    assert type(loaded.data["ints"][0]) is int and type(loaded.data["floats"][1]) is float
    assert isinstance(loaded, Loaded) and loaded.file == "<string>"
    assert load_text("a: '='\n").data == {"a": "="}  # a plain = is a YAML value key: NS109 (test_finite)


def test_keys_are_source_strings():
    data = load_text("1: a\nyes: b\n~: c\n'q': d\n0x10: e\n").data
    assert data == {"1": "a", "yes": "b", "~": "c", "q": "d", "0x10": "e"}


def test_explicit_standard_tags():
    data = load_text("a: !!str 12\nb: !!int '7'\nc: !!float 1\nd: !!bool 'yes'\ne: !!null x\n"
                     "f: !!seq [1]\ng: !!map {x: 1}\n").data
    assert data == {"a": "12", "b": 7, "c": 1.0, "d": True, "e": None, "f": [1], "g": {"x": 1}}
    assert type(data["c"]) is float


def test_bom_dropped_and_bytes_decoded():
    loaded = load_text("\ufeffa: 1\n".encode("utf-8"))
    assert loaded.data == {"a": 1}
    assert not loaded.text.startswith("\ufeff")
    assert lc(loaded.loc(("a",), key=True)) == (1, 1)


# --------------------------------------------------------------------------- positions


BLOCK = """\
ensembles:
  steer:
    n_neurons: 100
    label: "wheel"
connections:
  - from: steer
    to: 'motor'
  - from: a
"""


def test_block_positions():
    ld = load_text(BLOCK, file="spec.yaml")
    p = ld.positions
    assert p[()].key is None and lc(p[()].value) == (1, 1)
    assert lc(p[("ensembles",)].key) == (1, 1)
    assert lc(p[("ensembles", "steer")].key) == (2, 3)
    n = p[("ensembles", "steer", "n_neurons")]
    assert lc(n.key) == (3, 5) and lc(n.value) == (3, 16) and not n.quoted
    assert (n.value.end_line, n.value.end_col) == (3, 19)
    assert n.value.file == "spec.yaml"
    label = p[("ensembles", "steer", "label")]
    assert lc(label.value) == (4, 12) and label.quoted  # the opening quote
    assert (label.value.end_line, label.value.end_col) == (4, 19)
    item = p[("connections", 0)]
    assert item.key is None and lc(item.value) == (6, 5)
    assert lc(p[("connections", 0, "from")].key) == (6, 5)
    assert lc(p[("connections", 0, "from")].value) == (6, 11)
    assert p[("connections", 0, "to")].quoted
    assert lc(p[("connections", 1, "from")].value) == (8, 11)
    assert set(p) == {(), ("ensembles",), ("ensembles", "steer"), ("ensembles", "steer", "n_neurons"),
                      ("ensembles", "steer", "label"), ("connections",), ("connections", 0),
                      ("connections", 0, "from"), ("connections", 0, "to"), ("connections", 1),
                      ("connections", 1, "from")}


def test_flow_positions():
    ld = load_text("x: {a: 1, b: [1, 2]}\n")
    p = ld.positions
    assert lc(p[("x",)].value) == (1, 4) and (p[("x",)].value.end_col) == 21
    assert lc(p[("x", "a")].key) == (1, 5) and lc(p[("x", "a")].value) == (1, 8)
    assert lc(p[("x", "b")].key) == (1, 11) and lc(p[("x", "b")].value) == (1, 14)
    assert p[("x", "b", 0)].key is None and lc(p[("x", "b", 0)].value) == (1, 15)
    assert lc(p[("x", "b", 1)].value) == (1, 18)


def test_columns_count_characters_not_bytes():
    ld = load_text("é日本: 'ü'\nb: [\"€\", x]\n")
    assert lc(ld.positions[("é日本",)].value) == (1, 6)
    assert ld.positions[("é日本",)].value.end_col == 9
    assert lc(ld.positions[("b", 1)].value) == (2, 10)


def test_loc_falls_back_to_nearest_ancestor():
    ld = load_text(BLOCK)
    assert lc(ld.loc(("ensembles", "steer", "n_neurons"))) == (3, 16)
    assert lc(ld.loc(("ensembles", "steer", "n_neurons"), key=True)) == (3, 5)
    assert lc(ld.loc(("ensembles", "steer", "missing"))) == (2, 3)  # the key of steer
    assert lc(ld.loc(("connections", 0), key=True)) == (6, 5)  # no key: the value
    assert lc(ld.loc(("connections", 7, "from"))) == (5, 1)
    assert lc(ld.loc(("nothing",))) == (1, 1)


def test_same_data_as_safe_load_on_a_spec():
    text = """\
defaults: &lif {neuron: lif, tau_rc: 0.02, max_rates: [200, 400]}
ensembles:
  a: {n_neurons: 50, dimensions: 1, params: *lif}
  b:
    n_neurons: 0x20
    params: *lif
connections:
  - {from: a, to: b, synapse: 0.005, transform: [[1.5]]}
  - from: b
    to: a
    learning: {rule: pes, rate: 1.0e-4}
"""
    assert load_text(text).data == yaml.safe_load(text)


def test_path_like_and_list_paths(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("a:\n  - x\n", encoding="utf-8")
    ld = load_file(f)
    assert lc(ld.loc(["a", 0])) == (2, 5)


def test_aliases_expand_with_positions():
    ld = load_text("base: &b {tau: 0.1, k: [1, 2]}\nother: *b\n")
    assert ld.data["other"] == {"tau": 0.1, "k": [1, 2]}
    assert ld.data["other"] is not ld.data["base"]  # a copy, safe to mutate
    assert lc(ld.positions[("other",)].value) == (2, 8)  # the alias itself
    assert lc(ld.positions[("other",)].key) == (2, 1)
    assert lc(ld.positions[("other", "k", 1)].value) == (1, 28)  # inside the anchor
    assert ("other", "tau") in ld.positions
    assert load_text("a: &x 5\nb: [*x, *x]\n").data == {"a": 5, "b": [5, 5]}


# --------------------------------------------------------------------------- errors


def test_ns100_missing_and_directory(tmp_path):
    with pytest.raises(NSpecError) as info:
        load_file(tmp_path / "nope.yaml")
    assert info.value.codes == ["NS100"]
    with pytest.raises(NSpecError) as info:
        load_file(tmp_path)
    assert info.value.codes == ["NS126"]  # not a regular file (issue #13)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs file permissions")
def test_ns100_permission(tmp_path):
    f = tmp_path / "secret.yaml"
    f.write_text("a: 1\n")
    f.chmod(0)
    with pytest.raises(NSpecError) as info:
        load_file(f)
    assert info.value.codes == ["NS100"]


def test_load_file_ok(tmp_path):
    f = tmp_path / "spec.yaml"
    f.write_text("a: 1\n", encoding="utf-8")
    ld = load_file(f)
    assert ld.data == {"a": 1} and ld.file == str(f) and ld.positions[("a",)].value.file == str(f)


def test_ns101_bad_utf8_located():
    e = error(b"a: 1\nb\xc3\xa9: \xff\n", file="s.yaml")  # line 2 is 'bé: ' and a bad byte
    assert e.codes == ["NS101"]
    assert lc(e.diagnostics[0].loc) == (2, 5)


def test_ns102_syntax_error():
    e = error("a: 1\nb: [1, 2\nc: 3\n")
    assert e.codes == ["NS102"] and e.diagnostics[0].loc.line >= 2
    e = error("a: 1\n  b: 2\n")
    assert e.codes == ["NS102"] and lc(e.diagnostics[0].loc) == (2, 4)
    e = error("a: *nowhere\n")
    assert e.codes == ["NS102"] and lc(e.diagnostics[0].loc) == (1, 4)
    e = error("a: \x01\n")
    assert e.codes == ["NS102"] and lc(e.diagnostics[0].loc) == (1, 4)


def test_ns102_anchor_defined_twice():
    e = error("a: &x 1\nb: &x 2\n")
    assert e.codes == ["NS102"] and lc(e.diagnostics[0].loc) == (2, 4) and "line 1" in e.diagnostics[0].notes[0]


def test_ns101_lone_surrogate_in_str():
    e = error("a: 1\nb: \ud800\n")
    assert e.codes[0] in ("NS101", "NS102") and lc(e.diagnostics[0].loc) == (2, 4)


def test_ns103_duplicate_key():
    e = error("a: 1\nb:\n  x: 1\n  y: 2\n  x: 3\n")
    assert e.codes == ["NS103"]
    d = e.diagnostics[0]
    assert lc(d.loc) == (5, 3) and "line 3" in d.notes[0]
    assert error("a: 1\na: 2\nb: 1\nb: 2\n").codes == ["NS103", "NS103"]


def test_ns104_billion_laughs_fast():
    t = time.perf_counter()
    e = error(BILLION_LAUGHS)
    assert time.perf_counter() - t < 0.5
    assert e.codes == ["NS104"] and e.diagnostics[0].loc.line >= 2
    assert error("a: &a [1, 2, 3]\nb: [*a, *a]\n", Limits(max_alias_nodes=7)).codes == ["NS104"]
    assert load_text("a: &a [1, 2, 3]\nb: [*a, *a]\n", limits=Limits(max_alias_nodes=8))


def test_ns105_size(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as fh:
        fh.write(b"a: ")
        for _ in range(50):
            fh.write(b"x" * (1024 * 1024))
    t = time.perf_counter()
    with pytest.raises(NSpecError) as info:
        load_file(big)
    assert time.perf_counter() - t < 0.5
    assert info.value.codes == ["NS105"]
    assert error("a: 1234567\n", Limits(max_bytes=8)).codes == ["NS105"]
    assert error(b"a: 1234567\n", Limits(max_bytes=8)).codes == ["NS105"]
    assert error("a: €€€\n", Limits(max_bytes=10)).codes == ["NS105"]  # 12 bytes in UTF-8


def test_ns106_deep_nesting():
    for text in ("a: " + "[" * 10_000, "a: " + "[" * 10_000 + "]" * 10_000, "a: " + "[" * 70 + "]" * 70):
        e = error(text)
        assert e.codes == ["NS106"] and e.diagnostics[0].loc.line == 1
    e = error("".join(" " * i + f"k{i}:\n" for i in range(100)))
    assert e.codes == ["NS106"]
    assert error("a: &a [1]\nb: [[*a]]\n", Limits(max_depth=3)).codes == ["NS106"]


def test_ns106_nesting_at_the_limit_is_fine():
    text = "a: " + "[" * 62 + "1" + "]" * 62  # 1 mapping + 62 lists + the scalar = depth 64
    assert load_text(text).data["a"]
    assert error("a: " + "[" * 63 + "1" + "]" * 63).codes == ["NS106"]


def test_ns107_too_many_nodes():
    e = error("a: [" + ", ".join(["1"] * 200) + "]\n", Limits(max_nodes=100))
    assert e.codes == ["NS107"] and e.diagnostics[0].loc.line == 1


@pytest.mark.parametrize("text, line", [
    ("", 1), ("# only a comment\n", 1), ("- a\n- b\n", 1), ("just a string\n", 1),
    ("a: 1\n---\nb: 2\n", 2), ("---\n", 2),
])
def test_ns108_not_a_single_mapping(text, line):
    e = error(text)
    assert e.codes == ["NS108"] and e.diagnostics[0].loc.line == line


def test_ns108_deep_top_level_list_no_crash():
    assert error("[" * 10_000).codes[0] in ("NS108", "NS106")


def test_ns109_python_tag_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    e = error(f'a: !!python/object/apply:os.system ["touch {marker}"]\n')
    assert e.codes == ["NS109"] and lc(e.diagnostics[0].loc) == (1, 4)
    assert not marker.exists()
    assert error('a: !!python/object/apply:os.system ["echo hi"]\n').codes == ["NS109"]


@pytest.mark.parametrize("text, pos", [
    ("a: !custom 1\n", (1, 4)),
    ("a: !custom {x: 1}\n", (1, 4)),
    ("a: !!timestamp 2001-01-01\n", (1, 4)),
    ("a: !!binary aGk=\n", (1, 4)),
    ("a: !!set {x, y}\n", (1, 4)),
    ("a: !!str [1]\n", (1, 4)),
    ("base: &b {x: 1}\nc:\n  <<: *b\n", (3, 3)),
    ("a: 1\n? [x, y]\n: 2\n", (2, 3)),
    ("a: 1\n? {x: 1}\n: 2\n", (2, 3)),
    ("a: &k 1\n*k : 2\n", (2, 1)),
    ("a: !!int abc\n", (1, 4)),
    ("a: !!bool maybe\n", (1, 4)),
    ("a: &r [1, *r]\n", (1, 11)),
])
def test_ns109_unsupported_features(text, pos):
    e = error(text)
    assert e.codes == ["NS109"]
    assert lc(e.diagnostics[0].loc) == pos


def test_errors_render_with_source():
    e = error("a: 1\na: 2\n", file="spec.yaml")
    assert "spec.yaml:2:1" in str(e) and "NS103" in str(e)
    assert e.sources["spec.yaml"] == "a: 1\na: 2\n"


def test_pos_is_frozen():
    p = Pos(None, SourceLoc("f", 1, 1), False)
    with pytest.raises(Exception):
        p.quoted = True  # type: ignore[misc]
