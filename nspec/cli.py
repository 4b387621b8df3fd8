"""The ``nspec`` command line: argument parsing, output formats and exit codes.

Exit codes: 0 ok, 1 findings (errors in a spec, a failed run), 2 usage error,
3 internal error (a bug in nspec: one line, the traceback with NSPEC_DEBUG=1).
"""

from __future__ import annotations

import argparse
import gc
import glob
import importlib
import json
import math
import os
import sys
from pathlib import Path

from .diagnostics import EXIT_FINDINGS, EXIT_INTERNAL, EXIT_OK, EXIT_USAGE  # noqa: F401
from .diagnostics import Diagnostic, NSpecError, Severity, UsageError, render_github, render_json, render_sarif, render_text

# Modules with a ``register(subparsers)`` that adds their commands (sweep, train, ...): the CLI of
# nspec.experiments, nspec.targets.torch.train and nspec.robots.
COMMAND_MODULES: list[str] = ["nspec.commands.experiments", "nspec.commands.train", "nspec.commands.robot",
                              "nspec.commands.interchange"]


def _expand(patterns: list[str]) -> list[str]:
    """Shell-style globs for shells that do not expand them (and for CI configs)."""
    files: list[str] = []
    for pat in patterns:
        hits = sorted(glob.glob(pat, recursive=True)) if glob.has_magic(pat) else [pat]
        if not hits:
            raise UsageError(f"no files match '{pat}'")
        files.extend(hits)
    return files


def _root_dir(text: str) -> Path:
    if not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is not a directory")
    return Path(text).resolve()


def add_root(parser: argparse.ArgumentParser) -> None:
    """``--root DIR``: the project root the files a spec names must lie inside."""
    parser.add_argument("--root", type=_root_dir, metavar="DIR",
                        help="project root: files a spec names must lie inside it (default: the nearest folder "
                             "above the spec with pyproject.toml, nspec.toml or .git, else the spec's folder)")


def number(kind: type = float, minimum: float = 0.0, *, strict: bool = True, maximum: float | None = None):
    """An argparse ``type``: a finite ``kind`` above ``minimum`` (or equal, if not strict), at most ``maximum``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}")
        low_ok = value > minimum if strict else value >= minimum
        if not math.isfinite(value) or not low_ok or (maximum is not None and value > maximum):
            bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
            bound += f" and <= {maximum:g}" if maximum is not None else ""
            raise argparse.ArgumentTypeError(f"expected a finite number {bound}, got {text!r}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def _emit(diags: list[Diagnostic], fmt: str, files: list[str], sources: dict[str, str],
          titles: dict[str, str] | None = None) -> None:
    if fmt == "json":
        print(render_json(diags, files))
    elif fmt == "sarif":
        from . import __version__

        print(render_sarif(diags, __version__, titles))
    elif fmt == "github":
        if diags:
            print(render_github(diags))
    elif diags:
        print(render_text(diags, sources, color=sys.stdout.isatty() and not os.environ.get("NO_COLOR")))


def budget_of(args: argparse.Namespace):
    """The memory and step budget from --max-memory / --max-steps (else the environment, else the default)."""
    from .budget import Budget

    try:
        return Budget.default(getattr(args, "max_memory", None), getattr(args, "max_steps", None))
    except ValueError as e:
        raise UsageError(f"--max-memory/--max-steps: {e}") from None


def figure_flags(p: argparse.ArgumentParser, default: str | None = "png") -> None:
    """``--figure-format png|svg|pdf``: the file format of the figures a command writes."""
    from .plots import FORMATS

    p.add_argument("--figure-format", choices=FORMATS, default=default,
                   help=f"file format of the figures ({', '.join(FORMATS)}; default "
                        + ("the output file's suffix if it is one, else png)" if default is None else f"{default})"))


def budget_flags(p: argparse.ArgumentParser, steps: bool = False) -> None:
    p.add_argument("--max-memory", metavar="SIZE",
                   help="refuse specs estimated to need more memory, e.g. 4G (default: $NSPEC_MAX_MEMORY, "
                        "else half the RAM)")
    if steps:
        p.add_argument("--max-steps", metavar="N",
                       help="refuse runs of more steps (x robot substeps), e.g. 1e8 (default: $NSPEC_MAX_STEPS, "
                            "else 1e7)")


def _other_kinds() -> dict:
    """Files that validate and lint check as another kind, by their top-level key."""
    from .experiments import KEY  # the experiment code itself loads only for an experiment file

    def experiment_diagnostics(loaded):
        from .experiments import experiment

        return experiment.diagnostics(loaded)

    return {KEY: experiment_diagnostics}


def cmd_validate(args: argparse.Namespace) -> int:
    from .schema import check_files

    files = _expand(args.files)
    specs, diags, sources = check_files(files, root=args.root, budget=budget_of(args), kinds=_other_kinds())
    if any(ls.spec.robot is not None for ls in specs):  # robot names against the MJCF (needs mujoco)
        from . import robots

        diags.extend(d for ls in specs for d in robots.check(ls))
    _emit(diags, args.format, files, sources)
    errors = sum(d.is_error for d in diags)
    if args.format == "text":
        bad = len({d.loc.file for d in diags if d.is_error and d.loc})
        summary = f"{len(files)} file(s) checked: " + (f"{errors} error(s) in {bad} file(s)" if errors else "all valid")
        print(summary, file=sys.stderr if errors else sys.stdout)
    return EXIT_FINDINGS if errors else EXIT_OK


def cmd_lint(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .lint import RULES, iter_rules, lint_files, load_settings

    if args.list_rules:
        for r in iter_rules():
            print(f"{r.code}  {r.name:20s} {r.summary}")
        return EXIT_OK
    if not args.files:
        raise UsageError("give at least one spec file (or --list-rules)")
    files = _expand(args.files)
    known = {r.code for r in iter_rules()}
    for opt in ("select", "ignore"):
        bad = [c for c in getattr(args, opt) or [] if c not in known]
        if bad:
            raise UsageError(f"--{opt}: unknown rule(s) {', '.join(bad)}; see nspec lint --list-rules")
    settings = load_settings(Path(files[0]).resolve().parent)
    if args.select:
        settings = replace(settings, select=frozenset(args.select))
    if args.ignore:
        settings = replace(settings, ignore=settings.ignore | frozenset(args.ignore))
    if args.max_rmse is not None:
        settings = replace(settings, max_rmse=args.max_rmse)
    if args.target:
        settings = replace(settings, targets=frozenset(args.target))
    diags, sources = lint_files(files, settings, root=args.root, budget=budget_of(args), kinds=_other_kinds())
    _emit(diags, args.format, files, sources, {c: r.summary for c, r in RULES.items()})
    found = [d for d in diags if d.severity != Severity.NOTE]  # notes (W113's cost prediction) inform only
    if args.format == "text":
        notes = f" and {len(diags) - len(found)} note(s)" if len(diags) > len(found) else ""
        print(f"{len(files)} file(s) linted: {len(found)} finding(s){notes}" if found
              else f"{len(files)} file(s) linted: clean{notes}", file=sys.stderr if found else sys.stdout)
    return EXIT_FINDINGS if found else EXIT_OK


def _codes(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


def _pass_list(text: str) -> list[str]:
    names = _codes(text)
    if not names:
        raise argparse.ArgumentTypeError("give pass names separated by commas, e.g. seed,fold_linear,nef_build")
    return names


def _option(text: str) -> tuple[str, object]:
    """``KEY=VALUE``, the value read as a YAML scalar (``batch=4`` is the integer 4)."""
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        parsed = yaml.safe_load(value) if value.strip() else value
    except yaml.YAMLError:
        parsed = value
    return key.strip(), parsed if isinstance(parsed, (str, int, float, bool)) or parsed is None else value


def cmd_schema(args: argparse.Namespace) -> int:
    from .schema.models import json_schema

    text = json.dumps(json_schema(), indent=2)
    if args.output:
        from .outputs import SCHEMA, write_file

        write_file(args.output, text + "\n", replaces=SCHEMA)  # missing parent folders are made
        print(f"wrote {args.output}")
    else:
        print(text)
    return EXIT_OK


def _compile(spec_path: str, target: str, args: argparse.Namespace, duration: float | None = None):
    """(artifact, the LoadedSpec it came from); with ``duration``, the run's steps are checked first."""
    from .artifact import compile_spec
    from .budget import check_steps
    from .passes import PassLog
    from .schema import load

    log = PassLog()
    budget = budget_of(args)
    ls = load(spec_path, root=getattr(args, "root", None), budget=budget)
    if duration is not None:
        substeps = ls.spec.robot.substeps if ls.spec.robot is not None else 1
        too_many = check_steps(ls.spec.dt, substeps, duration, budget, ls.loc)
        if too_many:
            raise NSpecError(too_many, {ls.source.file: ls.source.text})
    art = compile_spec(ls, target, cache=not getattr(args, "no_cache", False),
                       print_after_each=getattr(args, "print_after_each", False), log=log, budget=budget,
                       options=dict(getattr(args, "option", None) or ()), pipeline=getattr(args, "pipeline", None))
    if log.warnings:
        print(render_text(log.warnings, {ls.source.file: ls.source.text}, color=sys.stderr.isatty()),
              file=sys.stderr)
    for name, dump in log.dumps:
        print(f"// after {name}\n{dump}", end="")
    if getattr(args, "time_passes", False):
        total = sum(t for _, t in log.timings)
        for name, t in log.timings:
            print(f"{t * 1e3:10.1f} ms  {name}", file=sys.stderr)
        print(f"{total * 1e3:10.1f} ms  total", file=sys.stderr)
    return art, ls


def cmd_compile(args: argparse.Namespace) -> int:
    from .outputs import artifact_dest

    artifact_dest(args.output, [args.spec])  # refuse a destination before compiling (save checks again)
    art, _ = _compile(args.spec, args.target, args)
    out = art.save(args.output)
    print(art.report(), end="")
    print(f"wrote {out}/ ({', '.join(sorted(p.name for p in out.iterdir()))})")
    return EXIT_OK


def _artifact_or_spec(path: str, target: str, args: argparse.Namespace, duration: float | None = None):
    """(artifact, its LoadedSpec or None for an artifact directory)."""
    from .artifact import is_artifact, open_artifact

    if is_artifact(path):
        if getattr(args, "pipeline", None) or getattr(args, "option", None):
            raise UsageError(f"{path} is a compiled artifact: --pipeline and --option apply when compiling a spec")
        return open_artifact(path), None
    if Path(path).is_dir():
        raise UsageError(f"{path} is a directory without manifest.json: not an nspec artifact")
    return _compile(path, target, args, duration)


def _overlays(specs: list[str], probes, params: dict, dt: float = 1.0, duration: float = 1.0) -> dict[str, str]:
    """``--overlay PROBE=REFERENCE`` flags as {probe: reference}, checked before running: the probe exists, and
    the reference is another probe or an expression of t (and the spec's params), finite and not NaN everywhere
    over the run's times (up to 10,000 of them, evenly spread)."""
    import numpy as np

    from .plots import check_reference, reference_values

    steps = max(int(round(duration / dt)), 1)
    times = np.linspace(dt, steps * dt, min(steps, 10_000))

    out = {}
    for text in specs or ():
        probe, sep, ref = text.partition("=")
        probe, ref = probe.strip(), ref.strip()
        if not sep or not ref:
            raise UsageError(f"--overlay '{text}': give PROBE=EXPRESSION (of t) or PROBE=OTHER_PROBE")
        if probe not in probes:
            from .diagnostics import did_you_mean

            hint = did_you_mean(probe, probes)
            raise UsageError(f"--overlay '{text}': no probe '{probe}'" + (f"; {hint}" if hint else "")
                             + f" (probes: {', '.join(probes) or 'none'})")
        size = probes[probe]["size"]
        if ref in probes:
            width = probes[ref]["size"]
        else:
            with np.errstate(all="ignore"):
                values = reference_values(ref, times, params)
            check_reference(values, ref)
            width = values.shape[1]
        if width not in (1, size):  # NS23x above and NS420 here come before the run
            from .outputs import fail

            raise fail("NS420", f"--overlay '{text}': the reference has {width} values per step; the probe "
                       f"{probe} has {size}", "give a reference with one value per step or one per probe dimension")
        out[probe] = ref
    return out


def _probe_figures(art, data, kinds, overlays: dict[str, str], fmt: str, names: dict[str, str], out) -> list:
    """One figure per probe and one per ``--overlay``, saved into the run folder ``out``."""
    from .outputs import file_name
    from .plots import overlay_figure, probe_figure, save

    common = {"spec": art.graph.name, "target": art.target}
    written = []
    for name, rel in names.items():
        if name not in data:
            continue
        k = kinds[name]
        t = data.get(f"{name}.t", data["t"])  # a probe with sample_every has its own times
        if name in overlays:
            ref = overlays[name]
            other = data[ref] if ref in kinds and ref in data else ref
            fig = overlay_figure(t, data[name], other, name, k["what"], synapse=k["synapse"],
                                 reference_label=ref, params=dict(art.graph.params), **common)
            written.append(out.write(file_name(name, f"_overlay.{fmt}"), lambda f: save(fig, f, fmt)))
        fig = probe_figure(t, data[name], name, k["what"], synapse=k["synapse"], **common)
        written.append(out.write(rel, lambda f: save(fig, f, fmt)))
    return written


RUN_FILES = ("probes.npz", "cost.json")  # what every network run may write beside its figures


def _learned_name(name: str | None) -> str | None:
    """The checked --save-learned file name (inside the run folder), or None; NS121 for what is not a name,
    NS120 for a file the run writes itself (probes.npz)."""
    if name is None:
        return None
    from .outputs import fail, file_name

    rel = file_name(name.removesuffix(".npz"), ".npz")
    if rel in RUN_FILES:
        raise fail("NS120", f"--save-learned {name}: the run writes {rel} itself, and one file never replaces another",
                   "give another name, e.g. --save-learned learned.npz")
    return rel


def _check_learns(rel: str | None, sim) -> None:
    """NS429 when --save-learned is given and nothing learns (NS427 when the target cannot read its weights)."""
    if rel is not None and not sim.learned():
        raise NSpecError([Diagnostic("NS429", "--save-learned: no connection of this network learns", notes=(
            "it saves the decoders of connections with 'learning: {rule: pes, ...}'",))])


def cmd_run(args: argparse.Namespace) -> int:
    import numpy as np

    from .budget import enforce_run
    from .outputs import check_run_dir, file_name, run_dir

    check_run_dir(args.output)
    art, ls = _artifact_or_spec(args.spec, args.target, args, args.duration)
    video = 240 * 320 * 3 * 30.0 if getattr(args, "video", False) else 0.0  # robots.loop.run's frames
    enforce_run(art, args.duration, budget_of(args), ls, video)
    kinds = art.io()["probes"]
    fmt = args.figure_format
    overlays = _overlays(args.overlay, kinds, dict(art.graph.params), art.graph.dt, args.duration)
    if overlays and art.robot is not None:
        raise UsageError("--overlay draws probes of a network run; a robot run draws its own figures "
                         "(trajectory, controls, vision, rover_figure)")
    if args.save_learned and art.robot is not None:
        raise UsageError("--save-learned saves a network run's learned decoders; a robot run does not save them")
    figures = {} if args.no_plots else {name: file_name(name, f".{fmt}") for name in kinds}  # checked before running
    learned = _learned_name(args.save_learned)
    if art.robot is not None:  # closed loop with MuJoCo
        from .commands.robot import run_robot

        return run_robot(art, args, run_dir(args.output))  # refused before running if not nspec's folder
    from .ir import Source

    host = [o.name for o in art.graph.of_type(Source) if o.source == "host"]
    if host:
        print(f"warning: host input(s) {', '.join(host)} stay at 0: `nspec run` has no values for them "
              "(give them from Python with sim.step({name: value}) or sim.run(duration, inputs={...}))",
              file=sys.stderr)
    sim = art.simulator()  # its options (a torch device) checked before anything is written
    sim.max_steps = budget_of(args).steps  # checked above: --max-steps may allow more than the default
    _check_learns(learned, sim)  # refused before running when there is nothing to save
    out = run_dir(args.output)  # refused before running if it holds files nspec did not write
    data = sim.run(args.duration, progress=not args.quiet)
    out.write("probes.npz", lambda f: np.savez(f, **data))
    arrays = sim.learned() if learned else {}
    saved = out.write(learned, lambda f: np.savez(f, **arrays)) if learned else None
    written = _probe_figures(art, data, kinds, overlays, fmt, figures, out)
    from .commands.cost import write_cost

    cost_files = write_cost(sim, out, fmt, not args.no_plots)
    print(f"ran {art.graph.name} on {art.target} for {args.duration:g} s ({len(data['t'])} steps)")
    rates = sim.layer_rates() if hasattr(sim, "layer_rates") else {}
    if rates:
        print("mean firing rate per layer: " + ", ".join(f"{k} {v:.1f} Hz" for k, v in rates.items()))
    print(f"wrote {out.root / 'probes.npz'}" + (f" and {len(written)} figure(s) ({fmt})" if written else ""))
    if saved is not None:
        print(f"wrote {saved}: the learned decoders of {', '.join(arrays)}")
    if cost_files:
        print("wrote " + ", ".join(str(p) for p in cost_files) + ": the chip's energy and time per step")
    if len(data) == 1:
        print("note: the spec has no probes, so nothing was recorded", file=sys.stderr)
    for name in (n for n in kinds if n in data and not len(data[n])):
        print(f"note: probe {name} recorded no samples: its sample_every is longer than the run of "
              f"{args.duration:g} s (its figure says so, and probes.npz holds it empty)", file=sys.stderr)
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from .artifact_manifest import regular_file

    directory = Path(args.artifact)
    if not os.path.lexists(directory / "report.txt") and os.path.lexists(directory / "cost.json"):
        return _report_cost(directory)
    if not os.path.lexists(directory / "report.txt"):
        raise UsageError(f"{args.artifact} is not an nspec artifact (no report.txt) nor a loihi run folder "
                         "(no cost.json)")
    path = regular_file(directory, "report.txt", 16 << 20)  # no links out of the artifact
    from . import files

    try:
        text = files.read_bytes(path, 16 << 20).decode("utf-8", errors="replace")  # never blocks on a FIFO
    except files.FileProblem as e:
        raise NSpecError([Diagnostic("NS302", e.message, notes=("compile the spec again",))]) from None
    # untrusted: a control character (a terminal escape) is shown as its code, never sent to the terminal
    print("".join(c if c.isprintable() or c in "\n\t" else f"\\x{ord(c):02x}" for c in text), end="")
    return EXIT_OK


def _report_cost(directory: Path) -> int:
    """A loihi run folder: its cost.json as the estimate's text."""
    from . import files
    from .artifact_manifest import regular_file
    from .commands.cost import cost_report

    path = regular_file(directory, "cost.json", 16 << 20, code="NS450", note="run the spec again")
    try:
        text, why = cost_report(files.read_bytes(path, 16 << 20).decode("utf-8", errors="replace"))
    except files.FileProblem as e:
        raise NSpecError([Diagnostic("NS450", e.message, notes=("run the spec again",))]) from None
    if text is None:
        raise NSpecError([Diagnostic("NS450", f"{path} is not a cost report nspec wrote: {why}",
                                     notes=("nspec run --target loihi writes cost.json into its run folder",))])
    print(text, end="")
    return EXIT_OK


def cmd_plot_tuning(args: argparse.Namespace) -> int:
    import numpy as np

    from . import ir
    from .nef import neurons
    from .plots import FORMATS, save, tuning_figure

    art, _ = _artifact_or_spec(args.spec, "cpu", args)
    ens = {e.name: e for e in art.graph.of_type(ir.Ensemble)}
    if args.ensemble not in ens:
        from .diagnostics import did_you_mean

        hint = did_you_mean(args.ensemble, ens)
        raise UsageError(f"no ensemble '{args.ensemble}'" + (f"; {hint}" if hint else "")
                         + f" (ensembles: {', '.join(ens) or 'none'})")
    e = ens[args.ensemble]
    x = np.linspace(-1.0, 1.0, 401)
    J = np.asarray(e.gain)[None, :] * x[:, None] + np.asarray(e.bias)[None, :]
    if e.represented == 1:
        J = np.asarray(e.gain)[None, :] * (x[:, None] * np.asarray(e.encoders)[:, 0]) + np.asarray(e.bias)
    rates = neurons.rates(e.neuron.kind, J, e.neuron.params(), art.graph.dt)
    from .outputs import FIGURE, file_name, refuse_inputs, write_file

    suffix = Path(args.output).suffix.lstrip(".") if args.output else ""
    fmt = args.figure_format or (suffix if suffix in FORMATS else "png")
    out = Path(args.output or file_name(args.ensemble, f"_tuning.{fmt}"))
    fig = tuning_figure(x * e.radius, rates, e.name, e.neuron.kind, spec=art.graph.name,
                        xlabel="x" if e.represented == 1 else "x along each neuron's encoder")
    refuse_inputs(out, [args.spec])
    write_file(out, lambda f: save(fig, f, fmt), replaces=FIGURE)
    print(f"wrote {out}")
    return EXIT_OK


class _Version(argparse.Action):
    """``--version``: the version is looked up only when asked for."""

    def __call__(self, parser, namespace, values, option_string=None):
        from . import __version__

        print(f"nspec {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nspec",
        description="Declarative neurorobotic systems: validate, compile and run nspec YAML specs.",
    )
    p.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    v = sub.add_parser("validate", help="check spec files and report every problem with its location",
                       description="Check spec files (paths or globs) and report every problem found.")
    v.add_argument("files", nargs="+", metavar="FILE", help="spec files or globs such as 'specs/**/*.yaml'")
    v.add_argument("--format", choices=("text", "json", "sarif", "github"), default="text", help="output format")
    add_root(v)
    budget_flags(v)
    v.set_defaults(func=cmd_validate)

    li = sub.add_parser("lint", help="predict accuracy and fit: warnings about specs that validate but may not work",
                        description="Validate, then run the lint rules (nspec lint --list-rules).")
    li.add_argument("files", nargs="*", metavar="FILE", help="spec files or globs")
    li.add_argument("--format", choices=("text", "json", "sarif", "github"), default="text")
    li.add_argument("--select", type=_codes, metavar="CODES", help="only these rules, e.g. W101,W108")
    li.add_argument("--ignore", type=_codes, metavar="CODES", help="skip these rules")
    li.add_argument("--max-rmse", type=number(), metavar="X", help="W101 threshold (default 0.05)")
    from .targets import TARGETS

    li.add_argument("--target", action="append", choices=sorted(TARGETS),
                    help="lint for this target too (repeatable), as if the spec configured it")
    li.add_argument("--list-rules", action="store_true", help="list the rules and exit")
    add_root(li)
    budget_flags(li)
    li.set_defaults(func=cmd_lint)

    s = sub.add_parser("schema", help="print the JSON Schema of the spec format (for editors and CI)",
                       description="Print the JSON Schema of the spec format.")
    s.add_argument("-o", "--output", metavar="FILE", help="write the schema to FILE instead of stdout")
    s.set_defaults(func=cmd_schema)

    def compile_flags(c: argparse.ArgumentParser) -> None:
        c.add_argument("--target", default="cpu", help="target to compile for (default: cpu)")
        c.add_argument("--no-cache", action="store_true", help="solve decoders again instead of using the cache")
        c.add_argument("--print-after-each", action="store_true", help="print the IR after every pass")
        c.add_argument("--time-passes", action="store_true", help="print how long each pass took")
        c.add_argument("--pipeline", type=_pass_list, metavar="PASSES",
                       help="run these passes (comma-separated, e.g. seed,fold_linear,nef_build) instead of the "
                            "target's pipeline: its passes in its order; only fold_linear and prune may be left out")
        c.add_argument("--option", action="append", type=_option, metavar="KEY=VALUE",
                       help="set a target option over the spec's targets: block, e.g. dtype=float32 (repeatable)")
        add_root(c)
        budget_flags(c, steps=c.prog.endswith(" run"))

    c = sub.add_parser("compile", help="compile a spec for a target into an artifact directory",
                       description="Check, lower and optimise a spec, and write an artifact directory.")
    c.add_argument("spec", metavar="SPEC")
    c.add_argument("-o", "--output", required=True, metavar="DIR", help="artifact directory to write")
    compile_flags(c)
    c.set_defaults(func=cmd_compile)

    r = sub.add_parser("run", help="run a spec or artifact and write its probes and plots",
                       description="Run a spec (compiled on the fly) or an artifact directory.")
    r.add_argument("spec", metavar="SPEC|DIR")
    r.add_argument("--duration", type=number(), default=1.0, help="simulated seconds (default 1)")
    r.add_argument("-o", "--output", default="out", metavar="DIR", help="where to write probes.npz and figures")
    r.add_argument("--no-plots", action="store_true", help="write probes.npz only")
    r.add_argument("--overlay", action="append", metavar="PROBE=REF",
                   help="also draw PROBE against REF, an expression of t (e.g. 'sin(2*pi*t)') or another probe; "
                        "repeatable")
    figure_flags(r)
    r.add_argument("--save-learned", metavar="NAME.npz",
                   help="also write every PES-learned connection's final decoders into the output folder, by "
                        "connection name (a connection's 'decoders: {file, key}' starts from them)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--video", action="store_true", help="robot specs: an mp4 of the tracking camera")
    r.add_argument("--video-camera", metavar="CAMERA", help="robot specs: the camera to film (default: track)")
    r.add_argument("--seed", type=number(int, 0, strict=False),
                   help="robot specs: seed of the task (default: the spec's)")
    compile_flags(r)
    r.set_defaults(func=cmd_run)

    rep = sub.add_parser("report", help="print an artifact's report, or a loihi run's cost estimate, again")
    rep.add_argument("artifact", metavar="DIR")
    rep.set_defaults(func=cmd_report)

    pl = sub.add_parser("plot", help="draw figures of a spec or artifact")
    plots = pl.add_subparsers(dest="plot", metavar="PLOT")
    plots.required = True
    t = plots.add_parser("tuning", help="tuning curves of an ensemble's neurons")
    t.add_argument("spec", metavar="SPEC|DIR")
    t.add_argument("ensemble", metavar="ENSEMBLE")
    t.add_argument("-o", "--output", metavar="FILE", help="default ENSEMBLE_tuning.png (or .svg, .pdf)")
    figure_flags(t, default=None)
    add_root(t)
    t.set_defaults(func=cmd_plot_tuning)

    for module in COMMAND_MODULES:  # commands that live beside their feature
        try:
            importlib.import_module(module).register(sub)
        except ImportError:  # an optional feature whose extra is not installed
            continue
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        import numpy as np

        with np.errstate(all="ignore"):  # nspec reports non-finite values itself, at their source
            return args.func(args)
    except UsageError as e:
        parser.error(str(e))  # exits 2
    except NSpecError as e:
        print(render_text(e.diagnostics, e.sources, color=sys.stderr.isatty()), file=sys.stderr)
        return EXIT_FINDINGS
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`nspec schema | head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as e:  # the machine, not nspec: a missing folder, no permission, a full disk
        where = f"{e.filename}: " if e.filename else ""
        print(f"nspec: error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_FINDINGS
    except MemoryError:
        print("nspec: out of memory: the spec or its inputs need more memory than this machine has; "
              "make the model smaller", file=sys.stderr)
        return EXIT_FINDINGS
    except Exception as e:  # noqa: BLE001 - the last resort: never a traceback for a user
        return _internal_error(e)
    return EXIT_OK


def _internal_error(e: Exception) -> int:
    """One line for an unexpected exception (a bug); the traceback only with NSPEC_DEBUG=1."""
    if os.environ.get("NSPEC_DEBUG") == "1":
        import traceback

        traceback.print_exc()
    message = " ".join(str(e).split())[:300]
    print(f"nspec: internal error: {type(e).__name__}: {message} "
          "(a bug in nspec; please report it with the command and the spec)", file=sys.stderr)
    return EXIT_INTERNAL


def program() -> None:
    """The ``nspec`` command: :func:`main`, then an exit that skips Python's last garbage collection.

    Everything a command writes is written and closed when main returns; what is left is the
    interpreter's teardown, whose collection walks every object numba's typing registries and
    pydantic's models made (0.3-0.4 s after a simulator ran, on this project's machines). Frozen
    objects are left to the operating system; atexit handlers still run."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    program()
