"""Validation speed: a generated spec of 2,000 objects must validate in under 1 s.

    python bench/bench_validate.py
"""

import statistics
import time

import nspec


def big_spec(n_ensembles: int = 1000) -> str:
    lines = ["nspec: 1", "name: big", "params: {n: 50}", "inputs:", "  u: {function: \"sin(2 * pi * t)\"}",
             "ensembles:"]
    for i in range(n_ensembles):
        lines.append(f"  e{i}: {{n_neurons: n, dimensions: 1, max_rates: {{uniform: [200, 400]}}, "
                     f"intercepts: {{uniform: [-1, 0.9]}}, encoders: {{sphere: scattered}}}}")
    lines.append("connections:")
    lines.append("  - {from: u, to: e0}")
    for i in range(1, n_ensembles):
        lines.append(f"  - {{from: e{i - 1}, to: e{i}, function: \"x ** 2\", synapse: 0.005}}")
    return "\n".join(lines) + "\n"


def main() -> None:
    text = big_spec()
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        spec = nspec.loads(text, path="big.yaml")
        times.append(time.perf_counter() - t0)
    n = len(spec.spec.ensembles) + len(spec.spec.connections)
    med = statistics.median(times)
    print(f"validate {n} objects ({len(text) / 1e3:.0f} kB): median {med * 1e3:.0f} ms over 5 runs "
          f"-> {'PASS' if med < 1.0 else 'FAIL'} (goal < 1 s)")


if __name__ == "__main__":
    main()
