"""``ringsumo animate``: a GIF of a run's trajectories."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError


def add_parser(sub):
    p = sub.add_parser("animate", help="an animated GIF of the ring from a run's trajectories.npz")
    p.add_argument("run", metavar="RUN_DIR", help="a run directory written with --trajectories (or its .npz file)")
    p.add_argument("--out", metavar="FILE.gif", help="the GIF, a new file (default: RUN_DIR/trajectories.gif)")
    p.add_argument("--fps", type=int, default=20, help="frames per second of the GIF (default 20)")
    p.add_argument(
        "--every",
        type=int,
        metavar="K",
        help="a frame every K recorded steps (default: every 2 s of simulated time, at most 300 frames)",
    )
    p.add_argument("--sumo", action="store_true", help="animate SUMO's run (trajectories_sumo.npz of validate)")
    p.set_defaults(func=run)


def run(args):
    import json

    run = Path(args.run)
    name = "trajectories_sumo.npz" if args.sumo else "trajectories.npz"
    if run.is_dir():
        npz = run / name
        if not npz.exists():
            again = "validate" if args.sumo else "the simulate, optimize or validate command that wrote it"
            raise ConfigError("run", f"{run} has no {name}: re-run {again} with --trajectories")
    elif run.is_file() and run.suffix == ".npz":
        npz = run
    else:
        raise ConfigError("run", f"{run} is neither a run directory nor a trajectories .npz file")
    out = Path(args.out) if args.out else npz.with_suffix(".gif")
    title = None
    try:  # the run's own name for itself, when it has one
        res = json.loads((npz.parent / "results.json").read_text())
        title = f"{res['scenario']}: {res['controller']}" + (" in SUMO" if npz.name.endswith("_sumo.npz") else "")
    except (OSError, ValueError, KeyError, TypeError):
        pass
    from ..animate import animate_npz

    info = animate_npz(npz, out, fps=args.fps, every=args.every, title=title)
    print(
        f"wrote {out}: {info['frames']} frames, a frame every {info['seconds_per_frame']:g} s of simulated time, "
        f"{info['bytes'] / 1e6:.2f} MB"
    )
    return 0
