"""``nspec train``: the command line of nspec.targets.torch.train (argument parsing and output only)."""

from __future__ import annotations

import argparse

from ..cli import add_root, figure_flags, number


def cmd_train(args: argparse.Namespace) -> int:
    from ..schema.training import load_for_training
    from ..targets import torch as torch_target

    torch_target.require_torch()
    from ..targets.torch.train import fit

    ls, dropped = load_for_training(args.spec, args.fresh, args.root)
    r = fit(ls, dropped, args.data, args.epochs, lr=args.lr, optimizer=args.optimizer, rate_reg=args.rate_reg,
            rate_reg_weight=args.rate_reg_weight, batch_size=args.batch_size, val_split=args.val_split,
            stack=args.stack, output=args.output, plot=args.plot or "", figure_format=args.figure_format,
            seed=args.seed, device=args.device, progress=not args.quiet, threads=args.threads)
    if r.train_loss:
        print(f"trained {args.epochs} epochs: training MSE {r.train_loss[-1]:.5g}, "
              f"held-out RMSE {r.val_rmse[-1]:.5g} (rate mode)")
    for layer, hz in r.rates.items():
        print(f"  mean rate {layer}: {hz:.1f} Hz")
    print(f"wrote {r.weights}" + (f" and {r.plot}" if r.plot else ""))
    return 0


def register(subparsers) -> None:
    t = subparsers.add_parser("train", help="train a spec's layer stack in rate mode and write its weights file",
                              description="Train a layer stack (rate mode, MSE) and write the weights file the "
                                          "spec names, in its declared layout.")
    t.add_argument("spec", metavar="SPEC")
    t.add_argument("--data", required=True, metavar="DATA.npz", help="arrays x (N, *input) and y (N, outputs)")
    t.add_argument("--epochs", type=number(int), required=True)
    t.add_argument("--lr", type=number(), default=1e-3, help="learning rate (default 1e-3)")
    t.add_argument("--optimizer", choices=("rmsprop", "adam"), default="rmsprop")
    t.add_argument("--rate-reg", type=number(), metavar="TARGET_HZ", help="regularise mean firing rates toward this")
    t.add_argument("--rate-reg-weight", type=number(float, 0, strict=False), default=1e-2, help="weight of the rate penalty (default 0.01)")
    t.add_argument("--batch-size", type=number(int), default=64)
    t.add_argument("--val-split", type=number(float, 0, strict=False, maximum=0.9), default=0.2, help="held-out fraction without x_val/y_val (0.2)")
    t.add_argument("--stack", help="which layer stack (needed when the spec has several)")
    t.add_argument("-o", "--output", metavar="FILE.npz", help="write here instead of the spec's weights file")
    t.add_argument("--plot", metavar="FILE", help="loss-curve figure (default: beside the weights, _loss.png)")
    t.add_argument("--fresh", action="store_true", help="start from Glorot init, not the existing weights")
    t.add_argument("--seed", type=number(int, 0, strict=False), default=0)
    t.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    t.add_argument("--threads", type=number(int), help="torch CPU threads (default: torch's choice)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    figure_flags(t, default=None)
    add_root(t)
    t.set_defaults(func=cmd_train)
