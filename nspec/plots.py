"""Figures of probe data, spike rasters, overlays and tuning curves.

Every helper returns a :class:`matplotlib.figure.Figure` built directly (no pyplot
state, no backend switch), so it shows inline in a notebook and the CLI saves it
with :func:`save` in any of :data:`FORMATS`.
"""

from __future__ import annotations

from typing import BinaryIO, Mapping, Sequence

import numpy as np

FORMATS = ("png", "svg", "pdf")
MAX_RASTER_ROWS = 200
MAX_LEGEND = 8  # dimensions named in a legend; wider probes get a count in the axis label
WHAT_LABEL = {"output": "decoded", "spikes": "spikes", "voltage": "voltage", "input": "input current"}


def new_figure(width: float = 8.0, height: float = 3.2):
    """A Figure not attached to pyplot (shown inline by Jupyter, saved with :func:`save`)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def save(fig, f: BinaryIO | str, fmt: str = "png", dpi: int = 120) -> None:
    """Write ``fig`` to the file ``f`` as png, svg or pdf."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    fig.savefig(f, format=fmt, dpi=dpi)


def title(probe: str, what: str = "output", synapse: float | None = None, spec: str | None = None,
          target: str | None = None) -> str:
    """"channel · b_out (decoded, 10 ms) · cpu": the spec, the probe with its kind and filter, the target."""
    detail = [WHAT_LABEL.get(what, what)]
    if synapse:
        detail.append(f"{synapse * 1e3:g} ms")
    return " · ".join([*([spec] if spec else []), f"{probe} ({', '.join(detail)})", *([target] if target else [])])


def dim_labels(size: int, labels: Sequence[str] | None = None, var: str = "x") -> list[str]:
    """Legend entries: the object's own labels where it has them, else x[0], x[1], ..."""
    if labels is not None and len(labels) == size:
        return [str(s) for s in labels]
    return [f"{var}[{i}]" for i in range(size)]


def _first_copy(data: np.ndarray) -> tuple[np.ndarray, str]:
    """Batched data (B, steps, size) from the torch target shows copy 0."""
    data = np.asarray(data)
    if data.ndim == 3:
        return data[0], f" (copy 0 of {data.shape[0]})"
    return data.reshape(len(data), int(np.prod(data.shape[1:]))), ""  # (0, size) too: a probe with no samples


def _no_samples(ax) -> None:
    ax.text(0.5, 0.5, "no samples recorded\n(sample_every is longer than the run)", ha="center", va="center",
            transform=ax.transAxes, fontsize=9)


def _lines(ax, t, data, labels, **kw) -> list:
    lines = ax.plot(t, data, lw=1, **kw)
    for line, label in zip(lines, labels):
        line.set_label(label)
    return lines


def _legend(ax, n: int) -> None:
    if n <= MAX_LEGEND * 2:
        ax.legend(loc="upper right", fontsize=7, ncol=min(4, max(1, n)))


def probe_figure(t: np.ndarray, data: np.ndarray, probe: str, what: str = "output", *, synapse: float | None = None,
                 spec: str | None = None, target: str | None = None, labels: Sequence[str] | None = None):
    """One probe over time; spike probes become a :func:`raster_figure`."""
    if what == "spikes" and len(np.asarray(data)):
        return raster_figure(t, data, probe, spec=spec, target=target)
    data, batch = _first_copy(data)
    fig = new_figure()
    ax = fig.add_subplot()
    if not len(data):
        _no_samples(ax)
    shown = data[:, :MAX_LEGEND] if data.shape[1] > MAX_LEGEND else data
    _lines(ax, t, shown, dim_labels(data.shape[1], labels)[:shown.shape[1]])
    _legend(ax, shown.shape[1])
    ax.set_ylabel(WHAT_LABEL.get(what, what) + (f" ({shown.shape[1]} of {data.shape[1]} dimensions)"
                                                 if shown.shape[1] < data.shape[1] else ""))
    ax.set_xlabel("time (s)")
    ax.set_title(title(probe, what, synapse, spec, target) + batch, fontsize=10)
    ax.grid(alpha=0.3)
    return fig


def reference_values(expression: str, t: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    """An expression of ``t`` (nspec's expression language, with the spec's params) at every time: (steps, k)."""
    from . import expr
    from .diagnostics import Diagnostic, NSpecError

    params = dict(params or {})
    try:
        fn = expr.parse(expression, {"t"} | set(params))
        return fn({"t": np.asarray(t, float).reshape(-1, 1), **params})
    except expr.ExprError as e:
        raise NSpecError([Diagnostic(e.code, f"reference '{expression}' (at offset {e.offset}): {e.message}",
                                     notes=e.notes)]) from None


def check_reference(ref: np.ndarray, label: str) -> None:
    """NS420 for a reference with an infinite value, or one that is NaN everywhere (nothing to compare)."""
    from .outputs import fail

    ref = np.asarray(ref, dtype=float)
    if np.isinf(ref).any():
        at = int(np.argmax(np.isinf(ref).reshape(len(ref), -1).any(axis=1)))
        raise fail("NS420", f"the reference '{label}' is infinite at step {at}",
                   "a reference must be finite where it is defined (NaN leaves a gap)")
    if ref.size and np.isnan(ref).all():
        raise fail("NS420", f"the reference '{label}' is NaN everywhere: there is nothing to compare",
                   "give a reference defined over the run")


def overlay_figure(t: np.ndarray, data: np.ndarray, reference: str | np.ndarray, probe: str, what: str = "output", *,
                   reference_label: str | None = None, params: Mapping[str, float] | None = None,
                   synapse: float | None = None, spec: str | None = None, target: str | None = None,
                   labels: Sequence[str] | None = None):
    """A probe (solid) against what it should be (dashed): an expression of t, or another probe's data.

    The reference must have one column or as many as the probe. The title gives the RMS difference.
    """
    data, batch = _first_copy(data)
    if isinstance(reference, str):
        ref = reference_values(reference, t, params)
        reference_label = reference_label or reference
    else:
        ref, _ = _first_copy(reference)
        reference_label = reference_label or "reference"
    if len(ref) != len(data) or ref.shape[1] not in (1, data.shape[1]):
        from .outputs import fail

        raise fail("NS420", f"the reference '{reference_label}' is {ref.shape[0]} steps x {ref.shape[1]}; the probe "
                   f"{probe} is {data.shape[0]} steps x {data.shape[1]}",
                   "give a reference with one value per step, one column or one per probe dimension")
    check_reference(ref, reference_label)
    ref = np.broadcast_to(ref, data.shape)
    fig = new_figure()
    ax = fig.add_subplot()
    if not len(data):
        _no_samples(ax)
    names = dim_labels(data.shape[1], labels)
    lines = _lines(ax, t, data, names)
    for k, line in enumerate(lines):
        ax.plot(t, ref[:, k], lw=1, ls="--", color=line.get_color(),
                label=f"{reference_label}" + (f" [{k}]" if data.shape[1] > 1 else ""))
    _legend(ax, 2 * data.shape[1])
    diff = (data - ref)[~np.isnan(data - ref)]
    rmse = float(np.sqrt(np.mean(diff ** 2))) if diff.size else float("nan")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(WHAT_LABEL.get(what, what))
    ax.set_title(f"{title(probe, what, synapse, spec, target)}{batch} vs {reference_label}: RMSE {rmse:.3g}",
                 fontsize=10)
    ax.grid(alpha=0.3)
    fig.rmse = rmse
    return fig


def raster_order(spikes: np.ndarray, order: str = "first", max_rows: int = MAX_RASTER_ROWS) -> np.ndarray:
    """Indices of the neurons a raster shows, top row first: sorted by first spike ("first", silent neurons
    last) or by rate ("rate", highest first), then at most ``max_rows`` of them evenly spaced in that order."""
    active = np.asarray(spikes) != 0
    n = active.shape[1]
    if order == "rate":
        idx = np.argsort(-active.sum(axis=0), kind="stable")
    elif order == "first":
        first = np.where(active.any(axis=0), active.argmax(axis=0), len(active))
        idx = np.argsort(first, kind="stable")
    elif order == "index":
        idx = np.arange(n)
    else:
        raise ValueError(f"order must be 'first', 'rate' or 'index', not {order!r}")
    if n > max_rows:
        idx = idx[np.round(np.linspace(0, n - 1, max_rows)).astype(int)]
    return idx


def raster_figure(t: np.ndarray, spikes: np.ndarray, probe: str, *, order: str = "first",
                  max_rows: int = MAX_RASTER_ROWS, spec: str | None = None, target: str | None = None):
    """Spikes as dots, one row per neuron (sorted and subsampled by :func:`raster_order`), rates on the right."""
    spikes, batch = _first_copy(spikes)
    t = np.asarray(t, float)
    idx = raster_order(spikes, order, max_rows)
    shown = spikes[:, idx] != 0
    duration = float(t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0)) if len(t) else 0.0
    rates = shown.sum(axis=0) / duration if duration > 0 else np.zeros(len(idx))
    fig = new_figure(8.0, 2.0 + min(len(idx), 100) * 0.02)
    ax, side = fig.subplots(1, 2, sharey=True, gridspec_kw={"width_ratios": [5, 1]})
    steps, rows = np.nonzero(shown)
    ax.scatter(t[steps], rows, s=2, marker=".", color="k", linewidths=0)
    ax.set_ylim(len(idx) - 0.5, -0.5)
    ax.set_xlabel("time (s)")
    by = {"first": "by first spike", "rate": "by rate", "index": "by index"}[order]
    ax.set_ylabel(f"neuron ({len(idx)} of {spikes.shape[1]}, {by})")
    ax.set_title(title(probe, "spikes", None, spec, target) + batch, fontsize=10)
    side.barh(np.arange(len(idx)), rates, height=1.0, color="tab:gray")
    side.set_xlabel("rate (Hz)")
    fig.neurons = idx
    return fig


def tuning_figure(x: np.ndarray, rates: np.ndarray, ensemble: str, kind: str, *, xlabel: str = "x",
                  max_lines: int = 50, spec: str | None = None, target: str | None = None):
    """Rate against represented value of up to ``max_lines`` neurons (evenly spaced over the ensemble)."""
    n = rates.shape[1]
    idx = np.round(np.linspace(0, n - 1, min(n, max_lines))).astype(int) if n else np.arange(0)
    fig = new_figure(6.0, 4.0)
    ax = fig.add_subplot()
    ax.plot(x, rates[:, idx], lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("firing rate (Hz)")
    head = " · ".join([*([spec] if spec else []), ensemble, *([target] if target else [])])
    ax.set_title(f"{head}: tuning curves of {len(idx)} of {n} {kind} neurons", fontsize=10)
    ax.grid(alpha=0.3)
    return fig
