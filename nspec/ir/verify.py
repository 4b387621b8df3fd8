"""The IR verifier, run after lowering and after every pass.

Checks: unique op names; every signal read or written is declared with a size;
sizes are not negative and indexes lie inside what they index; every read
signal has a writer (or is a source's output); array shapes agree with the
sizes they connect; no same-step cycle. It is also what makes a graph read
back from an artifact (untrusted) safe to simulate, and it never recurses.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from .connection import Connection, Synapse
from .core import Graph, Op
from .ensemble import Ensemble
from .io import Sink, Source
from .layers import Reshape
from .learning import PES
from .node import Node
from .probe import Probe

MAX_SIZE = 2**31  # no signal or object is wider (a larger one is a damaged graph, not a model)
SIZE_FIELDS = ("size", "pre_size", "post_size", "mid_size", "n_neurons", "dimensions", "n_pre",
               "size_in", "size_out", "in_size")


class VerifyError(Exception):
    pass


def _select(index, size: int) -> int:
    return size if index is None else len(index)


def verify(g: Graph) -> None:
    dup = {n for n, k in Counter(o.name for o in g.ops).items() if k > 1}
    if dup:
        raise VerifyError(f"duplicate op names: {sorted(dup)}")
    sizes = g.signal_sizes()
    written = {s for o in g.ops for s in o.writes}
    ops = g.by_name()
    if any(not 0 <= s.size <= MAX_SIZE for s in g.signals):
        raise VerifyError(f"a signal has a size outside [0, {MAX_SIZE}]")
    for o in g.ops:
        for s in o.reads + o.writes:
            if s not in sizes:
                raise VerifyError(f"{o.name} touches undeclared signal {s}")
        _check_sizes(o, sizes)
        if isinstance(o, Connection):
            _check_connection(o, ops)
        if isinstance(o, Ensemble) and o.gain is not None:
            for arr, shape in ((o.gain, (o.n_neurons,)), (o.bias, (o.n_neurons,)),
                               (o.encoders, (o.n_neurons, o.represented))):
                if arr is None or arr.shape != shape:
                    raise VerifyError(f"{o.name}: built arrays have the wrong shape")
        if isinstance(o, PES):
            conn = ops.get(o.connection)
            if not isinstance(conn, Connection) or not conn.learned:
                raise VerifyError(f"{o.name} learns '{o.connection}', which is not a learned connection")
    for o in g.ops:
        for s in o.reads:
            if s not in written and not s.endswith((".in", ".J", ".state")):
                raise VerifyError(f"{o.name} reads {s}, which nothing writes")
    _check_acyclic(g)


def _declared(o: Op) -> tuple[tuple[str, int], ...]:
    """(signal, size) pairs an op's own fields declare."""
    if isinstance(o, Source):
        return ((o.name, o.size),)
    if isinstance(o, Node):
        return ((o.name, o.size_out), (f"{o.name}.in", o.size_in))
    if isinstance(o, (Sink, Probe)):
        return ((f"{o.name}.in" if isinstance(o, Sink) else o.target, o.size),)
    if isinstance(o, Ensemble):
        return ((f"{o.name}.in", o.dimensions), (f"{o.name}.act", o.n_neurons))
    if isinstance(o, Connection) and o.weights is None:
        return ((f"{o.post}.J" if o.post_neurons else f"{o.post}.in", o.post_size),)
    if isinstance(o, PES):
        return ((f"{o.pre}.act", o.n_pre),)
    return ()


def _check_sizes(o: Op, sizes: dict[str, int]) -> None:
    for name in SIZE_FIELDS:
        if not 0 <= getattr(o, name, 0) <= MAX_SIZE:
            raise VerifyError(f"{o.name}: {name} is outside [0, {MAX_SIZE}]")
    for signal, size in _declared(o):
        if signal in sizes and sizes[signal] != size:
            raise VerifyError(f"{o.name}: declares {signal} of size {size}, the graph {sizes[signal]}")
    indexed = {Connection: (("pre_index", o.pre_size if isinstance(o, Connection) else 0),
                            ("post_index", o.post_size if isinstance(o, Connection) else 0)),
               Probe: (("index", sizes.get(getattr(o, "target", ""), 0)),),
               PES: (("error_index", sizes.get(getattr(o, "error", ""), 0)),),
               Reshape: (("index", getattr(o, "in_size", 0)),)}
    for name, bound in indexed.get(type(o), ()):
        index = getattr(o, name)
        if index is not None and not all(0 <= i < bound for i in index):
            raise VerifyError(f"{o.name}: {name} reaches outside the {bound} values it indexes")


def _check_connection(c: Connection, ops: dict[str, Op]) -> None:
    if c.post not in ops:  # (its pre may be a layer stack's output signal, not an op)
        raise VerifyError(f"{c.name}: delivers to {c.post}, which is not in the graph")
    mid = c.mid_size
    out = _select(c.post_index, c.post_size)
    if c.function is None and c.decoders is None and mid != _select(c.pre_index, c.pre_size):
        raise VerifyError(f"{c.name}: mid_size {mid} without a function")
    pre = ops.get(c.pre) if c.from_ensemble else None
    n_pre = pre.n_neurons if isinstance(pre, Ensemble) else None
    if c.decoders is not None and (c.decoders.ndim != 2 or c.decoders.shape[0] != mid
                                   or n_pre is not None and c.decoders.shape[1] != n_pre):
        raise VerifyError(f"{c.name}: decoders {c.decoders.shape} do not map {n_pre} neurons to {mid} values")
    if c.transform is not None:
        if c.transform.ndim != 2 or c.transform.shape != (out, mid):
            raise VerifyError(f"{c.name}: transform {c.transform.shape} does not map {mid} -> {out}")
    elif mid != out:
        raise VerifyError(f"{c.name}: {mid} values into {out}")
    post = ops.get(c.post)
    if c.weights is not None and isinstance(post, Ensemble) and n_pre is not None \
            and c.weights.shape != (post.n_neurons, n_pre):
        raise VerifyError(f"{c.name}: weights {c.weights.shape} do not map {n_pre} neurons to {post.n_neurons}")
    if c.weights is not None and not np.all(np.isfinite(c.weights)):
        raise VerifyError(f"{c.name}: weights are not finite")
    _check_synapse(c)


def _check_synapse(c: Connection) -> None:
    """A synapse of a kind other than lowpass: a registered kind with its params, each of its type, valid."""
    from ..kinds.synapses import SYNAPSES

    s = c.synapse
    if not isinstance(s, Synapse):
        return  # None, or a lowpass's tau (checked where artifacts are read)
    kind = SYNAPSES[s.kind] if s.kind in SYNAPSES else None
    if kind is None or tuple(p for p, _ in s.params) != tuple(p.name for p in kind.params):
        raise VerifyError(f"{c.name}: synapse {s.kind!r} is not a registered kind with these params")
    for p, (_, v) in zip(kind.params, s.params):
        values = v if isinstance(v, tuple) else (v,)
        if not values or not all(isinstance(x, float) and np.isfinite(x) for x in values) \
                or p.type == "positive" and not (len(values) == 1 and values[0] > 0):
            raise VerifyError(f"{c.name}: synapse param {p.name} is not a {p.type} value")
    if kind.check(dict(s.params)):
        raise VerifyError(f"{c.name}: synapse params are not valid for {s.kind}")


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
    """Depth-first search with an explicit stack (a chain of thousands of ops must not recurse)."""
    edges = same_step_edges(g)
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for o in g.ops:
        if o.name in state:
            continue
        state[o.name] = 1
        stack = [(o.name, iter(edges.get(o.name, ())))]
        while stack:
            n, todo = stack[-1]
            m = next(todo, None)
            if m is None:
                state[n] = 2
                stack.pop()
            elif state.get(m) == 1:
                raise VerifyError(f"same-step cycle through {n} -> {m}")
            elif m not in state:
                state[m] = 1
                stack.append((m, iter(edges.get(m, ()))))
