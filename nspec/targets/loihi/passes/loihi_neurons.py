"""Loihi neurons: every neuron becomes the chip's discrete version of its kind.

Requires: a lowered graph whose neuron kinds passed the capability pass
(kinds in :data:`NEURON_KERNELS`). Ensures: every ensemble's kind is a chip
kind (``loihi_lif`` or ``loihi_spiking_relu``: a kind's ``hardware["loihi"]``
names its chip version), so that the NEF build solves decoders with the exact
Loihi rate curves. A mapped ensemble keeps the tuning its spec asked for:
where the spec left max_rates or intercepts out, it gets the defaults of its
written neuron type (U(200, 400), U(-1, 0.9)), as the same network would on
any target; the chip-suited defaults (U(100, 120), U(-1, 0.5)) apply to
ensembles written as loihi_lif / loihi_spiking_relu.
"""

from __future__ import annotations

import dataclasses

from ....ir import Ensemble, Graph
from ....kinds import Table
from ....kinds.neurons import NEURONS
from ....passes.nef_build import DEFAULT_INTERCEPTS, DEFAULT_RATES

CHIP_KINDS = ("loihi_lif", "loihi_spiking_relu")  # what a Loihi 1 compartment computes

# ensemble neuron kinds on the chip -> the chip kind each runs as
NEURON_KERNELS: Table[str] = Table(
    "neuron kind", "loihi",
    otherwise="a Loihi 1 compartment is a spiking LIF (a leak, a threshold, a refractory delay): it has no rate "
              "neurons and no adaptation current; use lif, spiking_relu, loihi_lif or loihi_spiking_relu")
for _k in CHIP_KINDS:
    NEURON_KERNELS.register(_k, _k)
for _k in NEURONS.values():
    if "loihi" in _k.hardware:
        NEURON_KERNELS.register(_k.name, _k.hardware["loihi"])


def run(graph: Graph, ctx) -> Graph:
    ops = []
    for o in graph.ops:
        if isinstance(o, Ensemble) and NEURON_KERNELS[o.neuron.kind] != o.neuron.kind:
            o = dataclasses.replace(o, neuron=dataclasses.replace(o.neuron, kind=NEURON_KERNELS[o.neuron.kind]),
                                    max_rates=o.max_rates or DEFAULT_RATES["other"],
                                    intercepts=o.intercepts or DEFAULT_INTERCEPTS["other"])
        ops.append(o)
    return graph.replace_ops(ops)
