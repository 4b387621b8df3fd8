"""What would be loaded onto the board, and the resource report.

``board.json``: chips -> cores -> blocks; per block its compartment
configuration (du, dv, refractory delay, vmin, vth mantissa/exponent) and bias
mantissas with their exponent; synapse tables (pre, post block, weight
mantissas and exponent; tables over 65,536 weights are stored in
``board.npz`` under their name); axon maps (each source population's targets
with their cores); host inputs and readouts. ``resources.json`` and the text
report give per-core use against the profile; ``report.html`` draws it.
"""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np

from . import chip as chips
from .profile import RESOURCES

INLINE_WEIGHTS = 65536


def _chip(graph) -> chips.Chip:
    return chips.get(graph)


def resources(graph) -> dict:
    chip = _chip(graph)
    place, split = chip.placement, chip.partition
    per_core = [{"chip": c.chip, "core": c.core, "blocks": list(c.blocks), "use": dataclasses.asdict(c.use)}
                for c in place.cores]
    total = {r: sum(c["use"][r] for c in per_core) for r in RESOURCES}
    return {
        "profile": chip.profile,
        "allocator": place.allocator, "status": place.status,
        "cores": place.n_cores, "chips": place.n_chips, "lower_bound_cores": place.lower_bound,
        "blocks": len(chip.blocks), "compartments": chip.n_compartments, "total": total,
        "capacity_per_core": dataclasses.asdict(place.capacity),
        "per_core": per_core,
        "host": list(split.host), "chip": list(split.chip),
        "host_to_chip": list(split.host_to_chip), "chip_to_host": list(split.chip_to_host),
        "chip_to_chip": list(split.chip_to_chip),
        "placement": placement(chip),
    }


def placement(chip: chips.Chip) -> list[dict]:
    """Where each object went: chip ensembles with the cores holding their blocks, then what runs on the host
    although the chip could hold its kind of object, with the reason (pass loihi_split)."""
    where: dict[str, list[str]] = {}
    for c in chip.placement.cores:
        for b in c.blocks:
            where.setdefault(b.rsplit("[", 1)[0], []).append(f"{c.chip}.{c.core}")
    rows = [{"object": n, "where": "chip", "cores": sorted(set(where.get(n, []))), "reason": "", "forced": False}
            for n in chip.partition.chip]
    for g in chip.groups:  # the layers of chip stacks: stack.layerI, by the LayerNeuron op each group runs
        if g.kind == "layer":
            stack, layer = g.name.split(":")[0], g.name.split(":")[1]
            rows.append({"object": f"{stack}.{layer}", "what": "layer", "where": "chip",
                         "cores": sorted(set(where.get(g.name, []))), "reason": "", "forced": False})
    rows += [{"object": m.name, "what": m.what, "path": m.path, "where": "host", "cores": [], "reason": m.reason,
              "forced": m.forced} for m in chip.partition.moved]
    return rows


def text_report(graph) -> str:
    r = resources(graph)
    chip = _chip(graph)
    cap = r["capacity_per_core"]
    lines = [f"loihi: profile {r['profile']}, {r['cores']} core(s) on {r['chips']} chip(s) "
             f"(lower bound {r['lower_bound_cores']}), {r['blocks']} block(s), {r['compartments']} compartments; "
             f"allocator {r['allocator']}: {r['status']}"]
    chip_layers = [p["object"] for p in r["placement"] if p.get("what") == "layer" and p["where"] == "chip"]
    lines.append("  on chip: " + (", ".join(r["chip"] + chip_layers) or "nothing"))
    lines.append("  on host: " + (", ".join(r["host"]) or "nothing"))
    lines.append("  placement:")
    for p in r["placement"]:
        if p["where"] == "chip":
            lines.append(f"    {p['object']} -> chip, core(s) {', '.join(p['cores'])}")
        else:
            how = "on_host" if p["forced"] else "automatic"
            lines.append(f"    {p['object']} ({p['what']}) -> host ({how}): {p['reason']}")
    kinds = {}
    for g in chip.groups:
        kinds.setdefault(g.kind, []).append(g.n)
    spikes = sum(i.n for i in chip.inputs if i.spikes)
    lines.append("  interface: " + f"{len(r['host_to_chip'])} host->chip (on/off spike inputs, "
                 f"{sum(i.n for i in chip.inputs if not i.spikes)} generators"
                 + (f"; {spikes} host layer neurons' spikes" if spikes else "")
                 + f"), {len(r['chip_to_host'])} chip->host "
                 f"({sum(kinds.get('readout', []))} readout compartments), {len(r['chip_to_chip'])} chip->chip "
                 f"({sum(kinds.get('decode', []))} decode neurons)")
    short = {"compartments": "cx", "input_axons": "in-ax", "output_axons": "out-ax", "synapse_words": "syn-w"}
    lines.append("  core      " + "  ".join(f"{short[k]:>12}" for k in short) + "  blocks")
    for c in r["per_core"]:
        cells = "  ".join(f"{c['use'][k]:>5}/{cap[k]:<5}"[:12].rjust(12) for k in short)
        lines.append(f"  {c['chip']}.{c['core']:<6} {cells}  {', '.join(c['blocks'])}")
    slim = {k: v for k, v in r.items() if k not in ("per_core", "host", "chip", "placement")}
    lines.append("resources (JSON): " + json.dumps(slim, separators=(",", ":")))
    from .bounds import text as bounds_text

    return "\n".join(lines) + "\n" + bounds_text(graph) + predicted_cost_text(graph)


def predicted_cost(graph) -> dict:
    """The cost model's estimate from predicted firing rates (:func:`.energy.predict`), before anything runs."""
    from . import energy

    chip = _chip(graph)
    prof = chips.profile_of(chip)
    cost = energy.estimate(chip, prof, energy.predict(chip, prof, energy.predicted_rates(graph, chip)))
    missing = energy.unpredicted(graph, chip)
    return {**cost, "not_predicted": missing} if missing else cost


def predicted_cost_text(graph) -> str:
    from . import energy

    return energy.text(predicted_cost(graph)) + ("  (nspec run --target loihi counts the events and writes "
                                                  "cost.json; docs/cost.md: the model and its sources)\n")


def _plain(v):
    """A JSON value: arrays as lists, tuples as lists."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    return list(v) if isinstance(v, tuple) else v


def _record(obj) -> dict:
    return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def _block(b: chips.Block, g: chips.Group, where: tuple[int, int], vth_exp: int) -> dict:
    cfg = {"du": g.du, "dv": g.dv, "refractory_delay": g.ref, "vmin": g.vmin, "spiking": g.spiking}
    if b.vth is not None:
        cfg["vth"] = {"mantissa": int(b.vth_mant), "exp": vth_exp}
    entry = {"name": b.name, "group": b.group, "kind": g.kind, "chip": where[0], "core": where[1],
             "compartments": [g.offset + b.lo, g.offset + b.hi], "compartment_config": cfg}
    if b.vth is not None:
        entry["bias"] = {"mantissas": b.bias_mant.tolist(), "exp": int(b.bias_exp)}
    else:
        entry["readout_scale"] = b.scale
    return entry


def board(graph) -> tuple[dict, dict[str, np.ndarray]]:
    chip = _chip(graph)
    fmt = chips.profile_of(chip)["formats"]
    groups = {g.name: g for g in chip.groups}
    where = {b: (c.chip, c.core) for c in chip.placement.cores for b in c.blocks}
    arrays: dict[str, np.ndarray] = {}
    blocks = [_block(b, groups[b.group], where[b.name], fmt["vth_exp"]) for b in chip.blocks]
    tables, axons = [], {}
    for t in chip.synapses:
        conv = isinstance(t, chips.ConvSynapseTable)
        w = t.kernel if conv else t.w
        e = {"name": t.name, "connection": t.conn, "pre": t.pre, "post_block": t.block,
             "learned": t.learned, "format": {"mantissa_limit": fmt["weight_mantissa"],
                                              "exp": t.exp.tolist(),  # one, or one per pre column
                                              "acc_weight": "m * 2^(7 + exp)"},
             "shape": list(w.shape)}
        if conv:  # shared weights: the kernel (kh, kw, C, F) once, and how pre pixels reach the block's rows
            e["convolution"] = {"rows": [t.lo, t.hi], "in_shape": list(t.in_shape), "out_shape": list(t.out_shape),
                                "strides": list(t.strides), "pads": list(t.pads), "axons": "one per pre pixel"}
        if w.size <= INLINE_WEIGHTS:
            e["mantissas"] = w.tolist()
        else:
            arrays[t.name] = w
            e["mantissas"] = {"npz": "board.npz", "key": t.name}
        tables.append(e)
        ax = axons.setdefault(t.pre, {"source": t.pre, "kind": t.pre_kind, "targets": []})
        ax["targets"].append({"table": t.name, "block": t.block, "chip": where[t.block][0],
                              "core": where[t.block][1]})
    cores = {}
    for c in chip.placement.cores:
        cores.setdefault(c.chip, []).append({"core": c.core, "blocks": list(c.blocks),
                                             "use": dataclasses.asdict(c.use)})
    doc = {"format": "nspec-loihi-board/1", "profile": chip.profile, "dt": chip.dt,
           "chips": [{"chip": k, "cores": v} for k, v in sorted(cores.items())], "blocks": blocks,
           "synapse_tables": tables, "axon_maps": list(axons.values()),
           "host_inputs": [_record(i) for i in chip.inputs], "readouts": [_record(r) for r in chip.readouts],
           "learning": [_record(L) for L in chip.learning]}
    return doc, arrays


def html_report(graph) -> str:
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("nspec.targets.loihi", "templates"),
                             autoescape=jinja2.select_autoescape(["html"]))
    r = resources(graph)
    return env.get_template("report.html").render(r=r, name=graph.name, resources=RESOURCES)


def artifact_files(graph) -> dict[str, str | bytes]:
    doc, arrays = board(graph)
    files: dict[str, str | bytes] = {
        "board.json": json.dumps(doc, indent=1, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)),
        "resources.json": json.dumps(resources(graph), indent=1),
        "report.html": html_report(graph),
    }
    if arrays:
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        files["board.npz"] = buf.getvalue()
    return files
