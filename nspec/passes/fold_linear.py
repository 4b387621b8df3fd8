"""Linear folding: remove pass-through and sum nodes by composing the linear maps around them.

Requires: a verified graph before the NEF build (connections carry functions
and transforms, not decoders). Ensures: no passthrough or sum node remains
whose inputs and outputs can be composed. A node N with linear map L
(identity, or a row of ones for sum) is removed when nothing but connections
reads it and no connection out of it has a function, learns or goes into
neuron currents (``to: b.neurons``); each pair
(c_in into N, c_out out of N) becomes one connection

    pre --f_in--> T = T_out . S_out . L . P_in . T_in --> post

where P_in places c_in's values at its indices of N's input and S_out selects
c_out's indices of N's output. At most one of the pair may have a synapse
(two lowpass filters in series are not one filter); the folded connection
keeps it. Outputs are unchanged up to floating-point rounding.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..ir import PES, Connection, Graph, Node, Probe, frozen_array


def _matrix(c: Connection) -> np.ndarray:
    out = len(c.post_index) if c.post_index is not None else c.post_size
    return np.asarray(c.transform) if c.transform is not None else np.eye(out, c.mid_size)


def _place(c: Connection) -> np.ndarray:
    """(post_size, len(post_index)) matrix putting c's output at its indices."""
    idx = c.post_index if c.post_index is not None else range(c.post_size)
    P = np.zeros((c.post_size, len(idx)))
    P[list(idx), np.arange(len(idx))] = 1.0
    return P


def _select(c: Connection, size: int) -> np.ndarray:
    idx = c.pre_index if c.pre_index is not None else range(size)
    S = np.zeros((len(idx), size))
    S[np.arange(len(idx)), list(idx)] = 1.0
    return S


def _node_map(n: Node) -> np.ndarray:
    return np.ones((1, n.size_in)) if n.node == "sum" else np.eye(n.size_in)


def _foldable(n: Node, ins: list[Connection], outs: list[Connection], other_readers: bool) -> bool:
    if n.node not in ("passthrough", "sum") or other_readers or not ins or not outs:
        return False
    if any(c.learned or c.function is not None or c.solver.weights or c.post_neurons for c in outs):
        return False
    if any(c.learned for c in ins):
        return False
    return all(a.synapse is None or b.synapse is None for a in ins for b in outs)


def _fixed_readers(graph: Graph) -> tuple[set[str], set[str]]:
    """Signals read by ops other than connections (and PES error signals), and signals probes read.

    Folding removes only nodes and connections and adds connections, so these stay true
    for the whole pass (a removed node read only its own input).
    """
    others = {s for o in graph.ops if not isinstance(o, Connection) for s in o.reads}
    others |= {o.error for o in graph.ops if isinstance(o, PES)}
    probed = {s for o in graph.ops if isinstance(o, Probe) for s in o.reads}
    return others, probed


def _compose(n: Node, ins: list[Connection], outs: list[Connection]) -> list[Connection]:
    """The connections that replace node n: one per (c_in, c_out) pair."""
    L = _node_map(n)
    new = []
    for b in outs:
        for a in ins:
            T = _matrix(b) @ _select(b, n.size_out) @ L @ _place(a) @ _matrix(a)
            new.append(dataclasses.replace(
                a, name=f"{a.name}+{b.name}", post=b.post, post_size=b.post_size, post_index=b.post_index,
                transform=frozen_array(T), synapse=a.synapse if a.synapse is not None else b.synapse,
                loc=b.loc, path=b.path))
    return new


class _Wiring:
    """The ops by name (in graph order) and the connections into and out of each object, kept up to date."""

    def __init__(self, graph: Graph):
        self.ops = {o.name: o for o in graph.ops}
        self.into: dict[str, dict[str, Connection]] = {}
        self.out_of: dict[str, dict[str, Connection]] = {}
        for o in graph.ops:
            if isinstance(o, Connection):
                self.add(o)

    def add(self, c: Connection) -> None:
        self.ops[c.name] = c
        self.into.setdefault(c.post, {})[c.name] = c
        self.out_of.setdefault(c.pre, {})[c.name] = c

    def remove(self, o) -> None:
        del self.ops[o.name]
        if isinstance(o, Connection):
            del self.into[o.post][o.name]
            del self.out_of[o.pre][o.name]


def run(graph: Graph, ctx) -> Graph:
    """Fold the first foldable node (in graph order), again and again, until none is left."""
    other_reads, probed = _fixed_readers(graph)
    w = _Wiring(graph)
    nodes = graph.of_type(Node)
    dropped: set[str] = set()
    while True:
        for n in nodes:
            if n.name not in w.ops:
                continue
            ins, outs = list(w.into.get(n.name, {}).values()), list(w.out_of.get(n.name, {}).values())
            if _foldable(n, ins, outs, n.name in other_reads or f"{n.name}.in" in probed):
                break
        else:
            break
        for o in dict.fromkeys((n, *ins, *outs)):  # a self-loop is in both lists
            w.remove(o)
        for c in _compose(n, ins, outs):
            w.add(c)
        dropped |= {f"{n.name}.in", n.name}
    if not dropped:
        return graph
    return dataclasses.replace(graph, ops=tuple(w.ops.values()),
                               signals=tuple(s for s in graph.signals if s.name not in dropped))
