"""Loihi neurons: every spiking neuron becomes the chip's discrete version.

Requires: a lowered graph whose neuron kinds passed the target's capability
check (lif, loihi_lif, spiking_relu, loihi_spiking_relu). Ensures: every
ensemble is ``loihi_lif`` or ``loihi_spiking_relu``, so that the NEF build
solves decoders with the exact Loihi rate curves (REFERENCE section 2). A
mapped ensemble keeps the tuning its spec asked for: where the spec left
max_rates or intercepts out, it gets the defaults of its written neuron type
(U(200, 400), U(-1, 0.9)), as the same network would on any target; the
chip-suited defaults (U(100, 120), U(-1, 0.5)) apply to ensembles written
as loihi_lif / loihi_spiking_relu.
"""

from __future__ import annotations

import dataclasses

from ....ir import Ensemble, Graph
from ....passes.nef_build import DEFAULT_INTERCEPTS, DEFAULT_RATES

CHIP_KIND = {"lif": "loihi_lif", "spiking_relu": "loihi_spiking_relu"}


def run(graph: Graph, ctx) -> Graph:
    ops = []
    for o in graph.ops:
        if isinstance(o, Ensemble) and o.neuron.kind in CHIP_KIND:
            o = dataclasses.replace(o, neuron=dataclasses.replace(o.neuron, kind=CHIP_KIND[o.neuron.kind]),
                                    max_rates=o.max_rates or DEFAULT_RATES["other"],
                                    intercepts=o.intercepts or DEFAULT_INTERCEPTS["other"])
        ops.append(o)
    return graph.replace_ops(ops)
