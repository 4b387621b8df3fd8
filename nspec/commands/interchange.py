"""``nspec import`` and ``nspec export``: the command line of nspec.interchange (argument parsing and output only)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import add_root, budget_flags, number
from ..diagnostics import UsageError

IMPORTERS = {".onnx": "onnx", ".keras": "keras", ".nir": "nir", ".h5": "nir", ".hdf5": "nir"}


def read_stack(path: str, max_memory: str | None = None):
    """The ImportedStack of a model file, by its suffix, within the memory budget (``max_memory``)."""
    import importlib

    kind = IMPORTERS.get(Path(path).suffix.lower())
    if kind is None:
        raise UsageError(f"{path}: nspec imports {', '.join(sorted(IMPORTERS))} files")
    module = importlib.import_module(f"nspec.interchange.{kind}_import")
    return getattr(module, f"import_{kind}")(path, max_memory)


def cmd_import(args: argparse.Namespace) -> int:
    from ..interchange.stack import add_to_spec, write_spec

    if (args.output is None) == (args.into is None):
        raise UsageError("give either -o SPEC (a new spec) or --into SPEC (add the stack to a spec)")
    neuron = {"type": args.neuron}
    imp = read_stack(args.model, args.max_memory)
    if args.dt is not None:
        imp.dt = args.dt
    if imp.warnings:
        import sys

        from ..diagnostics import render_text

        print(render_text(imp.warnings, {}, color=sys.stderr.isatty()), file=sys.stderr)
    if args.into:
        spec, weights = add_to_spec(imp, args.into, args.layers, neuron, args.scale_firing_rates,
                                    input_ref=args.input, weights=args.weights, root=args.root)
    else:
        spec, weights = write_spec(imp, args.output, args.layers, neuron, args.scale_firing_rates,
                                   weights=args.weights, root=args.root)
    print(f"wrote {spec} (layers.{args.layers}: {len(imp.layers)} layers) and {weights}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from ..diagnostics import render_text
    from ..interchange.nir_export import export_nir
    import sys

    out, warnings = export_nir(args.spec, args.output, root=args.root)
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
    i.add_argument("--scale-firing-rates", type=number(), default=1.0, metavar="S",
                   help="the stack's scale_firing_rates (default 1)")
    i.add_argument("--dt", type=number(), metavar="SECONDS", help="the new spec's dt (-o; default: the one an nspec "
                                                                "NIR file records, else 0.001)")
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
    add_root(e)
    e.set_defaults(func=cmd_export)
