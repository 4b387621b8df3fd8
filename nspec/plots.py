"""PNG plots of probe data and tuning curves (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def probe_plot(name: str, t: np.ndarray, data: np.ndarray, what: str, path: Path | BinaryIO) -> Path:
    """One probe over time; batched data (B, steps, size) from the torch target shows copy 0."""
    plt = _pyplot()
    batch = ""
    if data.ndim == 3:
        batch = f" (copy 0 of {data.shape[0]})"
        data = data[0]
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=100)
    if what == "spikes":
        n = min(data.shape[1], 100)
        rows, cols = np.nonzero(data[:, :n])
        ax.scatter(t[rows], cols, s=1, marker="|", color="k")
        ax.set_ylabel("neuron")
        ax.set_title(f"{name}: spikes of {n} of {data.shape[1]} neurons{batch}")
    else:
        ax.plot(t, data, lw=1)
        ax.set_ylabel(what)
        ax.set_title(name + batch)
        if data.shape[1] <= 8 and data.shape[1] > 1:
            ax.legend([f"[{i}]" for i in range(data.shape[1])], loc="upper right", fontsize=7, ncol=4)
    ax.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)
    return path


def tuning_plot(name: str, x: np.ndarray, rates: np.ndarray, kind: str, path: Path | BinaryIO, xlabel: str = "x",
                max_lines: int = 50) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    ax.plot(x, rates[:, :max_lines], lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("firing rate (Hz)")
    shown = min(rates.shape[1], max_lines)
    ax.set_title(f"{name}: tuning curves of {shown} of {rates.shape[1]} {kind} neurons")
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)
    return path
