"""Benchmark nspec.schema.loader: a large legitimate spec, an alias bomb, a 50 MB file.

Run with ``python bench/bench_loader.py``. Prints wall time and process CPU time
(each the best of several runs, without tracing), peak traced Python memory (tracemalloc) and the growth of the
process's peak resident set (getrusage maxrss) for each case, then PASS/FAIL
against the goals. Exits 1 if any goal is missed.
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import yaml  # noqa: E402

from nspec.diagnostics import NSpecError  # noqa: E402
from nspec.schema.loader import load_file, load_text  # noqa: E402

MB = 1024 * 1024


def spec_text(n: int = 2000) -> str:
    lines = ["version: 1", "name: bench", "ensembles:"]
    for i in range(n):
        lines += [
            f"  e{i}:",
            f"    n_neurons: {100 + i}",
            "    dimensions: 2",
            "    neuron: lif",
            f"    radius: {1.0 + i / n:.4f}",
            "    max_rates: {low: 200, high: 400}",
            f'    label: "ensemble number {i}"',
        ]
    lines.append("connections:")
    for i in range(n):
        lines += [
            f"  - from: e{i}",
            f"    to: e{(i + 1) % n}[0:2]",
            "    synapse: 0.005",
            "    transform: [[1, 0], [0, 1]]",
        ]
    return "\n".join(lines) + "\n"


def billion_laughs() -> str:
    rows = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, cur in zip("abcdefgh", "bcdefghi"):
        rows.append(f"{cur}: &{cur} [{', '.join(['*' + prev] * 9)}]")
    return "\n".join(rows) + "\n"


def maxrss_mb() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / MB if sys.platform == "darwin" else rss / 1024  # bytes on macOS, KiB on Linux


def run(fn) -> str:
    try:
        loaded = fn()
        return f"ok, {len(loaded.positions)} nodes"
    except NSpecError as e:
        return "rejected " + ",".join(e.codes)


def measure(name: str, fn, max_s: float, max_mb: float, expect: str, repeat: int = 5) -> bool:
    rss0 = maxrss_mb()
    outcome = run(fn)  # warm-up, and the outcome to report
    rss = maxrss_mb() - rss0
    best = cpu = float("inf")
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        run(fn)
        best, cpu = min(best, time.perf_counter() - t), min(cpu, time.process_time() - c)
    tracemalloc.start()
    run(fn)
    peak = tracemalloc.get_traced_memory()[1] / MB
    tracemalloc.stop()
    ok = best < max_s and peak < max_mb and rss < max_mb and outcome.startswith(expect)
    print(f"{name:<32} {outcome:<20} {best * 1000:6.1f} ms (cpu {cpu * 1000:6.1f})  peak {peak:6.2f} MB  "
          f"maxrss +{rss:6.1f} MB   goal < {max_s * 1000:.0f} ms, < {max_mb:.0f} MB: "
          f"{'PASS' if ok else 'FAIL'}")
    return ok


def main() -> int:
    print(f"PyYAML {yaml.__version__}, libyaml: {yaml.__with_libyaml__}, Python {sys.version.split()[0]}")
    text = spec_text()
    bomb = billion_laughs()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "big.yaml"
        with open(big, "wb") as fh:  # written in chunks so the bench itself stays small
            fh.write(b"data: ")
            chunk = b"x" * MB
            for _ in range(50):
                fh.write(chunk)
            fh.write(b"\n")
        spec = Path(tmp) / "spec.yaml"
        spec.write_text(text, encoding="utf-8")
        print(f"spec: {len(text) / 1024:.0f} KiB, 2000 ensembles + 2000 connections; "
              f"big file: {os.path.getsize(big) / MB:.0f} MB")

        results += [
            measure("alias bomb (9 x 9 levels)", lambda: load_text(bomb), 0.5, 100, "rejected NS104"),
            measure("50 MB file on disk", lambda: load_file(big), 0.5, 100, "rejected NS105"),
            measure("spec, 2000+2000 objects (file)", lambda: load_file(spec), 0.5, 100, "ok"),
            measure("spec, 2000+2000 objects (text)", lambda: load_text(text), 0.5, 100, "ok"),
        ]
        loader = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader
        t = time.perf_counter()
        yaml.load(text, Loader=loader)
        ref = (time.perf_counter() - t) * 1000
        print(f"{'(reference: PyYAML safe load)':<32} {'':<20} {ref:6.1f} ms")
    print("ALL PASS" if all(results) else "SOME FAILED")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
