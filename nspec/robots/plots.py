"""Figures of a closed-loop run: trajectory from above, control signals against the ideal law, vision, and
the rover figure for a paper (trajectory with targets beside the vision estimate against ground truth).

Each helper takes the run's recorded data (``data.npz``'s arrays and ``metrics.json``) and returns a
:class:`matplotlib.figure.Figure`; the CLI saves it with :func:`nspec.plots.save`.
"""

from __future__ import annotations

import numpy as np

from ..plots import new_figure

VISION_SCALE = 1 / np.pi  # vision nets predict the target's rover-frame (x, y) / pi


def _trajectory_axes(ax, data: dict, metrics: dict) -> None:
    xy = np.asarray(data["rover_xy"])
    ax.plot(xy[:, 0], xy[:, 1], lw=1, color="tab:blue", label="rover")
    ax.plot(*xy[0], "o", color="tab:blue", ms=5, label="start")
    targets = np.array(metrics.get("targets", []), float).reshape(-1, 3)
    reached = int(metrics.get("targets_reached", 0))
    for k, (_, x, y) in enumerate(targets):
        done = k < reached
        ax.plot(x, y, "o", ms=8, mfc="tab:red" if done else "none", mec="tab:red",
                label=("reached" if done else "not reached") if k in (0, reached) else None)
        ax.annotate(str(k + 1), (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def trajectory(data: dict, metrics: dict, title: str = ""):
    """The rover's path from above with its targets, numbered in order, the reached ones filled."""
    fig = new_figure(6.0, 6.0)
    ax = fig.add_subplot()
    _trajectory_axes(ax, data, metrics)
    reached = metrics.get("targets_reached", 0)
    ax.set_title(f"{title + ': ' if title else ''}{reached} targets reached in {metrics.get('simulated_s', 0):g} s",
                 fontsize=10)
    return fig


def controls(data: dict, window: float | None = 10.0, title: str = ""):
    """Every actuator's applied control against the task's reference (the ideal law), first ``window`` s."""
    names = [str(n) for n in data["actuators"]]
    t = data["t"]
    sel = t <= (t[0] + window) if window else slice(None)
    fig = new_figure(8.0, 0.6 + 2.2 * len(names))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)
    for k, (ax, name) in enumerate(zip(axes[:, 0], names)):
        ax.plot(t[sel], data["ctrl"][sel, k], lw=0.8, label="applied")
        if "reference" in data:
            ax.plot(t[sel], data["reference"][sel, k], lw=0.8, ls="--", label="ideal law")
            err = data["ctrl"][:, k] - data["reference"][:, k]
            ax.set_title(f"{name}: RMS difference from the ideal law {np.sqrt(np.nanmean(err ** 2)):.3f} "
                         f"(whole run)", fontsize=9)
        ax.set_ylabel(name)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def _vision_axes(axes, t, estimate, truth, label: str) -> float:
    rmse = float(np.sqrt(np.mean((estimate - truth) ** 2)))
    for k, (ax, comp) in enumerate(zip(axes, ("x", "y"))):
        ax.plot(t, truth[:, k], lw=1.0, color="k", label="ground truth")
        ax.plot(t, estimate[:, k], lw=0.8, color="tab:orange", label=label)
        ax.set_ylabel(f"target {comp} / π")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t (s)")
    return rmse


def vision(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, label: str, title: str = ""):
    """The network's estimate of the target's rover-frame (x, y) against the true value, over time."""
    fig = new_figure(8.0, 4.4)
    axes = fig.subplots(2, 1, sharex=True)
    rmse = _vision_axes(axes, t, estimate, truth, label)
    axes[0].set_title(f"{title + ': ' if title else ''}vision estimate vs ground truth (target in the rover "
                      f"frame): RMSE {rmse:.3f}", fontsize=9)
    return fig


def vision_traces(data: dict, probe: str = "vision") -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t, estimate, truth) of a run that recorded the vision probe and the target's rover-frame position;
    a probe with sample_every gives its own times and the truth at them."""
    if f"probe:{probe}" not in data or "target_rel" not in data:
        return None
    t, truth = np.asarray(data["t"]), np.asarray(data["target_rel"]) * VISION_SCALE
    if f"probe:{probe}.t" in data:
        t = np.asarray(data[f"probe:{probe}.t"])
        truth = truth[np.searchsorted(np.asarray(data["t"]), t)]
    return t, np.asarray(data[f"probe:{probe}"]), truth


def rover_figure(data: dict, metrics: dict, probe: str = "vision", title: str = ""):
    """The rover run as a paper figure (after the founding paper's Figure 2).

    (a) the trajectory with the targets, numbered, reached ones filled; (b, c) where the run
    recorded a vision probe (rover_full), its estimate of the target's x and y in the rover
    frame against the ground truth over time. Without a vision probe, (a) alone.
    """
    traces = vision_traces(data, probe)
    reached = metrics.get("targets_reached", 0)
    head = " · ".join(str(s) for s in (title or metrics.get("name"), metrics.get("target")) if s)
    summary = f"{reached} of {len(metrics.get('targets', []))} targets reached in {metrics.get('simulated_s', 0):g} s"
    if traces is None:
        fig = new_figure(4.5, 4.5)
        ax = fig.add_subplot()
        _trajectory_axes(ax, data, metrics)
        ax.set_title(f"(a) {summary}", fontsize=9)
    else:
        fig = new_figure(10.0, 4.2)
        grid = fig.add_gridspec(2, 2, width_ratios=[1, 1.4])
        ax = fig.add_subplot(grid[:, 0])
        _trajectory_axes(ax, data, metrics)
        ax.set_title(f"(a) {summary}", fontsize=9)
        vx = fig.add_subplot(grid[0, 1])
        vy = fig.add_subplot(grid[1, 1], sharex=vx)
        rmse = _vision_axes([vx, vy], *traces, f"network ({probe})")
        vx.set_title(f"(b) vision estimate vs ground truth, target in the rover frame (RMSE {rmse:.3f})",
                     fontsize=9)
        fig.rmse = rmse
    if head:
        fig.suptitle(head, fontsize=10)
    return fig
