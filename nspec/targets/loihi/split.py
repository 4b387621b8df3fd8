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
