"""``ringsumo sweep``: a grid of scenarios and controllers, optimised or evaluated, optionally in SUMO."""

from __future__ import annotations

import sys

from ..errors import ConfigError, signal_name, signal_of


def add_parser(sub):
    p = sub.add_parser(
        "sweep", help="penetration x controller x scenario grid, optimised or evaluated, optionally in SUMO"
    )
    p.add_argument("file", help="sweep TOML file ([sweep] table)")
    p.add_argument("--out", required=True, help="output directory; rerun with the same directory to resume")
    p.add_argument("--workers", type=int, help="local processes (default: the file's workers, 2)")
    p.set_defaults(func=run)


def run(args):
    from .. import sweep

    if args.workers is not None and args.workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (got {args.workers})")
    try:
        summary = sweep.run_sweep(args.file, args.out, workers=args.workers)
    except KeyboardInterrupt as e:  # run_sweep wrote the tables of what finished before passing it on
        print(
            f"ringsumo sweep: interrupted by {signal_name(e)}; the finished points are in {args.out}/points.jsonl "
            "and points.csv (summary.json marked interrupted): rerun the same command to resume",
            file=sys.stderr,
        )
        return 128 + signal_of(e)
    print(
        f"sweep: {summary['ok']}/{summary['points']} points ok in {summary['wall_s']:.1f} s; "
        f"table {args.out}/points.csv, plots {args.out}/penetration.png"
    )
    for f in summary["failed"]:
        print(f"  point {f['id']} failed: {f['error']}", file=sys.stderr)
    for f in summary["invalid"]:
        print(
            f"  point {f['id']} ({f['controller']}, {f['n_av']} AVs) crashed: {f['collisions']} collision step(s) "
            f"internally; SUMO: {'; '.join(f['sumo_failures'] or []) or '-'}",
            file=sys.stderr,
        )
    if summary["failed"] or summary["invalid"]:
        print(
            f"ringsumo sweep: failed: {len(summary['failed'])} point(s) failed and {len(summary['invalid'])} "
            f"crashed of {summary['points']} (listed above); see {args.out}/summary.json",
            file=sys.stderr,
        )
        return 1
    return 0
