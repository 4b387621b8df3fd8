"""``nspec sweep`` and ``nspec summarize``: argument parsing and output only."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..diagnostics import EXIT_FINDINGS, EXIT_OK, UsageError


def _usage(message: str):
    return UsageError(message)


def _results_dir(args, exp) -> Path:
    return Path(args.output) if args.output else Path("results") / exp.name


def _fmt(v) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..cli import budget_of
    from ..diagnostics import render_text
    from ..experiments import experiment, sweep
    from ..experiments.results import Store, StoreBusy

    if args.workers is not None and args.scheduler:
        raise _usage("--workers sizes the local cluster; it cannot be used with --scheduler")
    _budget_env(args)
    exp = experiment.load(args.experiment, root=args.root)
    if exp.warnings:
        print(render_text(exp.warnings, exp.sources, color=sys.stderr.isatty()), file=sys.stderr)
    out = _results_dir(args, exp)
    if args.dry_run:
        return _dry_run(exp, Store(out), args.retry_failed, out)
    try:
        stats = sweep.run(exp, out, scheduler=args.scheduler, workers=args.workers,
                          retry_failed=args.retry_failed, progress=not args.quiet, budget=budget_of(args))
    except StoreBusy as e:
        raise _usage(str(e)) from None
    store = Store(out)
    counts = sweep.plan(exp, store).counts()
    if store.warnings:
        print(render_text(store.warnings, color=sys.stderr.isatty()), file=sys.stderr)
    print(f"{exp.name}: ran {stats.ran} trial(s) in {stats.wall_s:.1f} s ({stats.ok} ok, {stats.failed} failed), "
          f"skipped {stats.skipped} finished earlier")
    print(f"{stats.total} trials: {counts['ok']} ok, {counts['failed']} failed, {counts['pending']} pending; "
          f"wrote {out / 'results.csv'}")
    if counts["failed"]:
        print(f"rerun the failed ones with: nspec sweep {args.experiment} --retry-failed"
              + (f" -o {args.output}" if args.output else ""), file=sys.stderr)
    return EXIT_FINDINGS if counts["failed"] else EXIT_OK


def _budget_env(args: argparse.Namespace) -> None:
    """--max-memory / --max-steps, checked, for this process (loading the experiment checks its specs)."""
    import os

    from ..cli import budget_of

    budget_of(args)  # a malformed size is a usage error here, not a failed trial
    for flag, env in (("max_memory", "NSPEC_MAX_MEMORY"), ("max_steps", "NSPEC_MAX_STEPS")):
        if getattr(args, flag, None) is not None:
            os.environ[env] = str(getattr(args, flag))


DRY_RUN_ROWS = 50  # trials listed by --dry-run; the rest are counted


def _dry_run(exp, store, retry_failed: bool, out: Path) -> int:
    """The first DRY_RUN_ROWS trials and the counts. With nothing recorded yet only those trials are built
    (a large grid is listed at once); otherwise every trial is planned to know what it would rerun."""
    from ..experiments import sweep

    total = exp.n_trials
    if not store.rows():
        shown = exp.trials(limit=DRY_RUN_ROWS)
        plan = sweep.Plan(shown, [] if retry_failed else shown, {})
        counts = {"ok": 0, "failed": 0, "pending": total}
        todo_n = 0 if retry_failed else total
    else:
        plan = sweep.plan(exp, store, retry_failed)
        shown, counts, todo_n = plan.trials[:DRY_RUN_ROWS], plan.counts(), len(plan.todo)
    names = exp.param_names
    header = ["#", "key", "status", "target", "seed", *names]
    rows = [header]
    todo = {t.key for t in plan.todo}
    for t in shown:
        status = plan.status(t) + (" (will run)" if t.key in todo and plan.status(t) != "pending" else "")
        rows.append([str(t.index), t.key[:12], status, t.target, "-" if t.seed is None else str(t.seed),
                     *(_fmt(t.params.get(n, "-")) for n in names)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    seeds = len(exp.model.seed_list() or [None])
    print(f"{exp.name}: {total} trials = {len(exp.combos)} combination(s) x {seeds} seed(s) "
          f"x {len(exp.model.targets)} target(s), {exp.model.duration:g} s each; results in {out}")
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    if total > len(shown):
        print(f"... and {total - len(shown)} more trial(s) not listed")
    print(f"{counts['ok']} ok, {counts['failed']} failed, {counts['pending']} pending: {todo_n} would run")
    return EXIT_OK


def cmd_summarize(args: argparse.Namespace) -> int:
    from ..experiments.summary import render, summarize, to_json

    path = Path(args.results)
    if not (path / "results.csv").is_file() and not path.is_file():
        raise _usage(f"{path} holds no results.csv (give a results directory written by nspec sweep)")
    s = summarize(path, args.output, plots=not args.no_plots, figure_format=args.figure_format)
    if s["warnings"]:
        from ..diagnostics import render_text

        print(render_text(s["warnings"], color=sys.stderr.isatty()), file=sys.stderr)
    if args.format == "json":
        print(to_json(s))
    else:
        print(render(s))
        if s["plots"]:
            print(f"wrote {len(s['plots'])} plot(s) to {Path(s['plots'][0]).parent}")
    return EXIT_OK


def register(sub) -> None:
    from ..cli import add_root, budget_flags, figure_flags, number

    s = sub.add_parser("sweep", help="run an experiment's trials on Dask, resuming where a previous run stopped",
                       description="Run every trial of an experiment file (overrides x seeds x targets) on a "
                       "Dask cluster; finished trials in the results directory are skipped.")
    s.add_argument("experiment", metavar="EXPERIMENT.yaml")
    s.add_argument("--dry-run", action="store_true", help="check the experiment and list its trials; run nothing")
    s.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://host:8786) "
                   "instead of a local cluster")
    s.add_argument("--workers", type=number(int), metavar="N", help="local cluster size (default: one per core)")
    s.add_argument("--retry-failed", action="store_true", help="rerun only the trials recorded as failed")
    s.add_argument("-o", "--output", metavar="DIR", help="results directory (default: results/NAME)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_root(s)
    budget_flags(s, steps=True)
    s.set_defaults(func=cmd_sweep)

    m = sub.add_parser("summarize", help="means with bootstrap 95%% CIs of a sweep's results, and plots",
                       description="Group a sweep's results by target and swept parameters; print means with "
                       "bootstrap 95%% confidence intervals and draw one comparison figure per metric.")
    m.add_argument("results", metavar="RESULTS", help="results directory (or its results.csv)")
    m.add_argument("-o", "--output", metavar="DIR", help="where to write the plots (default: RESULTS/plots)")
    m.add_argument("--no-plots", action="store_true", help="print the table only")
    figure_flags(m)
    m.add_argument("--format", choices=("text", "json"), default="text", help="output format")
    m.set_defaults(func=cmd_summarize)
