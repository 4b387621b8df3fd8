"""bench_nef.py's report: ratios, the printed summary, the goals and the markdown table bench/README.md quotes."""

from models import TITLES

def ratio(nengo_value, nspec_value):
    if nengo_value is None or nspec_value is None or nspec_value <= 0:
        return None
    return nengo_value / nspec_value


def fmt(v, spec="{:.3f}"):
    return "-" if v is None else spec.format(v)


def print_model(model, res, threads=""):
    ns, ng = res.get("nspec"), res.get("nengo")
    print(f"\n{TITLES[model]}" + (f"  [threads: {threads}]" if threads else ""))
    rows = [("build (s)", "build_s", "{:.3f}"), ("run (us/step)", "us_per_step", "{:.1f}")]
    if model == "c":
        rows += [("step() median (us)", "step_median_us", "{:.1f}"), ("step() p99 (us)", "step_p99_us", "{:.1f}")]
    if model in ("a", "b"):
        rows += [("RMSE", "rmse", "{:.4f}")]
    paired = res.get("paired", {})
    print(f"  {'':22s} {'nspec':>10s} {'nengo':>10s} {'nengo/nspec':>12s} {'paired':>8s}")
    for label, key, spec in rows:
        a = ns.get(key) if ns else None
        b = ng.get(key) if ng else None
        r = None if key == "rmse" else ratio(b, a)
        rp = paired.get(key)
        print(f"  {label:22s} {fmt(a, spec):>10s} {fmt(b, spec):>10s} {fmt(r, '{:.2f}x'):>12s} "
              f"{fmt(rp, '{:.2f}x'):>8s}")
    if ns and "warm_build_s" in ns:
        print(f"  {'warm build (s)':22s} {ns['warm_build_s']:>10.3f}")


def goals(results):
    """[(description, value text, PASS/FAIL or None when not measured)].

    A speed-up goal passes only if both the ratio of the medians and the median of the
    paired (same repetition) ratios meet it: on a shared machine the two can differ a lot.
    """
    out = []

    def get(model, peer, key):
        return results.get(model, {}).get(peer, {}).get(key)

    def speedup(model, key, threshold, desc):
        r = ratio(get(model, "nengo", key), get(model, "nspec", key))
        rp = results.get(model, {}).get("paired", {}).get(key)
        text = f"{fmt(r, '{:.2f}x')} (paired {fmt(rp, '{:.2f}x')})"
        out.append((desc, text, None if r is None or rp is None else min(r, rp) >= threshold))

    speedup("c", "step_median_us", 8, "(c) step() median >= 8x faster than Nengo")
    speedup("e", "us_per_step", 8, "(e) >= 8x faster per step than Nengo")
    for m in ("a", "b", "c"):
        speedup(m, "build_s", 1, f"({m}) cold build no slower than Nengo")
    speedup("d", "build_s", 5, "(d) cold build >= 5x faster than Nengo")
    speedup("e", "build_s", 5, "(e) cold build >= 5x faster than Nengo")
    w = get("d", "nspec", "warm_build_s")
    out.append(("(d) warm (cached) nspec build < 0.3 s", fmt(w, "{:.3f} s"), None if w is None else w < 0.3))
    return out


def markdown(results, goal_rows, threads=""):
    lines = ([f"Threads: {threads}.", ""] if threads else []) + [
        "| model | nspec build (s) | nengo build (s) | build ratio (paired) | first build in a fresh process, "
        "nspec / nengo (s) | nspec µs/step | nengo µs/step | step ratio (paired) | accuracy nspec / nengo | other |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for m, res in results.items():
        ns, ng = res.get("nspec", {}), res.get("nengo", {})
        pr = res.get("paired", {})

        def both(key):
            return (f"{fmt(ratio(ng.get(key), ns.get(key)), '{:.2f}x')} "
                    f"({fmt(pr.get(key), '{:.2f}x')})")
        other = []
        if m == "c":
            other.append(f"step() nspec / nengo: median {fmt(ns.get('step_median_us'), '{:.1f}')} / "
                         f"{fmt(ng.get('step_median_us'), '{:.1f}')} µs "
                         f"= {both('step_median_us')}; mean {fmt(ns.get('step_mean_us'), '{:.1f}')} / "
                         f"{fmt(ng.get('step_mean_us'), '{:.1f}')} µs; "
                         f"p99 {fmt(ns.get('step_p99_us'), '{:.1f}')} / {fmt(ng.get('step_p99_us'), '{:.1f}')} µs "
                         f"= {both('step_p99_us')}")
        if "warm_build_s" in ns:
            other.append(f"nspec warm build {ns['warm_build_s']:.3f} s")
        lines.append(f"| {TITLES[m]} | {_with_mean(ns, 'build_s', 'build_mean_s')} | "
                     f"{_with_mean(ng, 'build_s', 'build_mean_s')} | {both('build_s')} | {_fresh(ns, ng)} | "
                     f"{_with_mean(ns, 'us_per_step', 'us_per_step_mean', '{:.1f}')} | "
                     f"{_with_mean(ng, 'us_per_step', 'us_per_step_mean', '{:.1f}')} | {both('us_per_step')} | "
                     f"{_accuracy(m, res)} | {'; '.join(other)} |")
    lines += ["", "| goal | measured | result |", "|---|---|---|"]
    for desc, val, ok in goal_rows:
        lines.append(f"| {desc} | {val} | {'not measured' if ok is None else ('PASS' if ok else 'FAIL')} |")
    return "\n".join(lines)


def _with_mean(r, key, mean, spec="{:.3f}"):
    """'median (mean)' over the repetitions."""
    return fmt(r.get(key), spec) + (f" ({fmt(r[mean], spec)})" if mean in r else "")


def _fresh(ns, ng):
    a, b = ns.get("fresh_build_s"), ng.get("fresh_build_s")
    if a is None:
        return "-"
    return f"{a:.3f} / {fmt(b)}" + ("" if b is None else f" ({ratio(b, a):.2f}x)")


def _accuracy(m, res):
    ns, ng = res.get("nspec", {}), res.get("nengo", {})
    if "rmse" in ns:
        what = {"d": "speed RMSE", "e": "RMSE of the last"}.get(m, "RMSE")
        return (f"{what} {fmt(ns.get('rmse'), '{:.4f}')} (lag {ns.get('rmse_lag', '-')}) / "
                f"{fmt(ng.get('rmse'), '{:.4f}')} (lag {ng.get('rmse_lag', '-')})")
    if "out_rms" in ns:
        d = res.get("out_difference_rms")
        return (f"learned output RMS {ns['out_rms']:.4f} / {fmt(ng.get('out_rms'), '{:.4f}')}"
                + ("" if d is None else f"; between them {d:.4f}"))
    return "-"
