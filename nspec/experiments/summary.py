"""Summaries of a results table: means with bootstrap 95% confidence intervals, and comparison plots.

Rows are grouped by target and the swept parameters (so seeds are the
replicates); each metric's mean over a group's ok rows gets a percentile
bootstrap interval (2000 resamples of the rows, a fixed generator seed, so a
summary is reproducible). A group of one row has the interval [x, x].

An interval from fewer than MIN_SEEDS replicates is reported, not hidden: a
percentile bootstrap of n values has only n^n distinct resamples (4 for n = 2),
so its "95%" interval is far narrower than the true one (for n = 2 it is the
range of the two values, which covers the mean about half the time). Each
metric with such groups gets one warning, NS243 for 2-4 seeds and NS244 for a
single seed (no interval at all), naming the metric and the seed counts; the
text table marks those cells with '*'.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .results import FIRST, LAST, Store, read_table

RESAMPLES = 2000
MIN_SEEDS = 5  # fewer replicates than this: the interval is flagged (NS243, NS244)


@dataclass
class Group:
    target: str
    params: dict[str, Any]
    n_ok: int = 0
    n_failed: int = 0
    stats: dict[str, tuple[float, float, float, int]] = field(default_factory=dict)  # mean, lo, hi, n

    def label(self) -> str:
        parts = [f"{k.split('.')[-1] if _unique_tail(k, self.params) else k}={_fmt(v)}" for k, v in self.params.items()]
        return ", ".join([self.target, *parts])


def _unique_tail(key: str, params: dict) -> bool:
    tail = key.split(".")[-1]
    return sum(k.split(".")[-1] == tail for k in params) == 1


def _fmt(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def bootstrap_ci(values, level: float = 0.95, resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high): percentile bootstrap interval of the mean."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if not len(x):
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if len(x) == 1:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)
    alpha = (1 - level) / 2
    lo, hi = np.quantile(means, [alpha, 1 - alpha])
    return mean, float(lo), float(hi)


def _columns(rows: list[dict], meta: dict) -> tuple[list[str], list[str]]:
    if meta.get("params") is not None and meta.get("metrics") is not None:
        return list(meta["params"]), list(meta["metrics"])
    cols = [c for c in (rows[0] if rows else {}) if c not in FIRST and c not in LAST]
    numeric = [c for c in cols if all(isinstance(r.get(c), float) or r.get(c) is None for r in rows)]
    return [c for c in cols if c not in numeric], numeric  # a guess without sweep.json


def summarize(results, plots_dir=None, plots: bool = True, figure_format: str = "png") -> dict:
    """Group the results in RESULTS (a directory or its results.csv).

    Unless plots=False, one Figure per metric is in the result's "figures" (metric -> Figure) and is
    saved into ``plots_dir`` (default RESULTS/plots) as ``figure_format``; "plots" lists the files.
    matplotlib's backend is left as it is, so the figures show inline in a notebook.
    """
    path = Path(results)
    directory = path if path.is_dir() else path.parent
    warnings: list = []
    rows = read_table(path, warnings)
    store = Store(directory)
    meta = store.meta()
    warnings += store.warnings
    params, metrics = _columns(rows, meta)
    groups: dict[tuple, Group] = {}
    values: dict[tuple, dict[str, list[float]]] = {}
    for r in rows:
        key = (str(r.get("target")), *(json.dumps(r.get(p)) for p in params))
        g = groups.setdefault(key, Group(str(r.get("target")), {p: r.get(p) for p in params}))
        if r.get("status") == "ok":
            g.n_ok += 1
            for m in metrics:
                if isinstance(r.get(m), float):
                    values.setdefault(key, {}).setdefault(m, []).append(r[m])
        else:
            g.n_failed += 1
    for key, g in groups.items():
        for m in metrics:
            xs = values.get(key, {}).get(m, [])
            if xs:
                g.stats[m] = (*bootstrap_ci(xs), len(xs))
    warnings += few_seeds(list(groups.values()), metrics)
    out = {"name": meta.get("name", directory.name), "params": params, "metrics": metrics,
           "trials": len(rows), "ok": sum(g.n_ok for g in groups.values()),
           "failed": sum(g.n_failed for g in groups.values()), "groups": list(groups.values()), "plots": [],
           "figures": {},
           "warnings": warnings}
    if plots and rows and metrics:
        out["plots"] = draw(out, Path(plots_dir) if plots_dir else directory / "plots", figure_format)
    return out


def few_seeds(groups: list[Group], metrics: list[str]) -> list:
    """One warning per metric whose interval comes from fewer than MIN_SEEDS seeds in some group:
    NS244 where a group has a single seed (its interval is [x, x]), else NS243."""
    from ..diagnostics import Diagnostic, Severity

    out = []
    for m in metrics:
        few = [g for g in groups if m in g.stats and g.stats[m][3] < MIN_SEEDS]
        if not few:
            continue
        counts = sorted({g.stats[m][3] for g in few})
        seeds = f"{counts[0]} seed{'s' if counts[0] > 1 else ''}" if len(counts) == 1 else \
            f"{counts[0]}-{counts[-1]} seeds"
        of = f"{len(few)} of {sum(m in g.stats for g in groups)} group(s)"
        if counts[0] == 1:
            single = sum(g.stats[m][3] == 1 for g in few)
            code, msg = "NS244", (f"metric '{m}': no confidence interval in {single} group(s) of a single seed "
                                  f"(shown as [x, x]); {seeds} in {of}")
        else:
            code, msg = "NS243", f"metric '{m}': 95% confidence interval from only {seeds} in {of}"
        out.append(Diagnostic(code, msg, notes=(
            f"an interval from fewer than {MIN_SEEDS} seeds is much narrower than the truth; "
            f"run at least {MIN_SEEDS} (seeds: {{count: {MIN_SEEDS}}})", f"first: {few[0].label()}"),
            severity=Severity.WARNING))
    return out


def render(summary: dict) -> str:
    """The summary as an aligned text table."""
    metrics, params = summary["metrics"], summary["params"]
    head = [f"{summary['name']}: {summary['trials']} trials, {summary['ok']} ok, {summary['failed']} failed",
            "means with bootstrap 95% confidence intervals over seeds"]
    header = ["target", *params, "ok", "failed", *metrics]
    table = [header]
    flagged = False
    for g in summary["groups"]:
        cells = [g.target, *(_fmt(g.params[p]) for p in params), str(g.n_ok), str(g.n_failed)]
        for m in metrics:
            if m in g.stats:
                mean, lo, hi, n = g.stats[m]
                mark = "*" if n < MIN_SEEDS else ""
                flagged |= bool(mark)
                cells.append(f"{mean:.4g} [{lo:.4g}, {hi:.4g}]{mark}")
            else:
                cells.append("-")
        table.append(cells)
    widths = [max(len(row[i]) for row in table) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in table]
    if flagged:
        lines.append(f"* from fewer than {MIN_SEEDS} seeds: the interval is unreliable")
        lines += [f"  {w.code}: {w.message}" for w in summary.get("warnings", ()) if w.code in ("NS243", "NS244")]
    return "\n".join(head + lines)


def to_json(summary: dict) -> str:
    groups = [{"target": g.target, "params": g.params, "ok": g.n_ok, "failed": g.n_failed,
               "metrics": {m: {"mean": s[0], "ci95": [s[1], s[2]], "n": s[3]} for m, s in g.stats.items()}}
              for g in summary["groups"]]
    from ..diagnostics import to_dict

    summary = {k: v for k, v in summary.items() if k != "figures"}
    return json.dumps({**summary, "groups": groups, "plots": [str(p) for p in summary["plots"]],
                       "warnings": [to_dict(w) for w in summary.get("warnings", ())]}, indent=2)


def _x_axis(summary: dict) -> str | None:
    """The one swept parameter with several numeric values, if there is exactly one such."""
    numeric = []
    for p in summary["params"]:
        vals = {g.params[p] for g in summary["groups"] if g.params[p] is not None}
        if len(vals) > 1 and all(isinstance(v, float) for v in vals):
            numeric.append(p)
    return numeric[0] if len(numeric) == 1 else None


def figures(summary: dict) -> dict[str, object]:
    """One Figure per metric: mean and 95% CI against the swept parameter, or as bars per group."""
    from ..plots import new_figure

    x_param = _x_axis(summary)
    out = {}
    for m in summary["metrics"]:
        groups = [g for g in summary["groups"] if m in g.stats]
        if not groups:
            continue
        fig = new_figure(6.4, 4.0)
        ax = fig.add_subplot()
        if x_param is not None:
            lines: dict[str, list[Group]] = {}
            for g in groups:
                rest = {k: v for k, v in g.params.items() if k != x_param}
                label = ", ".join([g.target, *(f"{k}={_fmt(v)}" for k, v in rest.items())])
                lines.setdefault(label, []).append(g)
            for label, gs in lines.items():
                gs.sort(key=lambda g: g.params[x_param])
                x = np.array([g.params[x_param] for g in gs])
                mean, lo, hi = (np.array([g.stats[m][i] for g in gs]) for i in range(3))
                ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], marker="o", capsize=3, label=label)
            ax.set_xlabel(x_param)
            if all(g.params[x_param] > 0 for g in groups) and max(g.params[x_param] for g in groups) / \
                    min(g.params[x_param] for g in groups) >= 10:
                ax.set_xscale("log")
            if len(lines) > 1:
                ax.legend(fontsize="small")
        else:
            mean, lo, hi = (np.array([g.stats[m][i] for g in groups]) for i in range(3))
            pos = np.arange(len(groups))
            ax.bar(pos, mean, yerr=[mean - lo, hi - mean], capsize=3, color="tab:blue", alpha=0.8)
            ax.set_xticks(pos, [g.label() for g in groups], rotation=30, ha="right", fontsize="small")
        ax.set_ylabel(m)
        ax.set_title(f"{summary['name']}: {m} (mean, 95% CI)")
        ax.grid(alpha=0.3)
        out[m] = fig
    return out


def draw(summary: dict, directory: Path, fmt: str = "png") -> list[Path]:
    """Save :func:`figures` into ``directory`` (one file per metric, in ``fmt``); sets summary["figures"]."""
    from ..outputs import OutputDir, claim_dir
    from ..plots import FORMATS, save

    claim_dir(directory, lambda d: all(p.is_file() and p.suffix.lstrip(".") in FORMATS for p in d.iterdir()),
              "plots")
    out = OutputDir(directory)
    summary["figures"] = figures(summary)
    return [out.write(f"{re.sub(r'[^A-Za-z0-9_.-]', '_', m)}.{fmt}", lambda f: save(fig, f, fmt, dpi=110))
            for m, fig in summary["figures"].items()]
