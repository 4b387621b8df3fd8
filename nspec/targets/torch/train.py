"""``nspec train``: train a spec's layer stack in rate mode and write the weights file it names.

The stack runs as nspec/targets/torch/layers.LayerStack: every layer neuron is
its exact rate curve in the forward pass, with a smooth surrogate gradient
(loihi_spiking_relu included; see neurons.py), and scale_firing_rates as in
the spec, so the trained weights run unchanged with spiking neurons.

Data: an .npz with ``x`` (N, *input shape) or (N, input size) — the stack's
input, channels-last — and ``y`` (N, output size); optional ``x_val`` /
``y_val`` for held-out data, else the last ``--val-split`` of a seeded
shuffle is held out. Loss: MSE, plus with ``--rate-reg HZ`` the penalty
w mean_layers mean_neurons ((mean over the minibatch of r) / HZ - 1)^2 on every
neuron layer's rate r (Hz), w = ``--rate-reg-weight``. Optimiser RMSprop
(default) or Adam. Starts from the spec's weights file when it exists (else
seeded Glorot, see nspec/lower.py); ``--fresh`` always starts from Glorot.
Writes the weights in the stack's declared layout (atomically), a loss-curve
PNG beside them, and prints the held-out RMSE and mean rates per layer.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field  # noqa: F401
from pathlib import Path

import numpy as np

from ... import files
from ...diagnostics import Collector, NSpecError


@dataclass
class TrainResult:
    weights: Path
    plot: Path | None
    train_loss: list[float] = field(default_factory=list)  # per epoch, MSE on the training data
    val_rmse: list[float] = field(default_factory=list)  # per epoch, RMSE on the held-out data
    rates: dict[str, float] = field(default_factory=dict)  # mean rate (Hz) per neuron layer, held-out data


def _data(path: str, in_size: int, out_size: int, val_split: float, seed: int):
    out = Collector()
    try:
        arrays = files.read_npz(path)
    except files.FileProblem as e:
        out.add(e.code or "NS303", f"training data: {e.message}", notes=e.notes)
        raise NSpecError(out.diagnostics) from None
    for key in ("x", "y"):
        if key not in arrays:
            out.add("NS303", f"training data '{path}' has no array '{key}'",
                    notes=["expected x (N, *input shape) and y (N, outputs); optional x_val, y_val"])
    if out.diagnostics:
        raise NSpecError(out.diagnostics)

    def shaped(x, y, what):
        x, y = x.reshape(len(x), -1), y.reshape(len(y), -1)
        if x.shape[1] != in_size or y.shape[1] != out_size or len(x) != len(y):
            out.add("NS303", f"{what} has x {list(x.shape)} and y {list(y.shape)}; the stack takes {in_size} "
                    f"values and gives {out_size}, for the same number of samples")
            raise NSpecError(out.diagnostics)
        return x, y

    x, y = shaped(arrays["x"], arrays["y"], "training data")
    if "x_val" in arrays and "y_val" in arrays:
        return x, y, *shaped(arrays["x_val"], arrays["y_val"], "held-out data")
    order = np.random.default_rng(seed).permutation(len(x))
    n_val = max(1, int(round(val_split * len(x))))
    return x[order[n_val:]], y[order[n_val:]], x[order[:n_val]], y[order[:n_val]]


def stack_ops(graph, name: str) -> list:
    """The layer ops of one stack, in order (without the op that selects its input)."""
    from ...ir import layers as L

    return [o for o in graph.ops if isinstance(o, L.LAYER_OPS) and o.stack == name and o.layer >= 0]


def train(spec, data: str, epochs: int, *, fresh: bool = False, root=None, **options) -> TrainResult:
    """:func:`fit` of ``spec`` (a path or a LoadedSpec) as nspec.schema.training.load_for_training loads it:
    a weights file that does not exist yet, or ``fresh``, means seeded Glorot weights. ``root``: the
    project root the spec's files must lie in (see :func:`nspec.load`)."""
    from ...schema.training import load_for_training

    ls, dropped = load_for_training(spec, fresh, root)
    return fit(ls, dropped, data, epochs, **options)


def fit(ls, dropped: dict[str, str], data: str, epochs: int, *, lr: float = 1e-3, optimizer: str = "rmsprop",
        rate_reg: float | None = None, rate_reg_weight: float = 1e-2, batch_size: int = 64,
        val_split: float = 0.2, stack: str | None = None, output: str | None = None, plot: str | None = "",
        figure_format: str | None = None, seed: int = 0, device: str = "cpu", dtype: str = "float32",
        progress: bool = True, threads: int | None = None) -> TrainResult:
    """Train one layer stack of the checked spec ``ls`` on ``data``; returns where the weights went and the curves.

    ``dropped``: {stack: weights file} of the stacks that start from Glorot (their file is written)."""
    import torch

    from ...lower import kernels_to_file, lower
    from ...schema.layers import to_file

    if threads:
        torch.set_num_threads(threads)
    from .layers import LayerStack

    out = Collector()
    stacks = list(ls.spec.layers)
    if not stacks:
        out.add("NS304", "the spec has no layer stack to train")
        raise NSpecError(out.diagnostics)
    name = stack or stacks[0]
    if name not in ls.spec.layers or (stack is None and len(stacks) > 1):
        out.add("NS304", f"choose the stack to train with --stack: {', '.join(stacks)}")
        raise NSpecError(out.diagnostics)
    st = ls.spec.layers[name]
    target = output or dropped.get(name) or st.weights
    if target is None:
        out.add("NS304", f"layers.{name} names no weights file", ls.loc(("layers", name), key=True), f"layers.{name}",
                ["add 'weights: FILE.npz' to the stack, or pass --output"])
        raise NSpecError(out.diagnostics, {ls.source.file: ls.source.text})
    if output:
        weights_path = Path(output)
    else:  # the spec names it: inside the project root like every file a spec names
        from ... import files

        try:
            weights_path = files.resolve(target, ls.base_dir, ls.root)
        except files.FileProblem as e:
            out.add(e.code or "NS125", e.message, ls.loc(("layers", name, "weights")), f"layers.{name}.weights",
                    e.notes)
            raise NSpecError(out.diagnostics, {ls.source.file: ls.source.text}) from None
    from ...outputs import refuse_inputs

    refuse_inputs(weights_path, [ls.source.file, data])  # never write the weights over the spec or the data
    shapes = ls.facts.layer_shapes[name]
    in_size, out_size = int(np.prod(shapes[0])), int(np.prod(shapes[-1]))
    x, y, xv, yv = _data(data, in_size, out_size, val_split, seed)

    torch.manual_seed(seed)
    tdtype = {"float32": torch.float32, "float64": torch.float64}[dtype]
    model = LayerStack(stack_ops(lower(ls), name), ls.spec.dt, tdtype, device, surrogate=True)
    opt_cls = {"rmsprop": torch.optim.RMSprop, "adam": torch.optim.Adam}[optimizer]
    opt = opt_cls(model.parameters(), lr=lr)
    T = lambda a: torch.as_tensor(a, dtype=tdtype, device=device)  # noqa: E731
    X, Y, XV, YV = T(x), T(y), T(xv), T(yv)
    result = TrainResult(weights=weights_path, plot=None)
    rng = np.random.default_rng(seed)
    bar = _bar(epochs, progress)
    for epoch in range(epochs):
        model.train()
        order = torch.as_tensor(rng.permutation(len(X)), device=device)
        total = 0.0
        for lo in range(0, len(X), batch_size):
            idx = order[lo:lo + batch_size]
            pred = model(X[idx])
            mse = torch.mean((pred - Y[idx]) ** 2)
            loss = mse
            if rate_reg and model.rates:
                pen = [torch.mean((r.mean(dim=0) / rate_reg - 1.0) ** 2) for r in model.rates]
                loss = loss + rate_reg_weight * torch.stack(pen).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(mse.detach()) * len(idx)
        result.train_loss.append(total / len(X))
        result.val_rmse.append(_rmse(model, XV, YV))
        if bar is not None:
            bar.set_postfix(loss=f"{result.train_loss[-1]:.4g}", val_rmse=f"{result.val_rmse[-1]:.4g}")
            bar.update(1)
    if bar is not None:
        bar.close()
    with torch.no_grad():
        model(XV)
        neuron_ops = [o for o in model.layer_ops if type(o).__name__ == "LayerNeuron"]
        result.rates = {o.name: float(r.mean()) for o, r in zip(neuron_ops, model.rates)}
    _save_npz(weights_path, to_file(st, kernels_to_file(st, shapes, model.kernels())))
    if plot is not None and epochs:
        from ...outputs import FIGURE, write_file
        from ...plots import FORMATS

        suffix = Path(plot).suffix.lstrip(".").lower() if plot else ""
        fmt = figure_format or (suffix if suffix in FORMATS else "png")
        result.plot = Path(plot) if plot else weights_path.with_name(f"{weights_path.stem}_loss.{fmt}")
        write_file(result.plot, lambda f: _plot(result, f, fmt), replaces=FIGURE)
    return result


def _rmse(model, X, Y) -> float:
    import torch

    with torch.no_grad():
        return float(torch.sqrt(torch.mean((model(X) - Y) ** 2)))


def _bar(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="epoch", leave=False, file=sys.stderr)


def _save_npz(path: Path, arrays: dict) -> None:
    from ...outputs import NPZ, npz_bytes, write_file

    write_file(path, npz_bytes(arrays), replaces=NPZ)


def loss_figure(r: TrainResult):
    """Training and held-out MSE per epoch (a Figure)."""
    from ...plots import new_figure

    fig = new_figure(6.0, 3.5)
    ax = fig.add_subplot()
    epochs = np.arange(1, len(r.train_loss) + 1)
    ax.semilogy(epochs, r.train_loss, label="training MSE")
    ax.semilogy(epochs, np.square(r.val_rmse), label="held-out MSE")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (rate mode)")
    ax.legend()
    return fig


def _plot(r: TrainResult, f, fmt: str) -> None:
    from ...plots import save

    save(loss_figure(r), f, fmt, dpi=100)
