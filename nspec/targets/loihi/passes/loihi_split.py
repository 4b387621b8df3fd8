"""Placement: what runs on the chip and what on the host, with the hardware profile, in a new chip IR.

Requires: a pruned graph (pass ``prune``). Ensures: ``meta["loihi.chip"]`` is a
new :class:`..chip.Chip` holding the checked hardware profile (read once, here,
from ``ctx.options.profile``, relative to the spec's folder) and the partition
of :mod:`..split`: every ensemble the chip can run on the chip unless
``ctx.options.on_host`` names it. Each object that could have been on the chip
and runs on the host is an info diagnostic NS440 in ``ctx.notes`` (at its spec
line, with the reason); with ``ctx.options.strict`` an automatic move is an
error, NS441. A name in ``on_host`` that is no ensemble, layer stack or layer
(``stack.layerI``) of the spec is NS442. A partition with nothing on the chip is a warning NS443 (an error
with ``strict``). Runs before the capability pass, which
checks what the host runs against the host's tables (``Capabilities.placement``).
"""

from __future__ import annotations

from ....diagnostics import Collector, Diagnostic, NSpecError, Severity, did_you_mean
from ....ir import Graph
from .. import chip as chips
from .. import profile as profiles
from ..split import object_names, partition


def _loc(graph: Graph, m: chips.OnHost):
    ops = graph.by_name()
    o = ops.get(m.name.removesuffix(".projection"))
    if o is None and m.what == "layer":  # stack.layerI: that layer's line
        stack, _, i = m.name.rpartition(".layer")
        o = next((x for x in graph.ops if getattr(x, "stack", "") == stack and str(getattr(x, "layer", "")) == i
                  and x.loc is not None), None)
    if o is None:  # a layer stack: its first layer's line
        o = next((x for x in graph.ops if getattr(x, "stack", "") == m.name and x.loc is not None), None)
    return o.loc if o is not None else None


def run(graph: Graph, ctx) -> Graph:
    loc = ctx.locate(("targets", "loihi", "profile")) if ctx.locate else None
    prof = profiles.load(ctx.options.profile, graph.meta_dict().get("spec"), ctx.root, loc)
    on_host = tuple(ctx.options.on_host)
    known = object_names(graph)
    out = Collector()
    for i, name in enumerate(on_host):
        if name not in known:
            hint = did_you_mean(name, sorted(known))
            where = ctx.locate(("targets", "loihi", "on_host", i)) if ctx.locate else None
            out.add("NS442", f"targets.loihi.on_host names '{name}', which is no ensemble, layer stack or layer"
                    + (f"; {hint}" if hint else ""), where, f"targets.loihi.on_host[{i}]",
                    ["name an ensemble ('steer'), a layer stack ('vision') or one of its layers ('vision.layer0', "
                     "counting from 0)"])
    if out.diagnostics:
        raise NSpecError(out.diagnostics, ctx.source)
    split = partition(graph, on_host, prof.capacity["input_axons"])
    for m in split.moved:
        where = _loc(graph, m)
        if ctx.options.strict and not m.forced:
            out.add("NS441", f"{m.path}: the chip cannot run {_what(m)}: {m.reason}", where, m.path,
                    ["strict: true places nothing on the host automatically; name it in targets: loihi: on_host, "
                     "change it so the chip can run it, or drop strict"])
        else:
            ctx.notes.append(Diagnostic("NS440", f"{m.path}: {_what(m)} runs on the host: {m.reason}", where, m.path,
                                        severity=Severity.NOTE))
    _nothing_on_chip(graph, split, ctx, out)
    if out.diagnostics:
        raise NSpecError(out.diagnostics, ctx.source)
    return chips.put(graph, chips.Chip(dt=graph.dt, passes=(), profile=prof.name,
                                       profile_data=chips.profile_json(prof), partition=split), "loihi_split")


def _nothing_on_chip(graph: Graph, split: chips.Partition, ctx, out: Collector) -> None:
    """NS443 when the partition leaves the chip empty: a warning, an error with strict (unless NS441s already
    refuse the compile)."""
    if split.chip or split.layers or out.has_errors:
        return
    moved = [m.name for m in split.moved if m.what != "projection"]
    msg = ("nothing of the spec runs on the chip: " + (f"{', '.join(moved[:4])}{' and others' if len(moved) > 4 else ''}"
                                                        " run on the host (the NS440 notes say why)" if moved else
                                                        "it has no ensemble or layer stack the chip could run"))
    where = ctx.locate(("targets", "loihi")) if ctx.locate else None
    notes = ["the loihi target then runs the whole spec on its host (the cpu engine); compile for cpu, or change "
             "what the notes name so the chip can run it"]
    if ctx.options.strict:
        out.add("NS443", msg, where, "targets.loihi", notes)
    else:
        ctx.notes.append(Diagnostic("NS443", msg, where, "targets.loihi", severity=Severity.WARNING,
                                    notes=tuple(notes)))


def _what(m: chips.OnHost) -> str:
    return {"ensemble": f"ensemble '{m.name}'", "layers": f"layer stack '{m.name}'", "layer": f"layer '{m.name}'",
            "projection": f"the input projection of '{m.name.removesuffix('.projection')}'"}[m.what]
