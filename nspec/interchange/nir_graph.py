"""NIR import of a whole graph (branches, sums, skip connections, recurrence, synapses) as a spec of layer
stacks, passthrough nodes and connections.

The graph is first made flat (a subgraph's nodes are named ``sub.node``, as snnTorch names its RLeaky's),
then its synapses become edges: an ``LI`` (v_leak 0) is a lowpass of its tau with gain r on every path
through it, a ``CubaLIF`` a lowpass (tau_syn, gain w_in) into a ``LIF`` (tau_mem). What is left is cut
into chains, each a layer stack (:mod:`.nir_nodes` converts their nodes). A chain's input is the one
source before it, or a passthrough node that sums its sources (one connection each, the synapse and gain
of its edge and the factor its source leaves: a neuron's scale, the dialect's spike weight). An edge that
closes a cycle gets a delay of one step (a lowpass of tau dt / 1000, whose discrete pole exp(-1000) is 0:
the value of the step before, as snnTorch's RLeaky feeds back the spikes of the step before). A chain
that starts with a neuron gets an identity dense layer before it. An Output is a probe.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import need, problem
from .nir_nodes import CONVERTERS, NO_PLACE, Walk, array, settle, uniform
from .stack import MARK, SPEC, ImportedStack, _name, spec_text, write_all

DELAY = 1e-3  # a delay edge's lowpass tau, in steps


@dataclasses.dataclass
class Edge:
    src: str
    dst: str
    tau: float | None = None  # a lowpass on the edge (an LI, a CubaLIF's synapse)
    gain: float = 1.0
    delay: bool = False


def flat(graph, path: str, prefix: str = "") -> tuple[dict, list[tuple[str, str]]]:
    """Nodes and edges with every subgraph inlined (its nodes named ``sub.node``)."""
    nodes, edges, inner = {}, [], {}
    for k, n in graph.nodes.items():
        if type(n).__name__ != "NIRGraph":
            nodes[prefix + k] = n
            continue
        sub_nodes, sub_edges = flat(n, path, f"{prefix}{k}.")
        ins = [a for a, v in sub_nodes.items() if type(v).__name__ == "Input"]
        outs = [a for a, v in sub_nodes.items() if type(v).__name__ == "Output"]
        if len(ins) != 1 or len(outs) != 1:
            raise problem("NS463", f"subgraph '{prefix}{k}' of '{path}' has {len(ins)} Inputs and {len(outs)} "
                          "Outputs; nspec inlines a subgraph of one each")
        nodes.update({a: v for a, v in sub_nodes.items() if a not in (ins[0], outs[0])})
        inner[prefix + k] = ([b for a, b in sub_edges if a == ins[0]], [a for a, b in sub_edges if b == outs[0]])
        edges += [(a, b) for a, b in sub_edges if ins[0] not in (a, b) and outs[0] not in (a, b)]
    for a, b in graph.edges:
        srcs = inner[prefix + a][1] if prefix + a in inner else [prefix + a]
        dsts = inner[prefix + b][0] if prefix + b in inner else [prefix + b]
        edges += [(s, d) for s in srcs for d in dsts]
    for a, b in edges:
        for x in (a, b):
            if x not in nodes:
                raise problem("NS460", f"an edge of '{path}' names '{x}', which is not a node")
    return nodes, edges


def _gain(w, name, node, attr) -> float:
    return uniform(w, name, node, attr, "gains")


def synapses(nir, nodes: dict, pairs: list, w: Walk) -> tuple[dict, list[Edge]]:
    """LI nodes as edges, CubaLIF as a synapse edge into a LIF; (nodes, edges)."""
    edges = [Edge(a, b) for a, b in pairs]
    for name, node in list(nodes.items()):
        if type(node).__name__ == "CubaLIF":
            for attr in ("tau_syn", "tau_mem", "r", "w_in", "v_threshold", "v_leak", "v_reset"):
                array(w, name, node, attr)
            gain, tau = _gain(w, name, node, "w_in"), uniform(w, name, node, "tau_syn", "synapse time constants")
            if tau <= 0:
                raise problem("NS462", f"CubaLIF node '{name}' of '{w.path}': field 'tau_syn' is {tau:g}; a time "
                              "constant is positive")
            tau = w.dialect.tau_in(tau, w.dt)
            nodes[name] = nir.LIF(tau=np.asarray(node.tau_mem), r=np.asarray(node.r), v_leak=np.asarray(node.v_leak),
                                  v_threshold=np.asarray(node.v_threshold), v_reset=np.asarray(node.v_reset))
            for e in edges:
                if e.dst == name:
                    _filter(e, tau, gain, name, w.path)
    for name, node in list(nodes.items()):
        if type(node).__name__ != "LI":
            continue
        if np.any(array(w, name, node, "v_leak") != 0):
            raise problem("NS462", f"LI node '{name}' of '{w.path}' leaks toward v_leak != 0; a synapse decays to 0")
        tau, gain = uniform(w, name, node, "tau", "time constants"), _gain(w, name, node, "r")
        if tau <= 0:
            raise problem("NS462", f"LI node '{name}' of '{w.path}': field 'tau' is {tau:g}; a time constant is "
                          "positive")
        tau = w.dialect.tau_in(tau, w.dt)
        ins = [e for e in edges if e.dst == name]
        outs = [e for e in edges if e.src == name]
        edges = [e for e in edges if name not in (e.src, e.dst)]
        for i in ins:
            for o in outs:
                e = Edge(i.src, o.dst, i.tau, i.gain * o.gain)
                if o.tau is not None:
                    raise problem("NS462", f"LI node '{name}' of '{w.path}' filters what another synapse "
                                  "filters; nspec's connections have one synapse")
                _filter(e, tau, gain, name, w.path)
                edges.append(e)
        del nodes[name]
    return nodes, edges


def _filter(e: Edge, tau: float, gain: float, name: str, path: str) -> None:
    if e.tau is not None:
        raise problem("NS462", f"node '{name}' of '{path}' filters what another synapse filters; nspec's "
                      "connections have one synapse")
    e.tau, e.gain = tau, e.gain * gain


def mark_delays(nodes: dict, edges: list[Edge], starts: list[str]) -> None:
    """Edges that close a cycle (depth first from the Inputs) and have no synapse get a delay of one step."""
    outs: dict[str, list[Edge]] = {}
    for e in edges:
        outs.setdefault(e.src, []).append(e)
    state: dict[str, int] = {}
    for s in starts:
        state[s] = 1
        trail = [(s, iter(outs.get(s, [])))]
        while trail:
            for e in trail[-1][1]:
                if state.get(e.dst) == 1 and e.tau is None:
                    e.delay = True
                elif e.dst not in state:
                    state[e.dst] = 1
                    trail.append((e.dst, iter(outs.get(e.dst, []))))
                    break
            else:
                state[trail.pop()[0]] = 2
    left = sorted(set(nodes) - set(state))
    if left:
        raise problem("NS463", f"nodes {', '.join(left[:5])} of the graph are not reached from its Inputs")


def _kind(nodes: dict, n: str) -> str:
    return type(nodes[n]).__name__


def _plain(e: Edge) -> bool:
    return e.tau is None and not e.delay and e.gain == 1


class Lowering:
    """The flat graph (synapses on its edges) as the spec's inputs, nodes, layers, connections and probes."""

    def __init__(self, nodes: dict, edges: list[Edge], walk: Walk, run_dt: float):
        self.nodes, self.edges, self.base, self.run_dt = nodes, edges, walk, run_dt
        self.ins = {n: [e for e in edges if e.dst == n] for n in nodes}
        self.outs = {n: [e for e in edges if e.src == n] for n in nodes}
        self.names: dict[str, str] = {}  # NIR node -> the spec object it becomes (an input, a stack)
        self.walks: dict[str, Walk] = {}  # stack -> its finished walk
        self.data = {"inputs": {}, "nodes": {}, "layers": {}, "connections": [], "probes": {}}
        self.stacks: list[tuple[str, ImportedStack]] = []
        self.used: set[str] = set()
        self.pending: list[tuple[list[Edge], str]] = []  # (edges, the node they sum into): connected at the end

    def name(self, text: str, prefix: str) -> str:
        n = base = _name(f"{prefix}{text}")
        k = 1
        while n in self.used:
            k += 1
            n = f"{base}_{k}"
        self.used.add(n)
        return n

    def joins(self, e: Edge) -> bool:
        return (_plain(e) and _kind(self.nodes, e.src) != "Input" and _kind(self.nodes, e.dst) != "Output"
                and len(self.outs[e.src]) == 1 and len(self.ins[e.dst]) == 1)

    def chains(self) -> list[list[str]]:
        heads = [n for n, v in self.nodes.items() if type(v).__name__ not in ("Input", "Output")
                 and not any(self.joins(e) for e in self.ins[n])]
        out = []
        for h in heads:
            seq = [h]
            while len(self.outs[seq[-1]]) == 1 and self.joins(self.outs[seq[-1]][0]) and len(seq) <= len(self.nodes):
                seq.append(self.outs[seq[-1]][0].dst)
            out.append(seq)
        return out

    def shape_of(self, src: str) -> tuple[int, ...] | None:
        node = self.nodes[src]
        if type(node).__name__ == "Input":
            return self.base.dialect.input_shape(node.input_type["input"])
        stack = self.names.get(src)
        return self.walks[stack].shape if stack in self.walks else None

    def factor(self, src: str) -> float:
        """What a source's values are multiplied by to be NIR's: a neuron's scale, the dialect's spike weight."""
        w = self.walks.get(self.names.get(src, ""))
        if w is None:
            return 1.0
        return w.factor * (w.dialect.spike_weight(w.dt) if w.spikes else 1.0)

    def run(self, path: str) -> None:
        for n, v in self.nodes.items():
            if type(v).__name__ == "Input":
                self.names[n] = self.name(n, "")
                shape = self.shape_of(n)
                self.data["inputs"][self.names[n]] = {"host": list((*shape[1:], shape[0]) if len(shape) > 1 else shape)}
        todo = self.chains()
        while todo:
            ready = [c for c in todo if any(self.shape_of(e.src) is not None for e in self.ins[c[0]])]
            if not ready:
                raise problem("NS463", f"the chain at '{todo[0][0]}' of '{path}' takes no value whose shape is known")
            for c in ready:
                self.chain(c, path)
                todo.remove(c)
        for n, v in self.nodes.items():
            if type(v).__name__ == "Output":
                self.output(n)

    def chain(self, seq: list[str], path: str) -> None:
        head = seq[0]
        ins = self.ins[head]
        shapes = {self.shape_of(e.src) for e in ins} - {None}
        if len(shapes) != 1:
            raise problem("NS462", f"node '{head}' of '{path}' sums values of shapes {sorted(shapes)}")
        shape = shapes.pop()
        stack = self.name(head, "s_")
        w = dataclasses.replace(self.base, imp=ImportedStack(source=path, layout="channels_first", input_shape=(
            *shape[1:], shape[0]) if len(shape) > 1 else shape), shape=shape, neurons=[], scales=[], warnings=[])
        source = self.stack_input(head, stack, shape, w)
        if _kind(self.nodes, head) in ("IF", "LIF"):
            identity(w, head, path)
        for n in seq:
            kind = _kind(self.nodes, n)
            if kind not in CONVERTERS:
                raise problem("NS461", f"node '{n}' of '{path}' is a {kind}, which nspec does not import: "
                              f"{NO_PLACE.get(kind, 'nspec has no such node')}", "supported: " + ", ".join(CONVERTERS))
            CONVERTERS[kind](w, n, self.nodes[n])
        settle(w)
        self.base.warnings += w.warnings
        self.base.spike_weights += w.spike_weights
        for n in seq:
            self.names[n] = stack
        self.walks[stack] = w
        self.stacks.append((stack, w.imp))
        self.data["layers"][stack] = source

    def stack_input(self, head: str, stack: str, shape, w: Walk) -> str:
        """The stack's input: its one source as it is (the walk takes over its factor), or a summing node."""
        ins = self.ins[head]
        if len(ins) == 1 and _plain(ins[0]) and _kind(self.nodes, head) not in ("IF", "LIF"):
            src = self.walks.get(self.names.get(ins[0].src, ""))
            if src is not None:
                w.factor, w.spikes, w.after_neuron = src.factor, src.spikes, src.after_neuron
            return self.names[ins[0].src]
        node = self.name(head, "n_")
        self.data["nodes"][node] = {"type": "passthrough", "dimensions": math.prod(shape)}
        self.pending.append((ins, node))
        return node

    def connect(self, ins: list[Edge], node: str) -> None:
        for e in ins:
            if e.src not in self.names:
                continue
            c = {"from": self.names[e.src], "to": node,
                 "synapse": e.tau if e.tau is not None else (DELAY * self.run_dt if e.delay else None)}
            t = self.factor(e.src) * e.gain
            if t != 1:
                c["transform"] = t
            self.data["connections"].append(c)

    def output(self, n: str) -> None:
        ins = self.ins[n]
        probe = self.name(n, "")
        if len(ins) == 1 and ins[0].gain == 1 and not ins[0].delay and self.factor(ins[0].src) == 1:
            self.data["probes"][probe] = {"of": self.names[ins[0].src]}
            if ins[0].tau is not None:
                self.data["probes"][probe]["synapse"] = ins[0].tau
            return
        node = self.name(n, "n_")
        size = math.prod(self.shape_of(ins[0].src) or (1,))
        self.data["nodes"][node] = {"type": "passthrough", "dimensions": size}
        self.pending.append((ins, node))
        self.data["probes"][probe] = {"of": node}

    def finish(self) -> dict:
        for ins, node in self.pending:
            self.connect(ins, node)
        return self.data


def identity(w: Walk, head: str, path: str) -> None:
    """A neuron node that starts a chain: an identity dense layer before it (its weight takes what the walk
    folds in)."""
    if len(w.shape) != 1:
        raise problem("NS462", f"neuron node '{head}' of '{path}' sums images; nspec puts a neuron after a layer "
                      "with weights, and an identity layer before a neuron is made for flat values only")
    n = w.shape[0]
    k = np.eye(n) * w.factor * (w.dialect.spike_weight(w.dt) if w.spikes else 1.0)
    w.factor, w.spikes, w.after_neuron = 1.0, False, False
    w.last = w.imp.add({"type": "dense", "units": n, "neuron": None}, k, None)


def lower_graph(graph, path: str, walk: Walk, run_dt: float) -> Lowering:
    nir = need("nir")
    nodes, pairs = flat(graph, path)
    nodes, edges = synapses(nir, nodes, pairs, walk)
    starts = [n for n, v in nodes.items() if type(v).__name__ == "Input"]
    if not starts:
        raise problem("NS463", f"'{path}' has no Input node")
    mark_delays(nodes, edges, starts)
    low = Lowering(nodes, edges, walk, run_dt)
    low.run(path)
    low.finish()
    return low


@dataclasses.dataclass
class ImportedGraph:
    """A NIR graph imported as a whole spec (``nspec import -o``)."""

    source: str
    dt: float
    low: Lowering
    warnings: list

    @property
    def layers(self) -> list:
        return [la for _, imp in self.low.stacks for la in imp.layers]

    def write(self, spec_path, neuron: dict) -> tuple:
        from pathlib import Path

        from ..schema import loads

        spec_path = Path(spec_path)
        files = {stack: f"{spec_path.stem}_{stack}.npz" for stack, _ in self.low.stacks}
        layers = {stack: imp.block(self.low.data["layers"][stack], files[stack], neuron, 1.0)
                  for stack, imp in self.low.stacks}
        parts = {**self.low.data, "layers": layers}
        data = {"nspec": 1, "name": _name(spec_path.stem), "dt": self.dt, "seed": 0,
                **{k: parts[k] for k in ("inputs", "nodes", "layers", "connections", "probes") if parts[k]}}
        text = f"{MARK} from {Path(self.source).name}\n" + spec_text(data)
        write_all(self.source, spec_path, text, [(files[s], imp.npz()) for s, imp in self.low.stacks], SPEC, loads)
        return spec_path, ", ".join(files.values())
