"""Dead-node pruning: drop what no output depends on.

Requires: a verified graph. Ensures: every remaining ensemble, node and
connection feeds, through some chain, a probe or an output or actuator sink.
Sources and output/actuator sinks are kept: they are the artifact's interface.
A learned connection keeps its PES op, and the PES op what it reads. A
connection keeps the object it delivers to (a probe of an ensemble's input
keeps the ensemble), so no connection points at a pruned object.
"""

from __future__ import annotations

import dataclasses

from ..ir import PES, Connection, Graph, Probe, Sink, Source


def run(graph: Graph, ctx) -> Graph:
    writers: dict[str, list] = {}
    for o in graph.ops:
        for s in o.writes + o.updates:  # a probe of an ensemble's state keeps the ensemble
            writers.setdefault(s, []).append(o)
    for o in graph.of_type(Sink):  # a sink goes with its input: kept when that is read
        writers.setdefault(f"{o.name}.in", []).append(o)
    rules = {o.connection: o for o in graph.ops if isinstance(o, PES)}
    by_name = {o.name: o for o in graph.ops}
    todo = [o for o in graph.ops if isinstance(o, (Probe, Source)) or (isinstance(o, Sink) and o.sink in
                                                                         ("output", "actuator"))]
    keep: set[str] = set()
    while todo:
        o = todo.pop()
        if o.name in keep:
            continue
        keep.add(o.name)
        for s in o.reads:
            todo.extend(writers.get(s, ()))
        if isinstance(o, Connection):
            todo.extend(x for x in (rules.get(o.name), by_name.get(o.post)) if x is not None)
    ops = tuple(o for o in graph.ops if o.name in keep)
    used = {s for o in ops for s in o.reads + o.writes + o.updates}
    return dataclasses.replace(graph, ops=ops, signals=tuple(s for s in graph.signals if s.name in used))
