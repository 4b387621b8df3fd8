"""Placement: which objects run on the chip and which on the host, and the interface between them.

Every ensemble goes on the chip unless the spec names it in ``targets: loihi:
on_host:`` or the chip cannot run it; then it runs on the host (the ``cpu``
engine, in the emulator's step loop), and the compile says so with an info
diagnostic NS440 per object (``strict: true`` makes an automatic move an
error, NS441). The chip cannot run, so these go to the host:

- ensembles of a neuron kind the chip has no compartment for (rate neurons,
  adaptation), read from the chip's neuron table;
- ensembles whose summed input is probed (a compartment's current is not
  readable), that the host drives into their neuron currents or that drive a
  host ensemble's neuron currents (full weights or ``.neurons``), whose input
  synapses are not lowpasses or differ (a Loihi 1 block has one input filter),
  or whose chip -> host readouts need a filter other than a lowpass;
- an input projection onto the hypersphere is a nonlinear map of the filtered
  input: where every connection into the ensemble comes from the host, the host
  computes it (filters, sums, projects) and sends the projected vector to the
  ensemble, which stays on the chip; otherwise the ensemble goes to the host;
- layers of a stack (:mod:`.layers`): the chip runs a stack's layers after
  its last host layer, from its first layer where none is on the host (the
  host then sends the stack's input values as on/off spikes); lif and
  spiking_relu layers run as loihi_lif and loihi_spiking_relu (pass
  loihi_neurons). On the host: layers named in ``on_host`` and those before
  them (``vision.layer0``: the paper's rover with its first 1x1 convolution
  off the chip, whose spikes are then the chip's input), layers of a kind the
  chip lacks (conv1d, rate neurons, a voltage floor other than 0 or none) and
  those before them, up to the next spiking layer; the first spiking layer
  where the first table would read more on/off inputs than a core's axons or
  the stack's input is another stack's output. The whole stack runs on the host when it is named, when no
  spiking layer is left for the chip, when a segment between two layers is too
  large to expand, or when its output feeds anything but connections and
  probes, a learned connection, neuron currents or a function.

Sources, sinks, nodes and the connections between host objects are on the host
by nature (no diagnostic). Interface connections: host -> chip (sent as on/off
spikes), chip -> host (read out of non-spiking compartments) and chip -> chip
(decode neurons or full weights).
"""

from __future__ import annotations

from ...ir import PES, Connection, Ensemble, Graph, Probe
from ...ir.layers import LayerNeuron, LayerOp
from ...kinds.synapses import kind_of
from .chip import OnHost, Partition
from .layers import MAX_EXPANDED, chip_refusal, expanded_size, fan_in, segments, single_conv
from .passes.loihi_neurons import NEURON_KERNELS
from .synapses import SYNAPSE_KERNELS

FIRST_SPIKES = "it turns the stack's input (host values) into spikes, and the chip takes that layer's spikes"


def _ms(tau) -> str:
    return "none" if tau is None else f"{tau * 1e3:g} ms" if isinstance(tau, (int, float)) else str(tau)


def _chip_synapse(syn) -> str | None:
    """Why a chip compartment cannot filter with ``syn`` (None: it can)."""
    kind = kind_of(syn)
    if kind is None or kind[0] in SYNAPSE_KERNELS:
        return None
    return f"its {kind[0]} synapse: " + (SYNAPSE_KERNELS.refusal(kind[0]) or "the chip has no such filter")


def block_synapse(ins: list[Connection]):
    """The input filter of an ensemble's block: the shortest lowpass of the connections into it (None: none has
    one). A connection with another synapse goes through relay compartments that filter with its own synapse
    (pass loihi_groups): the relayed signal is filtered by both, so the block's shortest keeps that small."""
    taus = [c.synapse for c in ins if isinstance(c.synapse, (int, float))]
    return min(taus) if taus else (ins[0].synapse if ins else None)


def relayed(graph: Graph, chip) -> tuple[str, ...]:
    """The connections into chip ensembles whose synapse is not their block's (they go through relays)."""
    into: dict[str, list[Connection]] = {}
    for c in graph.of_type(Connection):
        if c.post in chip:
            into.setdefault(c.post, []).append(c)
    ens = graph.by_name()
    out = []
    for post, ins in into.items():
        if ens[post].projection is not None:  # the host filters each connection before projecting
            continue
        tau = block_synapse(ins)
        out += [c.name for c in ins if c.synapse != tau]
    return tuple(out)


def stacks(graph: Graph) -> dict[str, list[LayerOp]]:
    """The layer ops of every stack, by stack name."""
    out: dict[str, list[LayerOp]] = {}
    for o in graph.ops:
        if isinstance(o, LayerOp) and o.stack:
            out.setdefault(o.stack, []).append(o)
    return out


def object_names(graph: Graph) -> set[str]:
    """What ``on_host`` may name: ensembles, layer stacks and their layers (``stack.layerI``)."""
    names = {e.name for e in graph.of_type(Ensemble)}
    for stack, ops in stacks(graph).items():
        names.add(stack)
        names.update(f"{stack}.layer{o.layer}" for o in ops if o.layer >= 0)
    return names


def _stack_path(stack: str, layer_ops: list[LayerOp]) -> str:
    first = next((o for o in layer_ops if o.layer >= 0), layer_ops[0])
    return (first.path or stack).split(".stack")[0]


def stack_placement(graph: Graph, on_host: tuple[str, ...] = (), max_fan_in: int | None = None
                    ) -> tuple[list[str], list[OnHost]]:
    """(the layer ops of every stack that run on the chip, in graph order; the layers or stacks on the host).
    ``max_fan_in``: a core's input axons; a layer whose expanded table reads more pre neurons runs on the host."""
    readers: dict[str, list] = {}
    for o in graph.ops:
        for s in o.reads:
            readers.setdefault(s, []).append(o)
    chip_ops: list[str] = []
    moved: list[OnHost] = []
    writers = {s: o for o in graph.ops for s in o.writes}
    for stack, layer_ops in stacks(graph).items():
        path = _stack_path(stack, layer_ops)

        def whole(reason: str, forced: bool = False) -> None:
            moved.append(OnHost(name=stack, path=path, what="layers", reason=reason, forced=forced))

        if stack in on_host:
            whole("named in targets: loihi: on_host", True)
            continue
        out = readers.get(stack, [])
        other = next((o for o in out if not isinstance(o, (Connection, Probe))), None)
        odd = next((c for c in out if isinstance(c, Connection) and (c.learned or c.post_neurons or c.function)), None)
        if other is not None:
            whole(f"its output feeds '{other.name}' in the same step, which only the host can read")
            continue
        if odd is not None:
            whole(f"connection '{odd.name}' from it " + ("learns" if odd.learned else "drives neuron currents"
                                                         if odd.post_neurons else "computes a function")
                  + "; the chip sends a stack's output as a linear map only")
            continue
        by_layer: dict[int, list[LayerOp]] = {}
        for o in layer_ops:
            if o.layer >= 0:
                by_layer.setdefault(o.layer, []).append(o)
        forced = {i for i in by_layer if f"{stack}.layer{i}" in on_host}
        refused = {i: r for i, ops in by_layer.items() for r in [next((x for x in map(chip_refusal, ops) if x), None)]
                   if r}
        refused = {**probed_off_chip(graph, stack, by_layer), **refused}
        spiking = [i for i in sorted(by_layer) if any(isinstance(o, LayerNeuron) and o.neuron.spiking
                                                      for o in by_layer[i])]
        first_why = None if forced or refused else _first_layer_refusal(layer_ops, writers, max_fan_in)
        if first_why and spiking:
            refused[spiking[0]] = first_why
        last = max(forced | set(refused), default=-1)
        boundary = -2 if last < 0 else next((i for i in spiking if i >= last), None)  # -2: the chip takes all
        chip_list = [o for o in layer_ops if boundary is not None and o.layer > boundary]
        segs, readout = segments(chip_list)
        if not segs:
            why = refused.get(last) or ("named in targets: loihi: on_host" if last in forced else "")
            whole(f"no spiking layer is left for the chip after {stack}.layer{last} ({why})" if last >= 0 else
                  "it has no spiking layer for the chip", not refused and last in forced)
            continue
        big = next((seg for seg in [s for s, _ in segs] + [readout] if seg and single_conv(seg) is None
                    and expanded_size(seg) > MAX_EXPANDED), None)
        if big is not None:
            whole(f"the layers from '{big[0].name}' compose into a {expanded_size(big):,}-entry table, over the "
                  f"{MAX_EXPANDED:,} nspec expands")
            continue
        # a convolution's blocks read their receptive fields only; any other table reads every pre neuron, as
        # does the readout from the last layer
        wide = next((seg for seg in [s for s, _ in segs] if max_fan_in and single_conv(seg) is None
                     and fan_in(seg) > max_fan_in), None)
        if wide is None and max_fan_in and segs[-1][1].size > max_fan_in:
            wide = [segs[-1][1]]
        if wide is not None:
            n = fan_in(wide) if not isinstance(wide[0], LayerNeuron) else wide[0].size
            whole(f"a table from '{wide[0].name}' reads {n:,} neurons, over the {max_fan_in:,} input axons of a core")
            continue
        chip_ops += [o.name for o in chip_list]
        for i in sorted(by_layer):
            if i > boundary:
                break
            name = f"{stack}.layer{i}"
            if i in forced:
                reason = "named in targets: loihi: on_host"
            elif i in refused:
                reason = refused[i]
            elif i < last:
                reason = (f"{stack}.layer{last} after it runs on the host; the chip runs the layers after the last "
                          "host layer")
            else:
                reason = f"the chip takes spikes: the host runs up to the next spiking layer after {stack}.layer{last}"
            o = by_layer[i][0]
            moved.append(OnHost(name=name, path=(o.path or name), what="layer", reason=reason, forced=i in forced))
    return chip_ops, moved


def probed_off_chip(graph: Graph, stack: str, by_layer: dict[int, list[LayerOp]]) -> dict[int, str]:
    """Layer -> why it runs on the host, for each layer with a probed signal the chip does not hold: on the
    chip a layer is its neurons' spikes; its weighted sum and a layer without neurons live in synapse tables."""
    probed = {p.target for p in graph.of_type(Probe)} - {stack}  # the stack's output: a readout
    out = {}
    for i, ops in by_layer.items():
        hidden = next((o.output for o in ops if o.output in probed and not isinstance(o, LayerNeuron)), None)
        if hidden is not None:
            what = ("the weighted sum before its neurons (kind: input)" if any(
                isinstance(o, LayerNeuron) and o.input == hidden for o in ops) else "a layer without neurons")
            out[i] = (f"a probe of {stack}.layer{i} reads {what}; on the chip a layer holds only its neurons' "
                      "spikes, the rest lives in synapse tables")
    return out


def _first_layer_refusal(layer_ops: list[LayerOp], writers: dict, max_fan_in: int | None) -> str | None:
    """Why the chip cannot take a stack's input itself (the host then runs its first spiking layer and sends
    that layer's spikes), or None: the host sends the input's values as on/off spikes (:func:`onoff_input`)."""
    first = layer_ops[0]
    src = writers.get(first.input)
    if isinstance(src, LayerOp):
        return (f"its input is the output of layer stack '{src.stack}', which reaches the chip only as the spikes "
                "of a host layer")
    seg, _ = segments(layer_ops)
    ops = seg[0][0] if seg else []
    if ops and single_conv(ops) is None and max_fan_in and 2 * fan_in(ops) > max_fan_in:
        n = fan_in(ops)
        return (f"{FIRST_SPIKES}: its table would read the stack's {n:,} input values as {2 * n:,} on/off spike "
                f"inputs, over the {max_fan_in:,} input axons of a core")
    return None


def chip_stacks(graph: Graph, layers: tuple[str, ...] | list[str]) -> set[str]:
    """The stacks whose output the chip computes (those with layer ops on chip)."""
    ops = graph.by_name()
    return {ops[n].stack for n in layers}


def assign(graph: Graph, on_host: tuple[str, ...] = (), max_fan_in: int | None = None
           ) -> tuple[frozenset[str], frozenset[str], list[OnHost]]:
    """(chip ensembles, those of them projected on the host, what went to the host and why)."""
    ops = graph.by_name()
    ens = {e.name: e for e in graph.of_type(Ensemble)}
    conns = graph.of_type(Connection)
    on_chip_stacks = chip_stacks(graph, stack_placement(graph, on_host, max_fan_in)[0])
    into: dict[str, list[Connection]] = {n: [] for n in ens}
    for c in conns:
        if c.post in into:
            into[c.post].append(c)
    moved: dict[str, OnHost] = {}

    def move(name: str, reason: str, forced: bool = False) -> None:
        moved.setdefault(name, OnHost(name=name, path=ops[name].path or name, what="ensemble", reason=reason,
                                      forced=forced))

    for name in ens:
        if name in on_host:
            move(name, "named in targets: loihi: on_host", forced=True)
    for name, e in ens.items():
        if e.neuron.kind not in NEURON_KERNELS:
            move(name, f"its {e.neuron.kind} neurons: " + (NEURON_KERNELS.refusal(e.neuron.kind) or ""))
        elif NEURON_KERNELS[e.neuron.kind].refusal(e.neuron.params()):
            move(name, NEURON_KERNELS[e.neuron.kind].refusal(e.neuron.params()))
    for p in graph.of_type(Probe):
        owner = p.target.split(".")[0]
        if owner in ens and p.target.endswith(".in"):
            move(owner, "its summed input is probed, and a compartment's input current cannot be read out")
    changed = True
    while changed:  # moving one ensemble changes which connections cross; repeat until nothing moves
        changed = False
        chip = {n for n in ens if n not in moved}
        for name in sorted(chip):
            e, ins = ens[name], into[name]
            from_chip = [c for c in ins if (c.from_ensemble and c.pre in chip) or c.pre in on_chip_stacks]
            why = None
            if e.projection is not None:
                if from_chip or any(c.post_neurons for c in ins):
                    why = ("its input projection: the host computes a projection only of host inputs into the "
                           "ensemble's decoded input, and " + (f"chip ensemble '{from_chip[0].pre}' feeds it"
                                                                 if from_chip else "a connection drives its neurons"))
            else:
                host_neurons = [c for c in ins if (c.post_neurons or c.solver.weights) and c.pre not in chip]
                bad = next((b for b in (_chip_synapse(c.synapse) for c in ins) if b), None)
                tau = block_synapse(ins)
                odd = [c for c in ins if c.synapse != tau and (c.post_neurons or c.solver.weights)]
                if host_neurons:
                    why = f"the host would drive its neuron currents (connection from '{host_neurons[0].pre}')"
                elif bad:
                    why = bad
                elif odd:
                    why = (f"connections into it have synapses {', '.join(sorted({_ms(c.synapse) for c in ins}))}; "
                           f"a Loihi 1 block has one input filter, and connection '{odd[0].name}' goes into its "
                           "neuron currents, so no relay can carry its own filter")
            out = [c for c in conns if c.from_ensemble and c.pre == name and c.post not in chip]
            to_neurons = [c for c in out if c.post_neurons or c.solver.weights]
            if why is None and to_neurons:
                why = (f"its connection into the neuron currents of host ensemble '{to_neurons[0].post}' "
                       "(the chip reads out decoded values only)")
            if why is None:
                why = next((f"a readout to the host through {b}" for b in (_chip_synapse(c.synapse) for c in out)
                            if b), None)
            if why is not None:
                move(name, why)
                changed = True
    chip = frozenset(n for n in ens if n not in moved)
    projected = frozenset(n for n in chip if ens[n].projection is not None)
    out = list(moved.values())
    for n in sorted(projected):
        out.append(OnHost(name=f"{n}.projection", path=ens[n].path or n, what="projection", forced=False,
                          reason="the input projection onto the hypersphere is a nonlinear map of the filtered "
                                 "input; the host computes it from the host inputs and sends the projected vector"))
    out += stack_placement(graph, on_host, max_fan_in)[1]
    return chip, projected, out


def partition(graph: Graph, on_host: tuple[str, ...] = (), max_fan_in: int | None = None) -> Partition:
    """Where every op of the graph runs (the module docstring's rules)."""
    chip, projected, moved = assign(graph, on_host, max_fan_in)
    layers = stack_placement(graph, on_host, max_fan_in)[0]
    on_chip_layers, stacks_on_chip = set(layers), chip_stacks(graph, layers)
    s = {k: [] for k in ("host", "host_to_chip", "chip_to_host", "chip_to_chip", "chip_probes", "learning")}
    learned_on_chip = {c.name for c in graph.of_type(Connection) if c.learned and c.from_ensemble and c.pre in chip}
    ops = graph.by_name()
    chip_layer_out = {ops[n].output for n in layers if isinstance(ops[n], LayerNeuron)}  # spikes, probed on chip
    for o in graph.ops:
        if (isinstance(o, Ensemble) and o.name in chip) or o.name in on_chip_layers:
            continue
        if isinstance(o, Connection) and o.pre in stacks_on_chip:  # a chip stack's output: folded or read out
            s["chip_to_chip" if o.post in chip else "host"].append(o.name)
        elif isinstance(o, Connection):
            pre_chip, post_chip = o.from_ensemble and o.pre in chip, o.post in chip
            if pre_chip and post_chip:
                s["chip_to_chip"].append(o.name)
            elif pre_chip:
                s["chip_to_host"].append(o.name)
            elif post_chip:
                s["host_to_chip"].append(o.name)
            else:
                s["host"].append(o.name)
        elif isinstance(o, Probe) and o.target.split(".")[0] in chip and o.target.endswith((".act", ".state", ".in")):
            s["chip_probes"].append(o.name)
        elif isinstance(o, Probe) and o.target in chip_layer_out:
            s["chip_probes"].append(o.name)
        elif isinstance(o, PES) and o.connection in learned_on_chip:
            s["learning"].append(o.name)
        else:
            s["host"].append(o.name)
    names = tuple(o.name for o in graph.ops if o.name in chip)
    return Partition(chip=names, **{k: tuple(v) for k, v in s.items()},
                     projected=tuple(n for n in names if n in projected), moved=tuple(moved),
                     relayed=relayed(graph, chip), layers=tuple(layers))


def host_ops(graph: Graph) -> frozenset[str]:
    """The ops the host runs (its cpu engine's tables judge them): the partition's host part, and the
    connections into projected ensembles (the host filters and sums them before projecting)."""
    from .chip import get

    chip = get(graph)
    p = chip.partition if chip is not None else partition(graph)
    projected = set(p.projected)
    ops = graph.by_name()
    return frozenset(p.host) | {n for n in p.host_to_chip if ops[n].post in projected}
