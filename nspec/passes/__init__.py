"""Passes over the IR and the driver that runs them.

A pass is a module with ``run(graph, ctx) -> graph``; it is pure, states what
it Requires and Ensures in its docstring, and takes its options from ``ctx``.
The driver verifies the graph after every pass and names the pass that broke
it. Pipelines are plain lists in each target's ``pipeline()``.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ..diagnostics import Diagnostic, NSpecError
from ..ir import Graph
from ..ir.verify import VerifyError, verify

# name -> module (imported on first use)
PASSES = {
    "seed": "nspec.passes.seed",
    "fold_linear": "nspec.passes.fold_linear",
    "prune": "nspec.passes.prune",
    "nef_build": "nspec.passes.nef_build",
    "loihi_neurons": "nspec.targets.loihi.passes.loihi_neurons",
    "loihi_split": "nspec.targets.loihi.passes.loihi_split",
    "loihi_groups": "nspec.targets.loihi.passes.loihi_groups",
    "loihi_blocks": "nspec.targets.loihi.passes.loihi_blocks",
    "loihi_quantise": "nspec.targets.loihi.passes.loihi_quantise",
    "loihi_allocate": "nspec.targets.loihi.passes.loihi_allocate",
}

# graph.meta key -> "module:function" verifying a target's typed tables there (run when the key is present)
META_VERIFIERS = {
    "loihi.chip": "nspec.targets.loihi.verify:verify_chip",
}


@dataclass(frozen=True)
class Context:
    """What passes may consult: the target's capabilities and options, and the decoder cache."""

    target: str = "cpu"
    capabilities: Any = None
    options: dict[str, Any] = field(default_factory=dict)
    cache: Any = None  # nspec.nef.cache.DecoderCache or None
    source: dict[str, str] = field(default_factory=dict)  # file -> text, for diagnostics
    root: Any = None  # the spec's project root (a Path): files it names must lie inside
    locate: Any = None  # spec path tuple -> SourceLoc, for diagnostics about spec fields


@dataclass
class PassLog:
    """Timings, warnings (e.g. an unusable decoder cache) and, when asked, the graph text after every pass."""

    timings: list[tuple[str, float]] = field(default_factory=list)
    dumps: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[Diagnostic] = field(default_factory=list)


def get(name: str) -> Callable[[Graph, Context], Graph]:
    if name not in PASSES:
        raise KeyError(f"unknown pass '{name}'; known: {', '.join(PASSES)}")
    return importlib.import_module(PASSES[name]).run


def run_pipeline(graph: Graph, names: list[str], ctx: Context, *, print_after_each: bool = False,
                 log: PassLog | None = None) -> Graph:
    from ..ir.printer import format_graph

    log = log if log is not None else PassLog()
    _verify(graph, "lowering", ctx)
    for name in names:
        t0 = time.perf_counter()
        graph = get(name)(graph, ctx)
        log.timings.append((name, time.perf_counter() - t0))
        _verify(graph, name, ctx)
        if print_after_each:
            log.dumps.append((name, format_graph(graph)))
    return graph


def _verify(graph: Graph, after: str, ctx: Context) -> None:
    try:
        verify(graph)
    except VerifyError as e:
        raise NSpecError([Diagnostic("NS300", f"the IR is invalid after pass '{after}': {e}")], ctx.source) from e
    for key, where in META_VERIFIERS.items():
        if key in graph.meta_dict():
            module, _, fn = where.partition(":")
            try:
                getattr(importlib.import_module(module), fn)(graph)
            except ValueError as e:
                raise NSpecError([Diagnostic("NS300", f"the {key} tables are invalid after pass '{after}': {e}")],
                                 ctx.source) from e
