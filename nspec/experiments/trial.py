"""Running one trial, on whatever worker it lands on: returns its results row, never raises."""

from __future__ import annotations

import datetime
import os
import socket
import time
import traceback
from typing import Any

from .. import __version__
from ..diagnostics import NSpecError, render_text
from . import metrics as metric_fns
from . import tasks
from .experiment import Trial


def base_row(trial: Trial) -> dict[str, Any]:
    return {"trial": trial.index, "key": trial.key, "status": "failed", "target": trial.target, "seed": trial.seed,
            **trial.params, **{name: None for name in trial.metrics}, "wall_s": None,
            "nspec_version": __version__, "spec_sha256": trial.spec_sha256,
            "worker": f"{socket.gethostname()}:{os.getpid()}", "finished_at": None, "error": ""}


def describe(exc: BaseException, sources: dict[str, str]) -> str:
    """A one-paragraph account of an error: located diagnostics for NSpecError, else type, text and where."""
    if isinstance(exc, NSpecError):
        return render_text(exc.diagnostics, {**sources, **exc.sources}, color=False)
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {os.path.basename(frames[-1].filename)}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


def run_trial(trial: Trial) -> dict[str, Any]:
    """Check, compile, run and measure one trial; any exception becomes a failed row."""
    from .. import compile as compile_spec
    from ..budget import Budget, enforce_run
    from ..schema import check

    row = base_row(trial)
    start = time.perf_counter()
    try:
        budget = trial.budget or Budget.default()  # the sweep's --max-memory / --max-steps, on any worker
        ls, diags = check(trial.spec, budget)
        if ls is None:
            raise NSpecError(diags, trial.sources)
        art = compile_spec(ls, trial.target, cache=trial.decoder_cache, budget=budget)
        enforce_run(art, trial.duration, budget, ls)
        sim = art.simulator()
        built = time.perf_counter()
        task_metrics: dict[str, Any] = {}
        if trial.task:
            params = {k: v for k, v in trial.task.items() if k != "type"}
            data, task_metrics = tasks.get(trial.task["type"])(params).run(sim, trial.duration, ls)
        else:
            data = sim.run(trial.duration)
        ran = time.perf_counter()
        steps = len(data["t"])
        timing = {"build_s": built - start, "run_s": ran - built, "steps": steps,
                  "us_per_step": (ran - built) / max(steps, 1) * 1e6}
        params = dict(ls.spec.params)
        for name, m in trial.metrics.items():
            row[name] = metric_fns.compute(name, m, data, ls.spec.dt, params, timing, task_metrics)
        row["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 - a trial's failure is data, recorded with its error
        row["error"] = describe(exc, trial.sources)
    row["wall_s"] = time.perf_counter() - start
    row["finished_at"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")
    return row
