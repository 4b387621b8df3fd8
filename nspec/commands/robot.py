"""``nspec run`` for specs with a robot block (closed loop), and ``nspec dataset``: the CLI of nspec.robots."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..diagnostics import EXIT_OK
from ..robots.plots import VISION_SCALE  # vision nets predict the target's rover-frame (x, y) / pi

VISION_RMSE_FROM_S = 0.5  # metrics.json's vision_rmse leaves out the first 0.5 s (the probe's filters settle)


def run_robot(art, args: argparse.Namespace, out) -> int:
    """Closed loop: the artifact's network with its robot; writes metrics.json, data.npz and PNGs into ``out``.

    ``out`` is the run's :class:`nspec.outputs.RunDir`, already claimed.
    """
    from ..robots import loop, plots

    section = art.robot
    s = loop.setup(section.robot, section.mjcf_path, art.graph.dt,
                   seed=args.seed if getattr(args, "seed", None) is not None else section.seed)
    sim = art.simulator()
    video = getattr(args, "video", False)
    cam = getattr(args, "video_camera", None) or "track"
    res = loop.run(s, sim, args.duration, progress=not args.quiet, video_camera=cam if video else None)
    metrics = {"name": art.graph.name, "target": art.target, "seed": s.seed, **res.metrics}
    vis = getattr(args, "vision_probe", None) or "vision"
    traces = plots.vision_traces(res.data, vis)
    if traces is not None:  # a vision net's estimate against the truth, once its filters have settled
        t, estimate, truth = traces
        after = t > VISION_RMSE_FROM_S
        metrics["vision_rmse"] = round(float(np.sqrt(np.mean((estimate[after] - truth[after]) ** 2))), 4)
        metrics["vision_rmse_from_s"] = VISION_RMSE_FROM_S
    out.write("metrics.json", json.dumps(metrics, indent=1) + "\n")
    out.write("data.npz", lambda f: np.savez(f, **res.data))
    written = []
    if not args.no_plots:
        from ..plots import save

        fmt = getattr(args, "figure_format", None) or "png"
        name = f"{art.graph.name} · {art.target}"
        figures = {}
        if "rover_xy" in res.data:
            figures["trajectory"] = lambda: plots.trajectory(res.data, res.metrics, name)
            figures["rover_figure"] = lambda: plots.rover_figure(res.data, metrics, vis)
        if "ctrl" in res.data and len(res.data["actuators"]):
            figures["controls"] = lambda: plots.controls(res.data, title=name)
        if traces is not None:
            figures["vision"] = lambda: plots.vision(*traces, f"probe {vis}", name)
        for stem, draw in figures.items():
            fig = draw()
            written.append(out.write(f"{stem}.{fmt}", lambda f: save(fig, f, fmt)))
    from .cost import write_cost

    written += write_cost(sim, out, getattr(args, "figure_format", None), not args.no_plots)
    if video and res.frames:
        import tempfile

        from ..robots.video import write

        with tempfile.TemporaryDirectory() as scratch:  # the encoder writes a path; the result moves in whole
            made = write(res.frames, Path(scratch) / "tracking.mp4", 30.0)
            written.append(out.write(made.name, made.read_bytes()))
    s.world.close()
    reached = res.metrics.get("targets_reached")
    print(f"ran {art.graph.name} on {art.target} closed-loop for {res.metrics['simulated_s']:g} s simulated in "
          f"{res.wall_s:.1f} s" + (f": {reached} targets reached" if reached is not None else ""))
    print(f"wrote {out.root / 'metrics.json'}, {out.root / 'data.npz'}" + "".join(f", {p.name}" for p in written))
    return EXIT_OK


def _record(robot, mjcf_path, dt: float, name: str, seed: int, frames: int, every: int, steer_noise: float,
            quiet: bool) -> tuple[dict, int]:
    """Drive one trial with the host controller (or the ideal law); (arrays, targets reached while recording)."""
    from ..diagnostics import NSpecError, UsageError
    from ..robots import loop, plugins
    from ..robots.binding import CameraReader

    s = loop.setup(robot, mjcf_path, dt, seed=seed)
    if s.task is None or not hasattr(s.task, "truth"):
        s.world.close()
        raise UsageError("the spec's task gives no ground truth to record (rover_target does)")
    controller = s.controller
    if controller is None:  # the ideal law drives, with the task's MJCF names
        cls = plugins.get("controller", "ideal_rover")
        keep = {k: v for k, v in s.task.p.model_dump().items() if k in cls.Params.model_fields}
        controller = cls(cls.Params(**keep), s.model)
    reader: CameraReader = s.bindings.sensors[name]
    x = np.empty((frames, reader.size[0], reader.size[1] * len(reader.cameras), 3), np.float32)
    y = np.empty((frames, 2), np.float32)
    t = np.empty(frames)
    rover_xy = np.empty((frames, 2))
    rng = np.random.default_rng(seed + 1)
    try:
        for i in range(frames):
            for _ in range(every):
                for act, value in controller.control(s.world, s.task).items():
                    if steer_noise:
                        value += rng.normal(0, steer_noise)
                    s.ctrl[act](s.world.data, value)
                s.world.step()
                s.task.update(s.world)
            x[i] = reader.fresh(s.world).reshape(x.shape[1:])
            y[i] = s.task.truth(s.world) * VISION_SCALE
            t[i] = s.world.time
            rover_xy[i] = s.task.xy(s.world)
            if not quiet and i % 1000 == 999:
                print(f"  {i + 1} frames (seed {seed})", file=sys.stderr)
        reached = s.task.metrics(s.world)["targets_reached"]
    except NSpecError:
        raise
    finally:
        s.world.close()
    return {"x": x, "y": y, "t": t, "rover_xy": rover_xy}, reached


def cmd_dataset(args: argparse.Namespace) -> int:
    """Record camera frames and ground truth while the ideal controller drives.

    Every array is numeric (``nspec train`` reads them all as numbers): x, y, t,
    rover_xy, y_scale, seed; with ``--val-frames`` also a held-out trial on its own
    seed as x_val, y_val, t_val, rover_xy_val, val_seed, which ``nspec train``
    uses instead of splitting the training frames.
    """
    from .. import load
    from ..diagnostics import UsageError
    from ..schema import models as m
    from ..robots.artifact import from_spec

    from ..outputs import NPZ, npz_bytes, refuse_inputs, write_file

    out = Path(args.output if args.output.endswith(".npz") else args.output + ".npz")
    refuse_inputs(out, [args.spec])
    ls = load(args.spec, root=args.root)
    if ls.spec.robot is None:
        raise UsageError(f"{args.spec} has no robot block")
    section = from_spec(ls)  # checks every robot name
    robot = section.robot
    cams = [n for n, sn in robot.sensors.items() if isinstance(sn, m.CameraSensor)]
    name = args.sensor or (cams[0] if len(cams) == 1 else None)
    if name is None or name not in cams:
        raise UsageError(f"say which camera sensor with --sensor ({', '.join(cams) or 'the spec has none'})")
    if args.frames < 1 or args.every < 1 or args.val_frames < 0:
        raise UsageError("--frames and --every must be at least 1, --val-frames at least 0")
    seed = args.seed if args.seed is not None else ls.spec.seed
    val_seed = args.val_seed if args.val_seed is not None else seed + 1
    if args.val_frames and val_seed == seed:
        raise UsageError("--val-seed must differ from the training seed")
    _dataset_budget(args, robot, robot.sensors[name])
    arrays, reached = _record(robot, section.mjcf_path, ls.spec.dt, name, seed, args.frames, args.every,
                              args.steer_noise, args.quiet)
    arrays.update(y_scale=np.array(VISION_SCALE), seed=np.array(seed))
    note = ""
    if args.val_frames:
        val, val_reached = _record(robot, section.mjcf_path, ls.spec.dt, name, val_seed, args.val_frames,
                                   args.every, args.steer_noise, args.quiet)
        arrays.update({f"{k}_val": v for k, v in val.items()}, val_seed=np.array(val_seed))
        note = f"; held out: {args.val_frames} frames on seed {val_seed}, {val_reached} targets reached"
    write_file(out, npz_bytes(arrays, compressed=True), replaces=NPZ)
    print(f"wrote {out}: {args.frames} frames of {name} {arrays['x'].shape[1:]} every {args.every} step(s), "
          f"{reached} targets reached while recording (seed {seed}){note}")
    return EXIT_OK


def _dataset_budget(args: argparse.Namespace, robot, sensor) -> None:
    """Refuse --frames / --every that would step or store more than the budget, before recording."""
    from ..budget import human
    from ..cli import budget_of
    from ..diagnostics import UsageError

    budget = budget_of(args)
    frames = args.frames + args.val_frames
    steps = frames * args.every * robot.substeps
    if steps > budget.steps:
        raise UsageError(f"{frames} frames every {args.every} step(s) x {robot.substeps} substeps is {steps:.3g} "
                         f"physics steps; the step budget is {budget.steps:.3g} (--max-steps)")
    h, w = sensor.size
    nbytes = frames * h * w * len(sensor.cameras) * 3 * 4 * 2  # float32 frames, and their copy when saved
    if nbytes > budget.memory:
        raise UsageError(f"{frames} frames of {h} x {w * len(sensor.cameras)} need about {human(nbytes)}; the "
                         f"memory budget is {human(budget.memory)} (--max-memory)")


def register(sub) -> None:
    from ..cli import add_root, budget_flags, number

    d = sub.add_parser("dataset", help="record camera frames and ground truth while the ideal controller drives",
                       description="Drive a robot spec with its host controller (or the ideal rover law) and "
                                   "record one camera sensor's frames with the task's ground truth: arrays x "
                                   "(N, h, w * cameras, 3) in [0, 1] and y (N, 2) = target (x, y) / pi.")
    d.add_argument("spec", metavar="SPEC")
    d.add_argument("--frames", type=number(int), required=True, metavar="N")
    d.add_argument("-o", "--output", required=True, metavar="DATA.npz")
    d.add_argument("--every", type=number(int), default=20, help="network steps between frames (default 20)")
    d.add_argument("--sensor", help="which camera sensor (needed when the spec has several)")
    d.add_argument("--seed", type=number(int, 0, strict=False), help="seed of the target sequence (default: the spec's)")
    d.add_argument("--val-frames", type=number(int, 0, strict=False), default=0, metavar="M",
                   help="also record M held-out frames on --val-seed, as x_val / y_val")
    d.add_argument("--val-seed", type=number(int, 0, strict=False), help="seed of the held-out trial (default: the training seed + 1)")
    d.add_argument("--steer-noise", type=number(float, 0, strict=False), default=0.0, help="noise added to the commands (varied views)")
    d.add_argument("--quiet", action="store_true")
    add_root(d)
    budget_flags(d, steps=True)
    d.set_defaults(func=cmd_dataset)
