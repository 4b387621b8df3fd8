"""``nspec export --for READER``: a NIR graph (as nspec's exporter builds it) rewritten into what one reader
reads (nir_dialects has each reader's conventions). Each rewrite is exact for that reader, or a warning
NS465 naming what the reader cannot express, where the graph is cut as the exporter cuts (what the node
takes becomes an Output, what it gives an Input).

snnTorch 1.0 and Norse 1.1: weights after spiking nodes divided by the reader's dt (it applies a weight to a
spike of value 1); ``Scale`` folded into the weights after it; ``Flatten`` dimensions moved past the batch
axis their readers add. snnTorch: ``IF`` as a LIF of time constant 1e6 s (its importer runs IF as a leaky
neuron of beta 0.9; beta = 1 - dt / 1e6 is 1 in float32), ``LI`` cut. Norse: a LIF's r folded into the
weights before it (Norse ignores r).
"""

from __future__ import annotations

import numpy as np

from ..diagnostics import Diagnostic, Severity
from .nir_dialects import DIALECTS, Dialect

SPIKING = ("IF", "LIF", "CubaLIF")
WEIGHTED = ("Linear", "Affine", "Conv1d", "Conv2d")
SHAPE_ONLY = ("Flatten", "AvgPool2d", "SumPool2d")  # linear, per-value: spikes pass through them as spikes
IF_TAU = 1e6  # an IF as a LIF: no leak within float32 over any run


def kind(node) -> str:
    return type(node).__name__


class Rewrite:
    def __init__(self, nir, graph, d: Dialect):
        self.nir, self.d = nir, d
        self.nodes = dict(graph.nodes)
        self.edges = list(graph.edges)
        self.meta = dict(graph.metadata or {})
        self.warnings: list[Diagnostic] = []

    def warn(self, message: str) -> None:
        self.warnings.append(Diagnostic("NS465", message, severity=Severity.WARNING))

    def after(self, name: str) -> list[str]:
        return [b for a, b in self.edges if a == name]

    def before(self, name: str) -> list[str]:
        return [a for a, b in self.edges if b == name]

    def graph(self):
        first = sorted(self.nodes, key=lambda k: kind(self.nodes[k]) != "Input")  # readers start at an Input
        return self.nir.NIRGraph(nodes={k: self.nodes[k] for k in first}, edges=self.edges, metadata=self.meta)

    def cut(self, name: str, why: str) -> None:
        """Leave node ``name`` out: what feeds it goes to an Output, what it fed takes an Input."""
        node = self.nodes.pop(name)
        self.warn(f"'{name}' ({kind(node)}) is not exported for {self.d.writer}: {why}; what it takes becomes the "
                  f"Output '{name}_in' and what it gives the Input '{name}_out'")
        ins, outs = self.before(name), self.after(name)
        self.edges = [e for e in self.edges if name not in e]
        shape = np.asarray(getattr(node, "input_type", {}).get("input", np.array([])))
        if ins:
            self.nodes[f"{name}_in"] = self.nir.Output(output_type={"output": shape})
            self.edges += [(a, f"{name}_in") for a in ins]
        if outs:
            self.nodes[f"{name}_out"] = self.nir.Input(input_type={"input": shape})
            self.edges += [(f"{name}_out", b) for b in outs]

    def weighted_after(self, name: str) -> list[str] | None:
        """The weighted nodes that take ``name``'s output through shape-only nodes; None if another kind does."""
        out, todo = [], self.after(name)
        while todo:
            b = todo.pop()
            k = kind(self.nodes[b])
            if k in WEIGHTED:
                out.append(b)
            elif k in SHAPE_ONLY:
                todo += self.after(b)
            elif k != "Output":
                return None
        return out

    def scale_weights(self, names: list[str], k, bias: bool = False) -> None:
        for b in names:
            node = self.nodes[b]
            node.weight = np.asarray(node.weight, float) * k
            if bias and kind(node) == "Affine":
                node.bias = np.asarray(node.bias, float) * k


def _unit_spikes(rw: Rewrite, dt: float) -> None:
    """A weight after a spiking node takes a spike of value 1: NIR's weight / dt."""
    for name in [n for n, v in rw.nodes.items() if kind(v) in SPIKING]:
        targets = rw.weighted_after(name)
        if targets is None:
            rw.warn(f"spiking node '{name}' feeds a node other than weights, which {rw.d.writer} would read as "
                    f"spikes of value 1; its weights are left as NIR states them")
            continue
        for b in targets:
            if any(kind(rw.nodes[a]) not in SPIKING + SHAPE_ONLY + ("Scale",) for a in rw.before(b)):
                rw.warn(f"'{b}' takes spikes and other values, which one weight cannot scale for "
                        f"{rw.d.writer}'s spikes of value 1")
        rw.scale_weights(targets, 1.0 / dt)


def _fold_scales(rw: Rewrite) -> None:
    for name in [n for n, v in rw.nodes.items() if kind(v) == "Scale"]:
        targets = rw.weighted_after(name)
        s = np.asarray(rw.nodes[name].scale, float).reshape(-1)
        if targets is None or not np.allclose(s, s[0]):
            rw.cut(name, "it reads no Scale node, and this one does not fold into the weights after it")
            continue
        rw.scale_weights(targets, float(s[0]))
        ins, outs = rw.before(name), rw.after(name)
        rw.edges = [e for e in rw.edges if name not in e] + [(a, b) for a in ins for b in outs]
        del rw.nodes[name]


def _flatten_past_batch(rw: Rewrite) -> None:
    for node in rw.nodes.values():
        if kind(node) == "Flatten" and node.start_dim >= 0:
            node.start_dim = node.start_dim + 1


def _if_as_lif(rw: Rewrite) -> None:
    for name, node in list(rw.nodes.items()):
        if kind(node) == "IF":
            r = np.asarray(node.r, float)
            lif = rw.nir.LIF(tau=np.full(r.shape, IF_TAU), r=r * IF_TAU, v_leak=np.zeros(r.shape),
                             v_threshold=np.asarray(node.v_threshold, float), v_reset=np.asarray(node.v_reset, float))
            scale = float(np.reshape(r, -1)[0] / np.reshape(node.v_threshold, -1)[0])
            lif.metadata = {**(getattr(node, "metadata", None) or {}), "nspec_scale": scale}
            rw.nodes[name] = lif


def _avg_as_sum(rw: Rewrite) -> None:
    """Norse reads SumPool2d, not AvgPool2d: a sum, and the weights after it divided by the window's size."""
    for name, node in list(rw.nodes.items()):
        if kind(node) != "AvgPool2d":
            continue
        targets = rw.weighted_after(name)
        k = np.broadcast_to(np.asarray(node.kernel_size).reshape(-1), (2,))
        if targets is None:
            rw.cut(name, "it reads no AvgPool2d, and the weights after this one cannot take its 1 / window")
            continue
        rw.nodes[name] = rw.nir.SumPool2d(kernel_size=np.asarray(k), stride=np.asarray(node.stride),
                                          padding=np.asarray(node.padding))
        rw.scale_weights(targets, 1.0 / float(np.prod(k)))


def _euler_taus(rw: Rewrite) -> None:
    """A LIF's tau as the reader's Euler step gives nspec's exact decay at the reader's dt."""
    for node in rw.nodes.values():
        if kind(node) == "LIF":
            tau = np.asarray(node.tau, float)
            node.tau = np.vectorize(lambda t: rw.d.tau_out(t, rw.d.dt) if t < IF_TAU else t)(tau)


def _join(rw: Rewrite, name: str) -> None:
    ins, outs = rw.before(name), rw.after(name)
    rw.edges = [e for e in rw.edges if name not in e] + [(a, b) for a in ins for b in outs]
    del rw.nodes[name]


def _steps_not_synapses(rw: Rewrite) -> None:
    """For snnTorch's RLeaky / RSynaptic pattern (LIF <-> one weight node): an LI of tau <= dt / 100 on a
    cycle is nspec's one step of delay, which snnTorch's recurrent neurons have; identity weights into a
    spiking node (nspec's layer before an imported neuron, a connection without a transform) are left out."""
    for name in [n for n, v in rw.nodes.items() if kind(v) == "LI"]:
        tau = np.asarray(rw.nodes[name].tau, float).reshape(-1)
        if tau.size and np.all(tau <= rw.d.dt / 100) and np.allclose(rw.nodes[name].r, 1) and _on_cycle(rw, name):
            _join(rw, name)
    changed = True
    while changed:
        changed = False
        for name, node in list(rw.nodes.items()):
            w = np.asarray(getattr(node, "weight", np.zeros((0, 1))), float)
            square = w.ndim == 2 and w.shape[0] == w.shape[1]
            if (kind(node) == "Linear" and square and np.array_equal(w, np.eye(len(w))) and rw.after(name)
                    and all(kind(rw.nodes[b]) in SPIKING for b in rw.after(name))):
                _join(rw, name)
                changed = True


def _rnn_names(rw: Rewrite) -> None:
    """snnTorch's importer nests a LIF <-> weight cycle as the subgraph named by the LIF's name up to its first
    dot (as its exporter names an RLeaky's nodes, ``1.lif`` and ``1.w_rec``): the pair is named so."""
    for a, b in list(rw.edges):
        if (a in rw.nodes and b in rw.nodes and kind(rw.nodes[a]) in ("LIF", "CubaLIF")
                and kind(rw.nodes[b]) in ("Linear", "Affine") and (b, a) in rw.edges and "." not in a):
            names = {a: f"{a}.lif", b: f"{a}.w_rec"}
            rw.nodes = {names.get(k, k): v for k, v in rw.nodes.items()}
            rw.edges = [(names.get(x, x), names.get(y, y)) for x, y in rw.edges]


def _on_cycle(rw: Rewrite, name: str) -> bool:
    seen, todo = set(), list(rw.after(name))
    while todo:
        b = todo.pop()
        if b == name:
            return True
        if b not in seen:
            seen.add(b)
            todo += rw.after(b)
    return False


def _cut_li(rw: Rewrite) -> None:
    for name in [n for n, v in rw.nodes.items() if kind(v) in ("LI", "CubaLI")]:
        rw.cut(name, f"{rw.d.writer} reads no {kind(rw.nodes[name])} node (a lowpass synapse)")


def _fold_r(rw: Rewrite) -> None:
    """Norse ignores a LIF's r: r goes into the weights (and bias) before it."""
    for name, node in list(rw.nodes.items()):
        if kind(node) != "LIF" or np.allclose(node.r, 1):
            continue
        r = np.asarray(node.r, float).reshape(-1)
        ins = rw.before(name)
        if not np.allclose(r, r[0]) or any(kind(rw.nodes[a]) not in ("Linear", "Affine") or rw.after(a) != [name]
                                           for a in ins):
            rw.warn(f"LIF '{name}' has r != 1 that does not fold into the weights before it; {rw.d.writer} "
                    "ignores r, so it runs this LIF with r = 1")
            continue
        rw.scale_weights(ins, r[0], bias=True)
        node.r = np.ones_like(np.asarray(node.r, float))


def for_reader(nir, graph, reader: str, warnings: list) -> object:
    """``graph`` rewritten for ``reader`` (a name of nir_dialects.DIALECTS); its warnings appended."""
    d = DIALECTS[reader]
    if reader in ("nir", "nspec"):
        return graph
    rw = Rewrite(nir, graph, d)
    if not d.lif_r:
        _fold_r(rw)
    if not d.reads_scale:
        _fold_scales(rw)
    if not d.reads_avgpool:
        _avg_as_sum(rw)
    if d.unit_spikes:
        _unit_spikes(rw, d.dt)
    if not d.reads_if:
        _if_as_lif(rw)
    if d.euler:
        _euler_taus(rw)
    if not d.reads_li:
        _steps_not_synapses(rw)
        _cut_li(rw)
    if not d.reads_if:  # snnTorch
        _rnn_names(rw)
    if d.flatten_batch:
        _flatten_past_batch(rw)
    rw.meta["nspec_for"] = reader
    warnings += rw.warnings
    return rw.graph()
