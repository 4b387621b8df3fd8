"""Host/chip split: decide what runs where, and check that the chip can run its part.

Requires: a pruned graph with Loihi neuron kinds (pass ``loihi_neurons``).
Ensures: ``meta["loihi.chip"]`` is a new :class:`..chip.Chip` holding the
checked hardware profile (read once, here, from ``ctx.options.profile``,
relative to the spec's folder) and the partition of :mod:`..split`. Raises NS401 for what
the chip cannot do: input projections (a nonlinear map of filtered input),
probes of an ensemble's summed input, host values into neuron currents
(``to: b.neurons`` from the host), and two different synapses into one
ensemble (a block has one input filter).
"""

from __future__ import annotations

from ....diagnostics import Collector, NSpecError
from ....ir import Connection, Ensemble, Graph, Probe
from .. import chip as chips
from .. import profile as profiles
from ..split import partition


def _ms(tau: float | None) -> str:
    return "none" if tau is None else f"{tau * 1e3:g} ms"


def run(graph: Graph, ctx) -> Graph:
    loc = ctx.locate(("targets", "loihi", "profile")) if ctx.locate else None
    prof = profiles.load(ctx.options.profile, graph.meta_dict().get("spec"), ctx.root, loc)
    split = partition(graph)
    ops = graph.by_name()
    out = Collector()
    for name in split.chip:
        e = ops[name]
        if e.projection is not None:
            out.add("NS401", f"target 'loihi' cannot project the input of ensemble '{name}' onto the hypersphere "
                    "on chip", e.loc, e.path, ["run it on the cpu target, or project on the host with a node"])
    for name in split.chip_probes:
        p = ops[name]
        if p.target.endswith(".in"):
            out.add("NS401", "target 'loihi' cannot probe an ensemble's summed input", p.loc, p.path,
                    ["probe its decoded output, spikes or voltage"])
    for name in split.host_to_chip:
        c = ops[name]
        if c.post_neurons:
            out.add("NS401", f"target 'loihi' cannot drive the neuron currents of '{c.post}' from the host", c.loc,
                    c.path, ["on chip, 'to: <ensemble>.neurons' takes a connection from an ensemble; "
                             f"from the host connect to '{c.post}' (its decoded input)"])
    first: dict[str, Connection] = {}
    for name in split.host_to_chip + split.chip_to_chip:
        c = ops[name]
        seen = first.setdefault(c.post, c)
        if seen.synapse != c.synapse:
            out.add("NS401", f"connections into '{c.post}' have synapses {_ms(seen.synapse)} and "
                    f"{_ms(c.synapse)}; a Loihi block has one input filter", c.loc, c.path,
                    [f"give every connection into '{c.post}' the same synapse"])
    if out.diagnostics:
        raise NSpecError(out.diagnostics, ctx.source)
    return chips.put(graph, chips.Chip(dt=graph.dt, passes=(), profile=prof.name,
                                       profile_data=chips.profile_json(prof), partition=split), "loihi_split")
