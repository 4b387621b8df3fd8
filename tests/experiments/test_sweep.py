"""Sweeps: dry runs, failed trials, retries, resuming after an interrupt, and a worker killed mid-sweep."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nspec import cli
from nspec import targets as nspec_targets
from nspec.experiments import load, run
from nspec.experiments.results import Store, read_table


def table(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_dry_run_lists_the_trials_and_runs_nothing(experiment, tmp_path, capsys):
    exp = experiment(seeds="{count: 3}", targets="[cpu, torch_not_here]")
    code = cli.main(["sweep", str(exp), "--dry-run", "-o", str(tmp_path / "out")])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    assert out[0].startswith("small: 12 trials = 2 combination(s) x 3 seed(s) x 2 target(s)")
    rows = [line.split() for line in out[2:-1]]
    assert len(rows) == 12 and all(r[2] == "pending" for r in rows)
    assert {(r[3], r[4], r[5]) for r in rows} == {(t, s, n) for t in ("cpu", "torch_not_here")
                                                for s in "012" for n in ("20", "40")}
    assert out[-1] == "0 ok, 0 failed, 12 pending: 12 would run"
    assert not (tmp_path / "out").exists()


def test_a_failing_trial_is_recorded_and_the_sweep_goes_on(experiment, tmp_path, thread_client, monkeypatch):
    # 'q' has two components, so {final: q} raises in the trial; 'later' is not a registered target yet.
    exp = load(experiment(seeds="[0]", targets="[cpu, later]", neurons="[20]",
                          extra="  probes.p.of: [a, c]\n"))
    out = tmp_path / "out"
    stats = run(exp, out, client=thread_client, progress=False)
    assert (stats.total, stats.ran, stats.ok, stats.failed) == (4, 4, 1, 3)
    rows = {(r["target"], r["probes.p.of"]): r for r in table(out)}
    assert rows["cpu", "a"]["status"] == "ok" and float(rows["cpu", "a"]["rmse"]) < 0.2
    assert rows["cpu", "c"]["status"] == "failed" and "2 components" in rows["cpu", "c"]["error"]
    assert rows["later", "a"]["status"] == "failed" and "NS400" in rows["later", "a"]["error"]
    first = {r["key"]: r["finished_at"] for r in table(out)}

    # --retry-failed reruns exactly the failed ones; the target now exists, so (later, a) passes.
    monkeypatch.setitem(nspec_targets.TARGETS, "later", "nspec.targets.cpu")
    stats = run(exp, out, client=thread_client, progress=False, retry_failed=True)
    assert (stats.ran, stats.skipped, stats.ok, stats.failed) == (3, 1, 1, 2)  # (later, c) still fails
    again = {r["key"]: r for r in table(out)}
    assert len(again) == 4
    ok_key = next(k for k, r in again.items() if r["target"] == "cpu" and r["probes.p.of"] == "a")
    assert again[ok_key]["finished_at"] == first[ok_key]  # not rerun
    assert sum(r["finished_at"] != first[k] for k, r in again.items()) == 3
    # a plain rerun skips every finished trial, failed or not
    assert run(exp, out, client=thread_client, progress=False).ran == 0


def test_interrupted_sweep_resumes_without_loss_or_duplicates(experiment, tmp_path, thread_client):
    exp = load(experiment(seeds="{count: 4}", neurons="[20, 30, 40]"))
    out = tmp_path / "out"

    def stop_after_3(row, stats, client):
        if stats.ran == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(exp, out, client=thread_client, progress=False, on_row=stop_after_3)
    first = {r["key"]: r for r in table(out)}
    assert len(first) == 3 and len(Store(out).rows()) == 3
    stats = run(exp, out, client=thread_client, progress=False)
    assert (stats.skipped, stats.ran, stats.ok) == (3, 9, 9)
    rows = table(out)
    assert len(rows) == 12 and len({r["key"] for r in rows}) == 12
    assert [int(r["trial"]) for r in rows] == list(range(12))
    for r in rows:
        if r["key"] in first:
            assert r == first[r["key"]]


def _wait_for(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_ctrl_c_on_the_command_line_then_rerun(experiment, tmp_path):
    exp = experiment(duration=0.3, seeds="{count: 6}", neurons="[50, 100]")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "nspec.cli", "sweep", str(exp), "-o", str(out), "--workers", "2", "--quiet"]
    # Ctrl-C as at a terminal: a test run started in the background of a shell inherits SIGINT ignored,
    # and Python keeps an ignored SIGINT ignored
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert _wait_for(lambda: len(list((out / "rows").glob("*.json"))) >= 2, 60)
        proc.send_signal(signal.SIGINT)
        out_text, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, (out_text.decode(), err.decode())
    before = {r["key"]: r for r in read_table(out)}
    assert 2 <= len(before) < 12
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = read_table(out)
    assert len(rows) == 12 and len({r["key"] for r in rows}) == 12 and all(r["status"] == "ok" for r in rows)
    changed = [(r, before[r["key"]]) for r in rows if r["key"] in before and r != before[r["key"]]]
    assert not [{k: (a[k], b[k]) for k in a if a[k] != b[k]} for a, b in changed]
    assert f"skipped {len(before)} finished earlier" in done.stdout


@pytest.mark.filterwarnings("ignore:Port 8787 is already in use")
def test_killed_worker_loses_and_duplicates_nothing(experiment, tmp_path):
    from dask.distributed import Client, LocalCluster

    exp = load(experiment(duration=0.4, seeds="{count: 6}", neurons="[60, 120]"))
    out = tmp_path / "out"
    killed = []

    def kill_a_busy_worker(row, stats, client):
        if killed:
            return
        busy = [w for w, tasks in client.processing().items() if tasks]
        pids = client.run(os.getpid, workers=busy[:1])
        for pid in pids.values():
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            stats = run(exp, out, client=client, progress=False, on_row=kill_a_busy_worker)
    assert killed
    assert (stats.ran, stats.ok, stats.failed) == (12, 12, 0)
    rows = table(out)
    assert len(rows) == 12 and len({r["key"] for r in rows}) == 12
    assert all(r["status"] == "ok" for r in rows)
    assert len(list((out / "rows").glob("*.json"))) == 12
    workers = {r["worker"] for r in rows}
    assert not any(w.endswith(f":{killed[0]}") for w in workers) or len(workers) >= 2


def test_summarize_prints_cis_and_draws_plots(experiment, tmp_path, thread_client, capsys):
    exp = load(experiment(seeds="{count: 3}", targets="[cpu]"))
    out = tmp_path / "out"
    run(exp, out, client=thread_client, progress=False)
    assert cli.main(["summarize", str(out), "--format", "json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["trials"] == 6 and s["ok"] == 6 and len(s["groups"]) == 2
    for g in s["groups"]:
        m = g["metrics"]["rmse"]
        assert m["n"] == 3 and m["ci95"][0] <= m["mean"] <= m["ci95"][1]
    assert sorted(Path(p).name for p in s["plots"]) == ["last.png", "rmse.png", "us.png"]
    assert all(Path(p).stat().st_size > 1000 for p in s["plots"])
    assert cli.main(["summarize", str(out), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "small: 6 trials, 6 ok, 0 failed" in text and "[" in text
