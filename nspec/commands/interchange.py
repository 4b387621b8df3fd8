"""``nspec import`` and ``nspec export``: the command line of nspec.interchange (argument parsing and output only)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import add_root, budget_flags, number
from ..diagnostics import UsageError

DIALECT_NAMES = ("nspec", "nir", "snntorch", "norse")  # nspec.interchange.nir_dialects.DIALECTS, kept light here
IMPORTERS = {".onnx": "onnx", ".keras": "keras", ".nir": "nir", ".h5": "nir", ".hdf5": "nir"}


def read_stack(path: str, max_memory: str | None = None, dialect: str | None = None, dt: float | None = None):
    """The ImportedStack of a model file, by its suffix, within the memory budget (``max_memory``); NIR: in
    ``dialect``, for a spec of step ``dt``."""
    import importlib

    kind = IMPORTERS.get(Path(path).suffix.lower())
    if kind is None:
        raise UsageError(f"{path}: nspec imports {', '.join(sorted(IMPORTERS))} files")
    if dialect is not None and kind != "nir":
        raise UsageError(f"{path}: --dialect is for NIR files")
    module = importlib.import_module(f"nspec.interchange.{kind}_import")
    if kind == "nir":
        return module.import_nir(path, max_memory, dialect=dialect, run_dt=dt)
    return getattr(module, f"import_{kind}")(path, max_memory)


def cmd_import(args: argparse.Namespace) -> int:
    from ..interchange.stack import add_to_spec, write_spec

    if (args.output is None) == (args.into is None):
        raise UsageError("give either -o SPEC (a new spec) or --into SPEC (add the stack to a spec)")
    neuron = {"type": args.neuron}
    imp = read_stack(args.model, args.max_memory, args.dialect, args.dt)
    scale = args.scale_firing_rates
    if args.calibrate is not None:
        if scale is not None:
            raise UsageError("give either --scale-firing-rates S or --calibrate DATA.npz, not both")
        scale, imp.scale_firing_rates = calibrate_form(args), None
    elif scale is None:
        scale = 1.0
    if args.dt is not None:
        imp.dt = args.dt
    if imp.warnings:
        import sys

        from ..diagnostics import render_text

        print(render_text(imp.warnings, {}, color=sys.stderr.isatty()), file=sys.stderr)
    if hasattr(imp, "low"):  # a whole graph (NIR): a spec of its own
        if args.into:
            raise UsageError(f"{args.model} is a graph, not one chain of layers: import it with -o SPEC")
        if args.calibrate is not None:
            raise UsageError(f"{args.model} is a graph, not one chain of layers: --calibrate calibrates one stack")
        spec, weights = imp.write(args.output, neuron)
    elif args.into:
        spec, weights = add_to_spec(imp, args.into, args.layers, neuron, scale,
                                    input_ref=args.input, weights=args.weights, root=args.root)
    else:
        spec, weights = write_spec(imp, args.output, args.layers, neuron, scale,
                                   weights=args.weights, root=args.root, targets=input_range(args))
    what = (f"{len(imp.low.stacks)} layer stacks" if hasattr(imp, "low")
            else f"layers.{args.layers}: {len(imp.layers)} layers")
    print(f"wrote {spec} ({what}) and {weights}")
    return 0


def input_range(args: argparse.Namespace) -> dict | None:
    """With --calibrate, the loihi target's ``layer_input_range`` from the samples' largest |x| (when over the
    default 1): the chip takes a stack's input as on/off spikes of values clipped to that range."""
    if args.calibrate is None:
        return None
    import numpy as np

    try:
        with np.load(args.calibrate, allow_pickle=False) as f:
            x = np.asarray(f[args.calibrate_key], float)
    except (OSError, KeyError, ValueError) as e:
        raise UsageError(f"--calibrate {args.calibrate}: cannot read its array '{args.calibrate_key}' ({e})") from None
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise UsageError(f"--calibrate {args.calibrate}: '{args.calibrate_key}' is empty or not finite")
    r = float(np.max(np.abs(x)))
    return {"loihi": {"layer_input_range": r}} if r > 1 else None


def calibrate_form(args: argparse.Namespace) -> dict:
    """``{calibrate: {file, key}}`` for the new spec: the data file named relative to the spec's folder."""
    import os

    spec = Path(args.output or args.into).resolve()
    rel = Path(os.path.relpath(Path(args.calibrate).resolve(), spec.parent)).as_posix()
    c = {"file": rel, "key": args.calibrate_key}
    if args.calibrate_rate is not None:
        c["rate"] = args.calibrate_rate
    return {"calibrate": c}


def cmd_export(args: argparse.Namespace) -> int:
    from ..diagnostics import render_text
    from ..interchange.nir_export import export_nir
    import sys

    out, warnings = export_nir(args.spec, args.output, root=args.root, reader=args.reader)
    if warnings:
        print(render_text(warnings, {}, color=sys.stderr.isatty()), file=sys.stderr)
    print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    i = subparsers.add_parser("import", help="import a trained model (ONNX, Keras .keras, NIR) as a layer stack",
                              description="Read an ONNX, Keras 3 (.keras) or NIR model as data and write a spec "
                                          "with its layer stack (-o), or add the stack to a spec (--into), with "
                                          "its weights file beside the spec.")
    i.add_argument("model", metavar="FILE", help="model.onnx, model.keras or model.nir")
    i.add_argument("-o", "--output", metavar="SPEC.yaml", help="write a new spec")
    i.add_argument("--into", metavar="SPEC.yaml", help="add the stack to this spec's layers: (edited in place)")
    i.add_argument("--layers", default="net", metavar="NAME", help="the stack's name (default: net)")
    i.add_argument("--input", metavar="SOURCE", help="the stack's input in --into's spec (default: the one "
                                                     "input or sensor of the model's input size)")
    i.add_argument("--weights", metavar="FILE.npz", help="weights file name, beside the spec "
                                                         "(default: NAME.npz, or SPEC_NAME.npz with -o)")
    i.add_argument("--neuron", default="relu", help="the stack's neuron for the model's ReLUs (default relu, "
                                                    "rate; spiking_relu or loihi_spiking_relu to run spiking)")
    i.add_argument("--scale-firing-rates", type=number(), default=None, metavar="S",
                   help="the stack's scale_firing_rates (default 1)")
    i.add_argument("--calibrate", metavar="DATA.npz", help="choose each layer's scale_firing_rates from these "
                   "samples of the model's input (written as scale_firing_rates: {calibrate: ...}, resolved at "
                   "compile time; docs/calibration.md)")
    i.add_argument("--calibrate-key", default="x", metavar="KEY", help="the samples' array in DATA.npz (default x)")
    i.add_argument("--calibrate-rate", type=number(), metavar="HZ",
                   help="the rate the 99.9th percentile activation of each layer fires at (default 0.4 / dt)")
    i.add_argument("--dt", type=number(), metavar="SECONDS", help="the new spec's dt (-o; default: the one an nspec "
                                                                "NIR file records, else 0.001)")
    i.add_argument("--dialect", choices=DIALECT_NAMES, help="read a NIR file in this writer's conventions (default: "
                                                            "recognised from the file, and said in a note)")
    add_root(i)
    budget_flags(i)
    i.set_defaults(func=cmd_import)

    e = subparsers.add_parser("export", help="export a spec as a NIR graph",
                              description="Write a spec's network as a NIR graph (HDF5). What NIR cannot express "
                                          "(PES, host nodes, robot I/O) is reported (NS465) and becomes the "
                                          "graph's inputs and outputs.")
    e.add_argument("spec", metavar="SPEC")
    e.add_argument("--format", choices=("nir",), default="nir")
    e.add_argument("-o", "--output", required=True, metavar="FILE.nir")
    e.add_argument("--for", dest="reader", choices=DIALECT_NAMES[1:], default="nir",
                   help="write what this reader reads (default nir: NIR as specified; snntorch, norse: their "
                        "conventions, NS465 for what they cannot read)")
    add_root(e)
    e.set_defaults(func=cmd_export)
