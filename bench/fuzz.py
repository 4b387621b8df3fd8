"""Fuzz nspec with generated and mutated specs and model files: validate many, compile and run some, import models.

    python bench/fuzz.py --validate 100000 --compile 1000 --models 10000 --seed 0 --jobs 2 --out /tmp/nspec-fuzz

``--models N`` generates N ONNX, Keras and NIR files (tests/fuzz_models.py), valid or broken at one field,
and imports each as ``nspec import FILE -o spec.yaml`` does, then validates, compiles and runs the spec it
wrote (stage ``import``; a valid file that does not import is ``refused-valid``).

Each case is generated from (seed, stage, index) by tests/fuzzing.py, so any case can be
regenerated alone (``--only validate:1234``). Cases run in ``--jobs`` worker processes, each
under an address-space cap (``--mem-gib`` above what the warm worker holds) and a per-case time
limit (``--limit``); a worker that dies or overruns is replaced. Each case runs in a fresh
folder beside a sentinel folder that must stay untouched; its spec may name files in the
sentinel (a secret, a FIFO), which must never be read into a message.

Counted per stage: ok, rejected (with located diagnostics), and the failures: traceback,
hang, over-budget, crash (the worker died), escape (something outside the case folder changed),
disclosure (the secret in a message), unlocated (no diagnostic points into the spec),
accepted-invalid (a spec that must be rejected passed), non-finite (a run gave NaN/inf probes).
Each distinct failure (status + where + exception type) is saved once, minimized, under
``--out``/findings. Exits 1 on any traceback, hang, over-budget, crash, escape or disclosure.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import fuzzing as F  # noqa: E402
import fuzz_models as M  # noqa: E402 - registers the import stage

FATAL = ("traceback", "hang", "over-budget", "crash", "escape", "disclosure")
STATUSES = ("ok", "rejected") + tuple(F.FAILURES)


def case_for(seed: int, stage: str, index: int) -> F.Case:
    d = F.RandomDraw(f"{seed}:{stage}:{index}")
    if stage == "import":
        return M.gen_model(d)
    if stage == "validate":
        return F.gen_case(d, mutated_share=0.8)
    case = F.gen_case(d, mutated_share=0.25)
    case.target = d.choice(["cpu"] * 8 + ["torch", "loihi"])
    return case


def _key(out: F.Outcome, case: F.Case) -> str:
    """What tells findings apart: the exception and its place, or (with no place) the kind of mutation."""
    if isinstance(case, M.ModelCase):
        return f"{out.status} | {out.where} | {case.what.split(':')[0]} | {out.detail.split(':')[0][:60]}"
    if out.where:
        return f"{out.status} | {out.where} | {out.detail.split(':')[0][:60]}"
    what = re.sub(r"\b(connections|stack)\.\d+", r"\1.N", case.what)
    what = re.sub(r"\b(u|e|n|p|chain)\d+\b", "OBJ", what)
    return f"{out.status} | {what[:90]}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--validate", type=int, default=100_000, help="cases through validate")
    ap.add_argument("--compile", type=int, default=1_000, help="cases through compile, save, open and a run")
    ap.add_argument("--models", type=int, default=10_000, help="model files (ONNX, Keras, NIR) through nspec import")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="findings and summary (default: a temporary folder)")
    ap.add_argument("--limit", type=float, default=20.0, help="seconds a case")
    ap.add_argument("--mem-gib", type=float, default=2.0, help="address space a case may add to a warm worker")
    ap.add_argument("--only", metavar="STAGE:INDEX", help="run one case and print it")
    args = ap.parse_args(argv)

    out_dir = args.out or Path(tempfile.mkdtemp(prefix="nspec-fuzz-"))
    (out_dir / "findings").mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="nspec-fuzz-work-"))
    if args.only:
        stage, index = args.only.split(":")
        case = case_for(args.seed, stage, int(index))
        print(f"# {case.what}" + (f" (target {case.target}, must_reject={case.must_reject})\n{case.text}"
                                  if stage != "import" else f" ({case.model}, valid={case.valid})"))
        jobs = [((args.seed, stage, int(index)), stage)]
    else:
        jobs = [((args.seed, stage, i), stage) for stage, n in (("compile", args.compile), ("import", args.models),
                                                                ("validate", args.validate)) for i in range(n)]

    from tqdm import tqdm

    counts = {s: collections.Counter() for s in ("validate", "compile", "import")}
    interrupted = False
    findings: dict[str, str] = {}
    kinds: collections.Counter = collections.Counter()
    t0 = time.time()
    pool = F.Pool(work, jobs=args.jobs, mem_bytes=int(args.mem_gib * 2**30), limit_s=args.limit,
                  make=lambda job: case_for(*job))
    try:
        for (seed, stage, index), _, out, case, small in tqdm(pool.map(jobs), total=len(jobs), smoothing=0.05,
                                                              mininterval=5, disable=bool(args.only)):
            counts[stage][out.status] += 1
            if out.status in ("ok", "rejected"):
                continue
            case = case or case_for(seed, stage, index)
            key = _key(out, case)
            kinds[key] += 1
            if key in findings:
                continue
            name = f"{len(findings):03d}-{out.status}-{stage}-{index}.yaml"
            findings[key] = name
            header = (f"# {out.status}: {out.detail}\n# where: {out.where}\n# mutation: {case.what}\n"
                      f"# target: {case.target}\n# regenerate: python bench/fuzz.py --seed {seed} "
                      f"--only {stage}:{index}\n")
            if stage == "import":  # the model's files beside a note of what it is
                folder = out_dir / "findings" / name.removesuffix(".yaml")
                folder.mkdir()
                for fname, data in case.files.items():
                    (folder / fname).write_bytes(data)
                (folder / "README.txt").write_text(header, encoding="utf-8", errors="replace")
            else:
                text = (small or case).text
                (out_dir / "findings" / name).write_text(header + text, encoding="utf-8", errors="replace")
            if args.only:
                print(header)
    except KeyboardInterrupt:  # stop early (Ctrl-C, timeout -s INT) and report what ran
        interrupted = True
    finally:
        pool.close()
    elapsed = time.time() - t0

    print(f"\n{'stage':10}" + "".join(f"{s:>17}" for s in STATUSES))
    for stage, c in counts.items():
        print(f"{stage:10}" + "".join(f"{c[s]:>17,}" for s in STATUSES))
    if interrupted:
        print("\ninterrupted: the counts are of the cases that ran")
    print(f"\n{len(findings)} distinct findings in {out_dir / 'findings'}; {elapsed:.0f} s")
    for key, name in findings.items():
        print(f"  {name} (x{kinds[key]}): {key}")
    summary = {"seed": args.seed, "elapsed_s": round(elapsed), "interrupted": interrupted,
               "counts": {k: dict(v) for k, v in counts.items()},
               "findings": {name: {"key": key, "count": kinds[key]} for key, name in findings.items()}}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    fatal = sum(c[s] for c in counts.values() for s in FATAL)
    return 1 if fatal else 0


if __name__ == "__main__":
    sys.exit(main())
