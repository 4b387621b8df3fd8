"""Lint rules of layer stacks. W115: the accuracy a stack loses to the chip's rate curve, predicted from data.

A neuron layer computes y = G(s u) / s. On Loihi, G(J) = 1 / (dt ceil(1 / (J dt))): rates snap to
1/(k dt) and stop at 1/dt, so where s u reaches a tenth of 1/dt the levels are more than 10% apart and
from 1/dt on every unit gives the same. Run on samples of the stack's input (its calibration data, or
``lint: {data: ...}``) once through the model's curves and once through the chip's, the difference is
what a long presentation of each sample gives on the chip (spike counts average to the curve), before
the chip's fixed-point weights: the predicted loss (docs/calibration.md)."""

from __future__ import annotations

import numpy as np

from .. import ir
from ..calibration import chip_curve, ideal, run_stack, stack_ops
from ..diagnostics import NSpecError
from ..ir import layers as L
from ..kinds.neurons import NEURONS
from ..schema import models as m
from . import Context, rule

MAX_CLASS_CHANGE = 0.01  # W115: share of samples whose class (the output's argmax) may change
MAX_OUTPUT_ERROR = 0.1  # W115, a stack with one output: its relative RMS error


def _chip_kind(ctx: Context, o: L.LayerNeuron) -> str | None:
    """The kind whose curve the chip fires at: a chip kind itself (it snaps), or the one it maps to on loihi."""
    kind = NEURONS[o.neuron.kind]
    if kind.unsnapped is not None:
        return kind.name
    return kind.hardware.get("loihi") if ctx.for_target("loihi") else None


def _data(ctx: Context, stack: m.LayerStack):
    """(the data's samples entry, the labels key) the stack names for the lint, or None."""
    lint = stack.lint or m.LayerLint()
    if lint.data is not None:
        return lint.data, lint.labels
    if isinstance(stack.scale_firing_rates, m.Calibrate):
        return stack.scale_firing_rates.calibrate, lint.labels
    return None


def _samples(ctx: Context, name: str, data, labels):
    from .. import files
    from ..lower import read_file, stack_samples

    x = stack_samples(data, ctx.ls.base_dir, ctx.ls.root, ctx.ls.facts.layer_shapes[name][0])
    y = None
    if labels is not None:
        y = read_file(lambda f: files.read_array(f, labels), data.file, ctx.ls.base_dir, ctx.ls.root, "NS304")
        y = np.asarray(y).reshape(-1)  # its length the checks confirmed
    return x, y


def prediction(ops, x, dt: float, kinds: dict[str, str], y=None) -> dict:
    """What the chip's rate curve does to a stack on samples x (see the module docstring)."""
    want, cur = run_stack(ops, x, ideal)

    def curve(o, u):
        return chip_curve(dt, kinds[o.name])(o, u) if o.name in kinds else ideal(o, u)

    got, _ = run_stack(ops, x, curve)
    out = {"output_error": float(np.sqrt(np.mean((got - want) ** 2) / max(np.mean(want ** 2), 1e-300))),
           "class_change": float(np.mean(got.argmax(1) != want.argmax(1))) if want.shape[1] > 1 else None,
           "layers": {}}
    if y is not None and want.shape[1] > 1:
        out["accuracy"] = (float(np.mean(want.argmax(1) == y)), float(np.mean(got.argmax(1) == y)))
    for o in ops:
        if o.name in kinds:
            J = o.scale * cur[o.name]
            on = J[J > 0]
            out["layers"][o.layer] = (float(np.mean(on >= 1 / dt)) if on.size else 0.0,
                                      float(np.mean(on > 0.1 / dt)) if on.size else 0.0)
    return out


def _message(p: dict, dt: float) -> tuple[str, list[str]]:
    if "accuracy" in p:
        a, b = p["accuracy"]
        head = f"predicted accuracy on the chip's rate curve {b:.3f}, the model's {a:.3f} (a loss of {a - b:.3f})"
    elif p["class_change"] is not None:
        head = f"predicted: {p['class_change']:.1%} of the samples change class on the chip's rate curve"
    else:
        head = f"predicted output error on the chip's rate curve {p['output_error']:.1%} (relative RMS)"
    rows = [f"layer{i}: {sat:.1%} of its active units saturate at {1 / dt:.0f} Hz, {coarse:.1%} fire above "
            f"{0.1 / dt:.0f} Hz, where the chip's rate levels 1/(k dt) are more than 10% apart"
            for i, (sat, coarse) in p["layers"].items()]
    return head + f"; output error {p['output_error']:.1%}", rows


def _finding(p: dict) -> bool:
    if "accuracy" in p:
        return p["accuracy"][0] - p["accuracy"][1] > MAX_CLASS_CHANGE
    if p["class_change"] is not None:
        return p["class_change"] > MAX_CLASS_CHANGE
    return p["output_error"] > MAX_OUTPUT_ERROR


@rule("W115", "chip-rate-curve",
      "a layer stack's scale puts layers in the coarse top of the chip's rate curve: the loss predicted from data")
def chip_rate_curve(ctx: Context):
    dt = ctx.graph.dt
    for name, stack in ctx.ls.spec.layers.items():
        ops = stack_ops(ctx.graph.ops, name)
        kinds = {o.name: k for o in ops if isinstance(o, L.LayerNeuron) for k in [_chip_kind(ctx, o)] if k}
        found = _data(ctx, stack)
        if not kinds or found is None:
            continue
        try:
            x, y = _samples(ctx, name, *found)
        except NSpecError:
            continue  # the checks report the data file
        p = prediction(ops, x, dt, kinds, y)
        if _finding(p):
            head, rows = _message(p, dt)
            yield ctx.warn("W115", head, ("layers", name, "scale_firing_rates"), *rows,
                           "calibrate the scales from data: scale_firing_rates: {calibrate: {file: DATA.npz}} "
                           "(docs/calibration.md)")


__all__ = ["prediction"]
