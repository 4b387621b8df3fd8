"""The IR verifier, run after lowering and after every pass.

Checks: unique op names; every signal read or written is declared with a size;
every read signal has a writer (or is a source's output); array shapes agree
with the sizes they connect; no same-step cycle.
"""

from __future__ import annotations

import numpy as np

from .connection import Connection
from .core import Graph
from .ensemble import Ensemble
from .learning import PES


class VerifyError(Exception):
    pass


def _select(index, size: int) -> int:
    return size if index is None else len(index)


def verify(g: Graph) -> None:
    names = [o.name for o in g.ops]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise VerifyError(f"duplicate op names: {sorted(dup)}")
    sizes = g.signal_sizes()
    written = {s for o in g.ops for s in o.writes}
    for o in g.ops:
        for s in o.reads + o.writes:
            if s not in sizes:
                raise VerifyError(f"{o.name} touches undeclared signal {s}")
        if isinstance(o, Connection):
            _check_connection(o, g)
        if isinstance(o, Ensemble) and o.gain is not None:
            for arr, shape in ((o.gain, (o.n_neurons,)), (o.bias, (o.n_neurons,)),
                               (o.encoders, (o.n_neurons, o.represented))):
                if arr is None or arr.shape != shape:
                    raise VerifyError(f"{o.name}: built arrays have the wrong shape")
        if isinstance(o, PES):
            conn = g.by_name().get(o.connection)
            if not isinstance(conn, Connection) or not conn.learned:
                raise VerifyError(f"{o.name} learns '{o.connection}', which is not a learned connection")
    for o in g.ops:
        for s in o.reads:
            if s not in written and not s.endswith((".in", ".J", ".state")):
                raise VerifyError(f"{o.name} reads {s}, which nothing writes")
    _check_acyclic(g)


def _check_connection(c: Connection, g: Graph) -> None:
    mid = c.mid_size
    out = _select(c.post_index, c.post_size)
    if c.function is None and c.decoders is None and mid != _select(c.pre_index, c.pre_size):
        raise VerifyError(f"{c.name}: mid_size {mid} without a function")
    if c.decoders is not None and c.decoders.shape[0] != mid:
        raise VerifyError(f"{c.name}: decoders {c.decoders.shape} do not give {mid} values")
    if c.transform is not None:
        if c.transform.ndim != 2 or c.transform.shape != (out, mid):
            raise VerifyError(f"{c.name}: transform {c.transform.shape} does not map {mid} -> {out}")
    elif mid != out:
        raise VerifyError(f"{c.name}: {mid} values into {out}")
    if c.weights is not None and not np.all(np.isfinite(c.weights)):
        raise VerifyError(f"{c.name}: weights are not finite")


def same_step_edges(g: Graph) -> dict[str, set[str]]:
    """Op -> ops that must run after it within a step (a writer before its same-step readers)."""
    readers: dict[str, set[str]] = {}
    for o in g.ops:
        for s in o.reads:
            readers.setdefault(s, set()).add(o.name)
    edges: dict[str, set[str]] = {}
    for o in g.ops:
        if isinstance(o, Connection) and o.synapse is not None:
            continue  # delivers last step's filtered value: no same-step edge
        for s in o.writes:
            edges.setdefault(o.name, set()).update(readers.get(s, ()))
    return edges


def _check_acyclic(g: Graph) -> None:
    edges = same_step_edges(g)
    state: dict[str, int] = {}  # 1 on the path, 2 done
    for o in g.ops:  # depth-first with an explicit stack: same-step chains may be thousands long
        if o.name in state:
            continue
        state[o.name] = 1
        path, todo = [o.name], [iter(edges.get(o.name, ()))]
        while todo:
            for m in todo[-1]:
                if state.get(m) == 1:
                    raise VerifyError(f"same-step cycle through {path[-1]} -> {m}")
                if m not in state:
                    state[m] = 1
                    path.append(m)
                    todo.append(iter(edges.get(m, ())))
                    break
            else:
                state[path.pop()] = 2
                todo.pop()
