"""Issue #13, untrusted inputs: artifacts, the decoder cache, sweep results, CLI edge cases.

Each test feeds nspec something broken or hostile and asserts a located
diagnostic (its code), never a traceback.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

import nspec
from nspec.artifact import FORMAT_VERSION
from nspec.artifact import open_artifact
from nspec.cli import main
from nspec.diagnostics import NSpecError

ROOT = Path(__file__).resolve().parents[1]
CHANNEL = ROOT / "specs" / "examples" / "channel.yaml"


def codes(excinfo) -> list[str]:
    return excinfo.value.codes


# --------------------------------------------------------------------------- artifacts


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("art") / "channel"
    nspec.compile(str(CHANNEL), "cpu").save(d)
    return d


@pytest.fixture
def art(built, tmp_path) -> Path:
    d = tmp_path / "a"
    shutil.copytree(built, d)
    return d


def _manifest(d: Path) -> dict:
    return json.loads((d / "manifest.json").read_text())


def _write(d: Path, manifest) -> None:
    (d / "manifest.json").write_text(json.dumps(manifest))


def _ns302(d: Path, key: str | None = None) -> None:
    with pytest.raises(NSpecError) as e:
        open_artifact(d)
    assert codes(e) == ["NS302"]
    if key is not None:
        assert e.value.diagnostics[0].path == key


def test_intact_artifact_opens_and_runs(art):
    data = open_artifact(art).simulator().run(0.01, progress=False)
    assert data["b_out"].shape[0] == 10


def _ops(m: dict) -> list[dict]:
    return m["graph"]["ops"]["$tuple"]


def _op(m: dict, type_: str) -> dict:
    return next(o for o in _ops(m) if o["$type"] == type_)


@pytest.mark.parametrize("edit, key", [
    (lambda m: m.pop("graph"), "graph"),
    (lambda m: m.pop("target"), "target"),
    (lambda m: m.update(target="gpu9000"), "target"),
    (lambda m: m.update(dt="fast"), "dt"),
    (lambda m: m.update(dt=-1), "dt"),
    (lambda m: m.update(options=[1, 2]), "options"),
    (lambda m: m.update(options={"dtype": "float16"}), "options.dtype"),
    (lambda m: m.update(graph=[]), "graph"),
    (lambda m: _op(m, "Ensemble").update(n_neurons="many"), None),
    (lambda m: _op(m, "Ensemble").update(n_neurons=7), None),  # arrays no longer fit
    (lambda m: _op(m, "Ensemble").update(neuron={"$type": "Evil", "kind": "lif"}), None),
    (lambda m: _op(m, "Ensemble").update(bogus=1), None),
    (lambda m: _op(m, "Ensemble").pop("n_neurons"), None),
    (lambda m: _op(m, "Connection").update(decoders={"$array": "nope"}), None),
    (lambda m: _op(m, "Probe").update(index={"$tuple": [10 ** 6]}), None),
    (lambda m: _op(m, "Probe").update(size=-5), None),
    (lambda m: m["graph"]["signals"]["$tuple"][0].update(size=10 ** 15), None),
    (lambda m: _ops(m).append({"$type": "Ensemble"}), None),
    (lambda m: m["graph"].update(ops={"$tuple": "x"}), None),
    (lambda m: m.update(format_version=99), "format_version"),
    (lambda m: _op(m, "Source").update(function="__import__('os')"), None),
    (lambda m: _op(m, "Source").update(function="sin(2 * pi * t"), None),
    (lambda m: _op(m, "Source").update(function="[t, t, t]"), None),
])
def test_tampered_manifest_is_ns302(art, edit, key):
    m = _manifest(art)
    edit(m)
    _write(art, m)
    _ns302(art, key)


@pytest.mark.parametrize("text", ["[1, 2, 3]", "{", "\xff\xfe", "[" * 100_000 + "]" * 100_000, "null",
                                  json.dumps({"format_version": FORMAT_VERSION, "x": [[[[[[[]]]]]]]})])
def test_unreadable_manifest_is_ns302(art, text):
    (art / "manifest.json").write_bytes(text.encode("utf-8", "surrogateescape") if "\xff" not in text
                                       else b"\xff\xfe")
    _ns302(art)


def test_deep_graph_json_is_ns302(art):
    m = _manifest(art)
    deep: dict = {"$tuple": []}
    for _ in range(150):
        deep = {"$tuple": [deep]}
    m["graph"]["meta"] = deep
    _write(art, m)
    _ns302(art)


def _rewrite_params(d: Path, change) -> None:
    with np.load(d / "params.npz") as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    (d / "params.npz").unlink()
    np.savez(d / "params.npz", **arrays)


def _key(d: Path, suffix: str) -> str:
    with np.load(d / "params.npz") as z:
        return next(k for k in z.files if k.endswith(suffix))


@pytest.mark.parametrize("change", [
    lambda a, k: a.pop(k),
    lambda a, k: a.update({k: a[k][:-1]}),
    lambda a, k: a.update({k: a[k].astype(complex)}),
    lambda a, k: a.update({k: np.full_like(a[k], np.nan)}),
    lambda a, k: a.update({k: np.array(["x"] * a[k].size)}),
])
def test_tampered_params_are_ns302(art, change):
    k = _key(art, "gain")
    _rewrite_params(art, lambda a: change(a, k))
    _ns302(art)


def test_truncated_or_foreign_params_are_ns302(art):
    p = art / "params.npz"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    _ns302(art)
    np.save(art / "x.npy", np.ones(3))
    shutil.move(art / "x.npy", p)  # a .npy where an .npz belongs
    _ns302(art)
    p.write_bytes(b"not a zip at all")
    _ns302(art)


def test_params_header_checked_before_decompressing(art):
    """A member whose header claims 1e12 rows is refused without being read."""
    header = {"descr": "<f8", "fortran_order": False, "shape": (10 ** 12,)}
    body = _npy_header(header)
    with zipfile.ZipFile(art / "params.npz", "a") as z:
        z.writestr("bomb.npy", body)
    _ns302(art)


def _npy_header(header: dict) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue()


def test_symlinks_out_of_the_artifact_are_not_read(art, tmp_path):
    secret = tmp_path / "secret.json"
    secret.write_text((art / "manifest.json").read_text())
    (art / "manifest.json").unlink()
    (art / "manifest.json").symlink_to(secret)
    _ns302(art)


def test_report_symlink_is_not_followed(art, tmp_path, capsys):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOKEN=hunter2\n")
    (art / "report.txt").unlink()
    (art / "report.txt").symlink_to(secret)
    assert main(["report", str(art)]) == 1
    out = capsys.readouterr()
    assert "hunter2" not in out.out + out.err and "NS302" in out.err


def _leaves(v, path=()):
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _leaves(x, (*path, k))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from _leaves(x, (*path, i))
    if path:
        yield path


@pytest.mark.parametrize("spec, target", [("channel.yaml", "cpu"), ("pes.yaml", "loihi")])
def test_mutated_manifests_never_traceback(tmp_path, spec, target):
    """One leaf of the manifest changed (type, sign, size) or removed: NS302 or a working artifact."""
    import random

    base = tmp_path / "base"
    nspec.compile(str(ROOT / "specs" / "examples" / spec), target).save(base)
    original = _manifest(base)
    leaves = list(_leaves(original))
    rng = random.Random(13)
    values = ["x", -1, 0, 10 ** 9, 1e300, None, [], {}, True, [1, 2], {"$array": "nope"}, {"$tuple": []}]
    for i in range(40):
        m = json.loads(json.dumps(original))
        path = rng.choice(leaves)
        node = m
        for p in path[:-1]:
            node = node[p]
        if isinstance(node, dict) and rng.random() < 0.2:
            node.pop(path[-1])
        else:
            node[path[-1]] = rng.choice(values)
        _write(base, m)
        try:
            open_artifact(base).simulator().run(0.002, progress=False)
        except NSpecError as e:
            assert set(e.codes) <= {"NS302", "NS403"}  # NS403: the loihi target checks its stored profile


@pytest.mark.mujoco
@pytest.mark.parametrize("edit, key", [
    (lambda r: r.update(mjcf="../../../etc/passwd"), "robot.mjcf"),
    (lambda r: r.update(mjcf="/etc/passwd"), "robot.mjcf"),
    (lambda r: r.update(mjcf=5), "robot.mjcf"),
    (lambda r: r["block"].update(substeps="many"), "robot.block.substeps"),
    (lambda r: r.pop("block"), "robot.block"),
])
def test_tampered_robot_section_is_ns302(tmp_path, edit, key):
    pytest.importorskip("mujoco")
    d = tmp_path / "rover"
    nspec.compile(str(ROOT / "specs" / "rover" / "rover_ideal.yaml")).save(d)
    m = _manifest(d)
    edit(m["robot"])
    _write(d, m)
    _ns302(d, key)


@pytest.mark.mujoco
def test_links_in_the_robot_folder_are_refused(tmp_path):
    pytest.importorskip("mujoco")
    d = tmp_path / "rover"
    nspec.compile(str(ROOT / "specs" / "rover" / "rover_ideal.yaml")).save(d)
    (d / "robot" / "extra.xml").symlink_to("/etc/hostname")
    _ns302(d, "robot")


def test_cli_run_of_tampered_artifact_exits_1(art, tmp_path, capsys):
    m = _manifest(art)
    m["target"] = "nope"
    _write(art, m)
    assert main(["run", str(art), "--duration", "0.01", "-o", str(tmp_path / "o"), "--quiet"]) == 1
    assert "NS302" in capsys.readouterr().err


# --------------------------------------------------------------------------- decoder cache


def _decoders(a) -> list[np.ndarray]:
    from nspec import ir

    return [np.asarray(c.decoders) for c in a.graph.of_type(ir.Connection) if c.decoders is not None]


@pytest.fixture
def cache_dir(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "cache"
    monkeypatch.setenv("NSPEC_CACHE_DIR", str(d))
    return d


def _entries(root: Path) -> list[Path]:
    return sorted(root.glob("*/*.npz"))


def test_cache_entry_with_wrong_values_is_resolved(cache_dir):
    ref = _decoders(nspec.compile(str(CHANNEL), cache=False))
    nspec.compile(str(CHANNEL))
    entries = _entries(cache_dir)
    assert entries
    for p in entries:
        with np.load(p) as z:
            D = z["decoders"]
        np.savez(p, decoders=D + 1.0, check=np.zeros(32, np.uint8))  # right shape, wrong values
    got = _decoders(nspec.compile(str(CHANNEL)))
    for a, b in zip(ref, got):
        np.testing.assert_allclose(a, b)
    for p in _entries(cache_dir):  # replaced by good entries
        from nspec.nef.cache import checksum

        with np.load(p) as z:
            assert np.array_equal(z["check"], checksum(p.stem, z["decoders"]))


@pytest.mark.parametrize("bad", [
    lambda D, key: dict(decoders=D[:-1], check=np.array(_check(key, D[:-1]))),  # wrong shape, honest checksum
    lambda D, key: dict(decoders=D.astype(np.float32), check=np.array(_check(key, D.astype(np.float32)))),
    lambda D, key: dict(decoders=np.full_like(D, np.nan), check=np.array(_check(key, np.full_like(D, np.nan)))),
    lambda D, key: dict(decoders=D),  # no checksum
])
def test_bad_cache_entries_are_replaced(cache_dir, bad):
    nspec.compile(str(CHANNEL))
    assert _entries(cache_dir)
    for p in _entries(cache_dir):
        with np.load(p) as z:
            D = z["decoders"]
        np.savez(p, **bad(D, p.stem))
    nspec.compile(str(CHANNEL))  # does not fail ...
    nspec.compile(str(CHANNEL))  # ... nor does the next one: the entries were replaced
    from nspec.nef.cache import DecoderCache

    c = DecoderCache(cache_dir)
    assert all(c.get(p.stem) is not None for p in _entries(cache_dir))


def _check(key, D):
    from nspec.nef.cache import checksum

    return checksum(key, D)


@pytest.mark.parametrize("make", [
    lambda d: d.write_text("a file where the cache folder should be"),
    lambda d: (d.parent / "blocker").write_text("x") or None,
])
def test_unusable_cache_dir_warns_once_and_compiles(tmp_path, monkeypatch, capsys, make):
    d = tmp_path / "cache"
    make(d)
    if not d.exists():  # the cache's parent is a file: the folder cannot be made
        d = tmp_path / "blocker" / "cache"
    monkeypatch.setenv("NSPEC_CACHE_DIR", str(d))
    a = nspec.compile(str(CHANNEL))
    assert [w.code for w in a.log.warnings] == ["NS305"]
    assert main(["compile", str(CHANNEL), "-o", str(tmp_path / "art")]) == 0
    assert capsys.readouterr().err.count("NS305") == 1


def test_cache_never_deletes_what_it_did_not_make(cache_dir, tmp_path):
    from nspec.nef.cache import DecoderCache

    nspec.compile(str(CHANNEL))
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    entry = _entries(cache_dir)[0]
    entry.unlink()
    entry.symlink_to(precious)  # a link at an entry's path
    assert DecoderCache(cache_dir).get(entry.stem) is None
    assert precious.read_text() == "keep me"
    fifo = _entries(cache_dir)[0]
    fifo.unlink()
    os.mkfifo(fifo)  # would block a reader forever
    assert DecoderCache(cache_dir).get(fifo.stem) is None and fifo.exists()
    nspec.compile(str(CHANNEL))
    assert precious.read_text() == "keep me"


# --------------------------------------------------------------------------- the command line and the API


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "0", "-inf", "1e400", "soon"])
def test_run_duration_must_be_a_positive_finite_number(value, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", str(CHANNEL), "--duration", value, "-o", str(tmp_path), "--quiet"])
    assert e.value.code == 2
    assert "--duration" in capsys.readouterr().err


def test_unexpected_exception_is_one_line_exit_3(monkeypatch, capsys):
    import nspec.cli as cli

    def boom(args):
        raise RuntimeError("something\nbroke")

    monkeypatch.setattr(cli, "cmd_validate", boom)
    monkeypatch.delenv("NSPEC_DEBUG", raising=False)
    assert main(["validate", str(CHANNEL)]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: RuntimeError: something broke" in err
    assert "Traceback" not in err
    monkeypatch.setenv("NSPEC_DEBUG", "1")
    assert main(["validate", str(CHANNEL)]) == 3
    assert "Traceback" in capsys.readouterr().err


def test_memory_error_is_a_clear_message(monkeypatch, capsys):
    import nspec.cli as cli

    def boom(args):
        raise MemoryError()

    monkeypatch.setattr(cli, "cmd_validate", boom)
    assert main(["validate", str(CHANNEL)]) == 1
    err = capsys.readouterr().err
    assert "out of memory" in err and "Traceback" not in err


def test_loads_accepts_a_dict_with_the_same_checks():
    import yaml

    data = yaml.safe_load(CHANNEL.read_text())
    assert nspec.loads(data).spec.name == "channel"
    data["ensembles"]["a"]["n_neuron"] = 3
    with pytest.raises(NSpecError) as e:
        nspec.loads(data)
    assert codes(e) == ["NS110"] and e.value.diagnostics[0].loc.line > 1
    data["ensembles"]["a"] = {"n_neurons": object(), "dimensions": 1}
    with pytest.raises(NSpecError) as e:
        nspec.loads(data)
    assert codes(e) == ["NS112"]
    with pytest.raises(NSpecError) as e:
        nspec.loads(42)
    assert codes(e) == ["NS108"]


@pytest.mark.parametrize("config, line", [
    ('[lint]\nmax_rmse = "abc"\n', 2),
    ('[lint]\nmax_rmse = 0.1\nselect = "W101"\n', 3),  # a string is not a list of codes
    ('[lint]\nignore = ["W999"]\n', 2),
    ('[lint]\nmax-rsme = 0.1\n', 2),
    ('[lint]\nmin_rate = -5\n', 2),
    ('[lint\nx = 1\n', 1),
])
def test_mistyped_lint_config_is_located(tmp_path, config, line):
    from nspec.lint import load_settings

    (tmp_path / "nspec.toml").write_text(config)
    with pytest.raises(NSpecError) as e:
        load_settings(tmp_path)
    (d,) = e.value.diagnostics
    assert d.code == "NS307" and d.loc.file.endswith("nspec.toml") and d.loc.line == line


def _chain(n: int) -> str:
    lines = ["nspec: 1", "name: chain", "inputs:", "  u: {value: 1.0}", "nodes:"]
    lines += [f"  n{i}: {{dimensions: 1}}" for i in range(n)]
    lines += ["connections:", "  - {from: u, to: n0, synapse: null}"]
    lines += [f"  - {{from: n{i}, to: n{i + 1}, synapse: null}}" for i in range(n - 1)]
    lines += ["probes:", f"  p: {{of: n{n - 1}}}"]
    return "\n".join(lines) + "\n"


def test_long_same_step_chain_does_not_recurse():
    from nspec.ir.verify import verify
    from nspec.lower import lower

    ls = nspec.loads(_chain(3000))
    verify(lower(ls))
    out = nspec.compile(ls).simulator().run(0.003, progress=False)  # folding is linear in the chain, too
    assert out["p"][-1] == pytest.approx([1.0])
    loop = _chain(3000) + "  - {from: n2999, to: n0, synapse: null}\n"
    loop = loop.replace("probes:\n  p: {of: n2999}\n", "") + "probes:\n  p: {of: n2999}\n"
    with pytest.raises(NSpecError) as e:
        nspec.loads(loop)
    assert "NS205" in codes(e)


# --------------------------------------------------------------------------- sweep results

HEADER = ("trial,key,status,target,seed,ensembles.a.n_neurons,rmse,"
          "wall_s,nspec_version,spec_sha256,worker,finished_at,error")


def _results(d: Path, lines: list[str] | None = None, meta=None) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    rows = lines if lines is not None else [
        f"{i},k{i},ok,cpu,{i % 2},{50 * (1 + i // 2)},{0.1 + 0.01 * i},1.0,0.1,abc,w,now," for i in range(4)]
    (d / "results.csv").write_text("\n".join([HEADER, *rows]) + "\n")
    if meta is not None:
        (d / "sweep.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    return d


def _summary(d: Path):
    from nspec.experiments.summary import summarize

    return summarize(d, plots=False)


def _read_warnings(s: dict) -> list:
    """The summary's warnings about the files read (not NS243/NS244: these tables have 2 seeds a group)."""
    return [w for w in s["warnings"] if w.code not in ("NS243", "NS244")]


def test_intact_results_summarize(tmp_path):
    s = _summary(_results(tmp_path / "r", meta={"params": ["ensembles.a.n_neurons"], "metrics": ["rmse"]}))
    assert s["trials"] == 4 and s["ok"] == 4 and [w.code for w in s["warnings"]] == ["NS243"]


@pytest.mark.parametrize("content", [b"\xff\xfe\x00garbage", b"", b"just,some,words\n1,2,3\n",
                                     (HEADER + "\n0,k0,ok,cpu,0,\"" + "x" * 200_000 + "\"\n").encode()])
def test_garbage_results_csv_is_ns306(tmp_path, content, capsys):
    d = _results(tmp_path / "r")
    (d / "results.csv").write_bytes(content)
    with pytest.raises(NSpecError) as e:
        _summary(d)
    assert codes(e) == ["NS306"]
    assert main(["summarize", str(d), "--no-plots"]) == 1
    assert "NS306" in capsys.readouterr().err


def test_truncated_results_csv_skips_the_line_with_a_warning(tmp_path, capsys):
    d = _results(tmp_path / "r")
    text = (d / "results.csv").read_text()
    (d / "results.csv").write_text(text[: len(text) - 25])  # the last line cut short
    s = _summary(d)
    assert s["trials"] == 3
    (w,) = _read_warnings(s)
    assert w.code == "NS306" and w.loc.line == 5 and not w.is_error
    assert main(["summarize", str(d), "--no-plots"]) == 0
    assert "NS306" in capsys.readouterr().err


@pytest.mark.parametrize("meta", ["{", "[1, 2]", json.dumps({"params": "abc", "metrics": ["rmse"]}),
                                  "[" * 50_000 + "]" * 50_000, "\x00\x01"])
def test_garbage_sweep_json_is_a_warning(tmp_path, meta):
    s = _summary(_results(tmp_path / "r", meta=meta))
    assert s["trials"] == 4 and [w.code for w in _read_warnings(s)] == ["NS306"]


@pytest.mark.parametrize("row", ["{", "[]", json.dumps({"key": "other", "status": "ok"}),
                                 json.dumps({"key": "k0", "status": ["ok"]}), "[" * 50_000 + "]" * 50_000])
def test_garbage_row_files_are_skipped_with_a_warning(tmp_path, row):
    from nspec.experiments.results import Store

    d = tmp_path / "r"
    (d / "rows").mkdir(parents=True)
    (d / "rows" / "k0.json").write_text(row)
    (d / "rows" / "k1.json").write_text(json.dumps({"key": "k1", "status": "ok"}))
    store = Store(d)
    assert list(store.rows()) == ["k1"]
    assert [w.code for w in store.warnings] == ["NS306"]


def test_os_errors_are_one_line_not_a_traceback(tmp_path, capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "schema.json"))

    monkeypatch.setattr("nspec.outputs.write_file", refuse)
    assert main(["schema", "-o", str(tmp_path / "schema.json")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("nspec: error: ") and err.count("\n") == 1
