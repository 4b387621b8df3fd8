"""Running a sweep's trials on Dask distributed and recording their rows.

The driver (this process) plans the trials, skips those the results directory
already holds, submits the rest to a Dask cluster (an embedded LocalCluster of
one single-threaded worker process per core by default, or an existing
scheduler), and writes each row the moment its trial comes back. Workers never
touch the results directory, so a remote cluster needs only nspec and the
spec's files. A worker that dies takes its trial with it; the scheduler runs it
elsewhere (a trial that kills ``allowed-failures`` workers is recorded failed).
"""

from __future__ import annotations

import dataclasses

import logging
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable

from .. import __version__
from .experiment import LoadedExperiment, Trial
from .results import Store
from .trial import base_row, describe, run_trial

TABLE_EVERY_S = 2.0  # rewrite results.csv at most this often while trials come in


@dataclass
class Plan:
    trials: list[Trial]
    todo: list[Trial]
    rows: dict[str, dict]

    def status(self, trial: Trial) -> str:
        row = self.rows.get(trial.key)
        return "pending" if row is None else row["status"]

    def counts(self) -> dict[str, int]:
        out = {"ok": 0, "failed": 0, "pending": 0}
        for t in self.trials:
            out[self.status(t)] = out.get(self.status(t), 0) + 1
        return out


@dataclass
class Stats:
    total: int
    skipped: int
    ran: int = 0
    ok: int = 0
    failed: int = 0
    wall_s: float = 0.0

    @property
    def remaining(self) -> int:
        return self.total - self.skipped - self.ran


def plan(exp: LoadedExperiment, store: Store, retry_failed: bool = False) -> Plan:
    """The trials, and which to run: the missing ones, or with retry_failed only the failed ones."""
    trials = exp.trials()
    rows = store.rows()
    if retry_failed:
        todo = [t for t in trials if rows.get(t.key, {}).get("status") == "failed"]
    else:
        todo = [t for t in trials if t.key not in rows]
    return Plan(trials, todo, rows)


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def local_cluster(workers: int | None = None, processes: bool = True):
    import warnings

    from dask.distributed import LocalCluster

    with warnings.catch_warnings():  # "Port 8787 is already in use": another cluster on this machine; harmless
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        return LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1, processes=processes,
                            dashboard_address=None, silence_logs=logging.ERROR)


def _meta(exp: LoadedExperiment) -> dict:
    return {"name": exp.name, "experiment": exp.source.file, "spec": str(exp.spec_path),
            "params": exp.param_names, "metrics": list(exp.model.metrics), "targets": exp.model.targets,
            "nspec_version": __version__}


def run(exp: LoadedExperiment, results_dir, *, scheduler: str | None = None, workers: int | None = None,
        retry_failed: bool = False, client=None, progress: bool = True,
        on_row: Callable[[dict, Stats, object], None] | None = None, budget=None) -> Stats:
    """Run the sweep; returns counts. Rows already written survive an interrupt (KeyboardInterrupt).
    ``budget`` (an nspec.budget.Budget) goes with every trial to its worker."""
    store = Store(results_dir)
    store.lock()
    try:
        return _run(exp, store, scheduler, workers, retry_failed, client, progress, on_row, budget)
    finally:
        store.unlock()


def _run(exp, store: Store, scheduler, workers, retry_failed, client, progress, on_row, budget) -> Stats:
    start = time.perf_counter()
    p = plan(exp, store, retry_failed)
    store.write_meta(_meta(exp))
    stats = Stats(total=len(p.trials), skipped=len(p.trials) - len(p.todo))
    rows = p.rows
    if not p.todo:
        store.write_table(p.trials, rows, exp.param_names, list(exp.model.metrics))
        stats.wall_s = time.perf_counter() - start
        return stats

    from dask.distributed import Client, as_completed

    cluster = None
    own_client = client is None
    if own_client:
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = local_cluster(min(workers or default_workers(), len(p.todo)))
            client = Client(cluster)
    bar = _bar(len(p.todo), exp.name, progress)
    futures = {}
    last_table = time.perf_counter()
    try:
        for t in p.todo:
            task = dataclasses.replace(t, budget=budget) if budget is not None else t
            futures[client.submit(run_trial, task, key=f"nspec-trial-{t.key}-{__version__}", pure=False)] = t
        for fut in as_completed(futures):
            trial = futures.pop(fut)
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - the worker died or the task could not run
                row = base_row(trial)
                row["worker"] = ""
                row["error"] = describe(exc, trial.sources)
            store.put(row)  # first on disk, then in the table: results.csv never shows a row rows/ lacks
            rows[trial.key] = row
            stats.ran += 1
            stats.ok += row["status"] == "ok"
            stats.failed += row["status"] != "ok"
            if bar is not None:
                bar.set_postfix_str(f"done {stats.ok}, failed {stats.failed}, remaining {stats.remaining}",
                                    refresh=False)
                bar.update(1)
            if on_row is not None:
                on_row(row, stats, client)
            if time.perf_counter() - last_table > TABLE_EVERY_S:
                store.write_table(p.trials, rows, exp.param_names, list(exp.model.metrics))
                last_table = time.perf_counter()
    finally:
        if futures:
            client.cancel(list(futures))
        if bar is not None:
            bar.close()
        store.write_table(p.trials, rows, exp.param_names, list(exp.model.metrics))
        if own_client:
            client.close()
            if cluster is not None:
                cluster.close()
    stats.wall_s = time.perf_counter() - start
    return stats


def _bar(total: int, name: str, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="trial", file=sys.stderr, dynamic_ncols=True,
                postfix=f"done 0, failed 0, remaining {total}")
