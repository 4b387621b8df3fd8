"""Differential conformance over generated specs: every target, every pair, at the tolerance each pair declares.

``python bench/conformance.py --specs N --seed S [--jobs J] [--out DIR]`` generates the conformance specs
S .. S + N - 1 (tests/fuzzing.py's gen_valid in its conformance mode), compiles each for every target,
runs it and compares every pair (tests/conformance.py says which pairs and tolerances), in J worker
processes with a progress bar. It prints a table of pairs (ok, divergences, declared deviations,
skipped with their reason), the targets' refusals by code, and writes ``summary.json`` and
``divergences.jsonl`` (each divergence with its spec's text) under DIR. ``--max-minutes M`` stops
after M minutes and summarises the specs done. Exit status 1 when a pair diverged without a declared
deviation or a known reason, else 0.
"""

from __future__ import annotations

import argparse
import collections
import json
import multiprocessing as mp
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import conformance as C  # noqa: E402

LIMIT_S = 300  # seconds one spec may take (a hang is a finding)


class _Hang(BaseException):
    pass


def _alarm(signum, frame):
    raise _Hang()


def _one(seed: int) -> dict:
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(LIMIT_S)
    try:
        r = C.check_spec(seed, Path(tempfile.gettempdir()))
    except _Hang:
        r = C.SpecResult(seed, {"harness": "error:hang"}, [C.Pair("harness", "divergence", f"over {LIMIT_S} s")])
    finally:
        signal.alarm(0)
    return {"seed": r.seed, "compiled": r.compiled, "seconds": r.seconds, "text": r.text,
            "pairs": [(p.pair, p.status, p.detail) for p in r.pairs]}


def pair_kind(name: str) -> str:
    """The pair's row in the table: loihi~cpu:<probe> counts under loihi~cpu."""
    return name if name.startswith("save~open") else name.split(":")[0]


def summarise(results: list[dict]) -> dict:
    pairs: dict = collections.defaultdict(collections.Counter)
    refused: dict = collections.defaultdict(collections.Counter)
    for r in results:
        for target, status in r["compiled"].items():
            refused[target][status] += 1
        for name, status, _ in r["pairs"]:
            pairs[pair_kind(name)][status] += 1
    divergences = [dict(seed=r["seed"], pair=n, detail=d) for r in results for n, s, d in r["pairs"]
                   if s == "divergence"]
    return {"specs": len(results), "pairs_compared": sum(c["ok"] + c["divergence"] + sum(
                v for k, v in c.items() if k.startswith("deviation")) for c in pairs.values()),
            "pairs": {k: dict(v) for k, v in sorted(pairs.items())},
            "targets": {k: dict(v) for k, v in sorted(refused.items())}, "divergences": len(divergences),
            "seconds_per_spec": sum(r["seconds"] for r in results) / max(1, len(results))}


def table(s: dict) -> str:
    lines = [f"{s['specs']} specs (seeds from {s.get('seed', 0)}), {s['pairs_compared']} pairs compared, {s['divergences']} unexplained divergences, "
             f"{s['seconds_per_spec']:.2f} s a spec in one worker", "",
             f"{'pair':<18} {'ok':>7} {'diverged':>9} {'deviation':>10} {'skipped':>8}  reasons"]
    for name, c in s["pairs"].items():
        dev = sum(v for k, v in c.items() if k.startswith("deviation"))
        skip = sum(v for k, v in c.items() if k.startswith("skipped"))
        why = ", ".join(f"{k.split(':', 1)[1]} {v}" for k, v in sorted(c.items()) if ":" in k)
        lines.append(f"{name:<18} {c.get('ok', 0):>7} {c.get('divergence', 0):>9} {dev:>10} {skip:>8}  {why}")
    lines += ["", f"{'target':<8} {'compiled':>8}  unsupported (codes)"]
    for t, c in s["targets"].items():
        why = ", ".join(f"{k.split(':', 1)[1]} {v}" for k, v in sorted(c.items()) if k != "ok")
        lines.append(f"{t:<8} {c.get('ok', 0):>8}  {why}")
    return "\n".join(lines)


def _commit() -> tuple[str, bool]:
    """(HEAD, whether nspec/, tests/ and bench/ are as committed) when the run starts."""
    import subprocess

    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "nspec", "tests", "bench"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    return head, not dirty


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--specs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0, help="the first spec's seed")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="summary.json and divergences.jsonl (default: none)")
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="stop after this long and summarise the specs done (a bounded run on a shared machine)")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    seeds = range(args.seed, args.seed + args.specs)
    t0 = time.perf_counter()
    commit = _commit()
    C.check_spec(args.seed + args.specs)  # warm up before forking: the workers inherit the imports and kernels
    results, stopped = [], False
    pool = mp.get_context("fork").Pool(args.jobs, maxtasksperchild=200)
    try:
        bar = tqdm(pool.imap_unordered(_one, seeds), total=len(seeds), smoothing=0.05, file=sys.stderr)
        for r in bar:
            results.append(r)
            bar.set_postfix(divergences=sum(s == "divergence" for x in results for _, s, _ in x["pairs"]))
            if args.max_minutes and time.perf_counter() - t0 > 60 * args.max_minutes:
                stopped = True
                break
    except KeyboardInterrupt:
        stopped = True
    finally:
        pool.terminate()
        pool.join()
    s = summarise(sorted(results, key=lambda r: r["seed"]))
    s.update(commit=commit[0], clean=commit[1], seed=args.seed, jobs=args.jobs, wall_s=round(time.perf_counter() - t0, 1), asked=args.specs,
             stopped_early=stopped)
    print(table(s))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.json").write_text(json.dumps(s, indent=1) + "\n")
        with open(args.out / "divergences.jsonl", "w") as f:
            for r in results:
                for n, st, d in r["pairs"]:
                    if st == "divergence":
                        f.write(json.dumps({"seed": r["seed"], "pair": n, "detail": d, "spec": r["text"]}) + "\n")
    return 1 if s["divergences"] else 0


if __name__ == "__main__":
    sys.exit(main())
