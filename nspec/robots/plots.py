"""Figures of a closed-loop run: trajectory from above, control signals against the ideal law, vision."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def trajectory(data: dict, metrics: dict, path: Path, title: str = "") -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 6))
    xy = data["rover_xy"]
    ax.plot(xy[:, 0], xy[:, 1], lw=1, color="tab:blue", label="rover")
    ax.plot(*xy[0], "o", color="tab:blue", ms=6)
    targets = np.array(metrics.get("targets", []), float).reshape(-1, 3)
    reached = metrics.get("targets_reached", 0)
    for k, (_, x, y) in enumerate(targets):
        done = k < reached
        ax.plot(x, y, "o", ms=7, mfc="red" if done else "none", mec="red")
        ax.annotate(str(k + 1), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{reached} targets reached in {metrics.get('simulated_s', 0):g} s")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
    return path


def controls(data: dict, path: Path, window: float | None = 10.0) -> Path:
    """Every actuator's applied control against the task's reference (the ideal law), first ``window`` s."""
    plt = _plt()
    names = [str(n) for n in data["actuators"]]
    t = data["t"]
    sel = t <= (t[0] + window) if window else slice(None)
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.2 * len(names)), sharex=True, squeeze=False)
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
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
    return path


def vision(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, path: Path, label: str) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 4.4), sharex=True)
    rmse = np.sqrt(np.mean((estimate - truth) ** 2))
    for k, (ax, comp) in enumerate(zip(axes, ("x", "y"))):
        ax.plot(t, truth[:, k], lw=0.8, label="ground truth")
        ax.plot(t, estimate[:, k], lw=0.8, label=label)
        ax.set_ylabel(f"{comp} / pi")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"vision estimate vs ground truth (target in the rover frame): RMSE {rmse:.3f}", fontsize=9)
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
    return path
