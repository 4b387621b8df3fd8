"""The host/chip partition of a graph.

On chip: every ensemble and every connection between ensembles. On the host:
sources (functions, host programs, robot sensors), sinks (outputs, actuators,
probes), nodes, and every connection between host objects. Interface
connections: host -> chip (sent as on/off spikes), chip -> host (read out of
non-spiking compartments) and chip -> chip (decode neurons or full weights).
"""

from __future__ import annotations

from ...ir import PES, Connection, Ensemble, Graph, Probe
from .chip import Partition


def partition(graph: Graph) -> Partition:
    ens = {e.name for e in graph.of_type(Ensemble)}
    s = {k: [] for k in ("host", "host_to_chip", "chip_to_host", "chip_to_chip", "chip_probes", "learning")}
    for o in graph.ops:
        if isinstance(o, Ensemble):
            continue
        if isinstance(o, Connection):
            pre_chip, post_chip = o.from_ensemble, o.post in ens
            if pre_chip and post_chip:
                s["chip_to_chip"].append(o.name)
            elif pre_chip:
                s["chip_to_host"].append(o.name)
            elif post_chip:
                s["host_to_chip"].append(o.name)
            else:
                s["host"].append(o.name)
        elif isinstance(o, Probe) and o.target.split(".")[0] in ens and o.target.endswith((".act", ".state", ".in")):
            s["chip_probes"].append(o.name)
        elif isinstance(o, PES):
            s["learning"].append(o.name)
        else:
            s["host"].append(o.name)
    chip = tuple(o.name for o in graph.ops if o.name in ens)
    return Partition(chip=chip, **{k: tuple(v) for k, v in s.items()})


def _ms(tau) -> str:
    return "none" if tau is None else f"{tau * 1e3:g} ms" if isinstance(tau, (int, float)) else str(tau)


def refusals(graph: Graph) -> list[tuple[str, object, list[str]]]:
    """What the chip cannot run in this partition, as (message, op, notes) for the capability pass's NS401s:
    input projections on chip (a nonlinear map of filtered input), probes of an ensemble's summed input,
    host values into neuron currents, and two different synapses into one ensemble (a block has one
    input filter)."""
    split, ops, out = partition(graph), graph.by_name(), []
    for name in split.chip:
        if ops[name].projection is not None:
            out.append((f"target 'loihi' cannot project the input of ensemble '{name}' onto the hypersphere on chip",
                        ops[name], ["run it on the cpu target, or project on the host with a node"]))
    for name in split.chip_probes:
        if ops[name].target.endswith(".in"):
            out.append(("target 'loihi' cannot probe an ensemble's summed input", ops[name],
                        ["probe its decoded output, spikes or voltage"]))
    for name in split.host_to_chip:
        c = ops[name]
        if c.post_neurons:
            out.append((f"target 'loihi' cannot drive the neuron currents of '{c.post}' from the host", c,
                        ["on chip, 'to: <ensemble>.neurons' takes a connection from an ensemble; "
                         f"from the host connect to '{c.post}' (its decoded input)"]))
    first: dict[str, Connection] = {}
    for name in split.host_to_chip + split.chip_to_chip:
        c = ops[name]
        seen = first.setdefault(c.post, c)
        if seen.synapse != c.synapse:
            out.append((f"connections into '{c.post}' have synapses {_ms(seen.synapse)} and {_ms(c.synapse)}; "
                        "a Loihi block has one input filter", c,
                        [f"give every connection into '{c.post}' the same synapse"]))
    return out

