"""Loihi neurons: every neuron becomes the chip's discrete version of its kind.

Requires: a lowered graph whose chip ensembles and chip layers (pass ``loihi_split``) passed the
capability pass (kinds in :data:`NEURON_KERNELS`). Ensures: every chip ensemble's and chip layer neuron's
kind is a chip kind (``loihi_lif`` or ``loihi_spiking_relu``: a kind's ``hardware["loihi"]``
names its chip version), so that the NEF build solves decoders with the exact
Loihi rate curves. A mapped ensemble keeps the tuning its spec asked for:
where the spec left max_rates or intercepts out, it gets the defaults of its
written neuron type (U(200, 400), U(-1, 0.9)), as the same network would on
any target; the chip-suited defaults (U(100, 120), U(-1, 0.5)) apply to
ensembles written as loihi_lif / loihi_spiking_relu.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from ....ir import Graph
from ....ir.layers import LayerNeuron
from ....kinds import Table
from ....kinds.neurons import NEURONS, retyped
from ....kinds.neurons.loihi import loihi_decay, loihi_refractory_steps
from ....passes.nef_build import default_tuning
from .. import chip as chips

@dataclass(frozen=True)
class Compartment:
    """How a chip kind runs on a Loihi 1 compartment: ``config(params, dt, formats)`` gives
    (dv voltage decay, refractory delay in steps, current scale cs, vmin), ``refusal(params)`` why the chip
    cannot run these parameters (None: it can)."""

    chip_kind: str
    config: Callable[[dict, float, dict], tuple[int, int, float, int]]
    refusal: Callable[[dict], str | None] = lambda p: None  # noqa: E731


def floor_vmin(p: dict, fmt: dict) -> int:
    """The compartment's vmin for a voltage floor: 0 for 0, the state's bottom for none (-inf)."""
    return 0 if p.get("min_voltage", 0.0) == 0.0 else -(2 ** fmt["state_bits"])


def _floor_refusal(p: dict) -> str | None:
    m = p.get("min_voltage", 0.0)
    if m == 0.0 or m == -float("inf"):
        return None
    return (f"its voltage floor min_voltage {m:g}: a compartment holds v >= 0 (vmin 0, the default) or has no "
            "floor (min_voltage null)")


def _lif(p: dict, dt: float, fmt: dict) -> tuple[int, int, float, int]:
    dv = loihi_decay(p["tau_rc"], dt)
    return dv, min(loihi_refractory_steps(p["tau_ref"], dt), fmt["refractory_max"]), dv / 4096.0, floor_vmin(p, fmt)


def _relu(p: dict, dt: float, fmt: dict) -> tuple[int, int, float, int]:
    return 0, 1, dt, 0  # no leak, no hold, v >= 0 as on the cpu target


CHIP = {"loihi_lif": Compartment("loihi_lif", _lif, _floor_refusal), "loihi_spiking_relu": Compartment("loihi_spiking_relu", _relu)}

# ensemble neuron kinds on the chip -> the compartment each runs as (a kind's hardware["loihi"] names it)
NEURON_KERNELS: Table[Compartment] = Table(
    "neuron kind", "loihi",
    otherwise="a Loihi 1 compartment is a spiking LIF (a leak, a threshold, a refractory delay): it has no rate "
              "neurons and no adaptation current; use lif, spiking_relu, loihi_lif or loihi_spiking_relu")
for _name, _c in CHIP.items():
    NEURON_KERNELS.register(_name, _c)
for _k in NEURONS.values():
    if _k.hardware.get("loihi") in CHIP:
        NEURON_KERNELS.register(_k.name, CHIP[_k.hardware["loihi"]])


def chip_neuron(neuron):
    """The neuron as its chip kind (lif's tau_rc, tau_ref and min_voltage kept)."""
    return retyped(neuron, NEURON_KERNELS[neuron.kind].chip_kind)


def run(graph: Graph, ctx) -> Graph:
    split = chips.require(graph, "loihi_neurons", "loihi_split", ctx.source).partition
    on_chip, layers = set(split.chip), set(split.layers)
    ops = []
    for o in graph.ops:
        mapped = (o.name in on_chip or (o.name in layers and isinstance(o, LayerNeuron))) and \
            NEURON_KERNELS[o.neuron.kind].chip_kind != o.neuron.kind
        if mapped and isinstance(o, LayerNeuron):
            o = dataclasses.replace(o, neuron=chip_neuron(o.neuron))
        elif mapped:
            rates, intercepts = default_tuning(o.neuron.kind)  # the written kind's
            o = dataclasses.replace(o, neuron=chip_neuron(o.neuron), max_rates=o.max_rates or rates,
                                    intercepts=o.intercepts or intercepts)
        ops.append(o)
    return graph.replace_ops(ops)
