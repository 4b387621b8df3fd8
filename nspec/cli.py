"""The ``nspec`` command line: argument parsing, output formats and exit codes.

Exit codes: 0 ok, 1 findings (errors in a spec, a failed run), 2 usage error.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from pathlib import Path

from . import __version__
from .diagnostics import Diagnostic, NSpecError, render_json, render_sarif, render_text

EXIT_OK, EXIT_FINDINGS, EXIT_USAGE = 0, 1, 2


def _expand(patterns: list[str]) -> list[str]:
    """Shell-style globs for shells that do not expand them (and for CI configs)."""
    files: list[str] = []
    for pat in patterns:
        hits = sorted(glob.glob(pat, recursive=True)) if glob.has_magic(pat) else [pat]
        if not hits:
            raise UsageError(f"no files match '{pat}'")
        files.extend(hits)
    return files


class UsageError(Exception):
    pass


def _emit(diags: list[Diagnostic], fmt: str, files: list[str], sources: dict[str, str]) -> None:
    if fmt == "json":
        print(render_json(diags, files))
    elif fmt == "sarif":
        print(render_sarif(diags, __version__))
    elif diags:
        print(render_text(diags, sources, color=sys.stdout.isatty() and not os.environ.get("NO_COLOR")))


def cmd_validate(args: argparse.Namespace) -> int:
    from .schema import check
    from .schema.loader import load_file

    files = _expand(args.files)
    diags: list[Diagnostic] = []
    sources: dict[str, str] = {}
    for f in files:
        try:
            loaded = load_file(f)
        except NSpecError as e:
            diags.extend(e.diagnostics)
            continue
        sources[f] = loaded.text
        diags.extend(check(loaded)[1])
    _emit(diags, args.format, files, sources)
    errors = sum(d.is_error for d in diags)
    if args.format == "text":
        bad = len({d.loc.file for d in diags if d.is_error and d.loc})
        summary = f"{len(files)} file(s) checked: " + (f"{errors} error(s) in {bad} file(s)" if errors else "all valid")
        print(summary, file=sys.stderr if errors else sys.stdout)
    return EXIT_FINDINGS if errors else EXIT_OK


def cmd_schema(args: argparse.Namespace) -> int:
    from .schema.models import json_schema

    text = json.dumps(json_schema(), indent=2)
    if args.output:
        Path(args.output).write_text(text + "\n", encoding="utf-8")
        print(f"wrote {args.output}")
    else:
        print(text)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nspec",
        description="Declarative neurorobotic systems: validate, compile and run nspec YAML specs.",
    )
    p.add_argument("--version", action="version", version=f"nspec {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    v = sub.add_parser("validate", help="check spec files and report every problem with its location",
                       description="Check spec files (paths or globs) and report every problem found.")
    v.add_argument("files", nargs="+", metavar="FILE", help="spec files or globs such as 'specs/**/*.yaml'")
    v.add_argument("--format", choices=("text", "json", "sarif"), default="text", help="output format")
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("schema", help="print the JSON Schema of the spec format (for editors and CI)",
                       description="Print the JSON Schema of the spec format.")
    s.add_argument("-o", "--output", metavar="FILE", help="write the schema to FILE instead of stdout")
    s.set_defaults(func=cmd_schema)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as e:
        parser.error(str(e))  # exits 2
    except NSpecError as e:
        print(render_text(e.diagnostics, e.sources, color=sys.stderr.isatty()), file=sys.stderr)
        return EXIT_FINDINGS
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
