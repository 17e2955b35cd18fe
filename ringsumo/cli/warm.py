"""``ringsumo warm``: the compiled core into numba's disk cache."""

from __future__ import annotations

from ..errors import ConfigError


def add_parser(sub):
    from ..warm import DEFAULT, GROUPS

    p = sub.add_parser(
        "warm",
        help="compile the simulation core into numba's disk cache (once after installing)",
        description="Compile kernels into numba's disk cache. A kernel not compiled here is compiled, once, by "
        "the first command that calls it.",
    )
    p.add_argument(
        "--for",
        dest="groups",
        metavar="GROUPS",
        default=",".join(DEFAULT),
        help=f"comma-separated groups of kernels, of {', '.join(GROUPS)} (default {','.join(DEFAULT)}: what "
        "the pipeline runs)",
    )
    p.add_argument("--all", action="store_true", help="every group (what the tests run; docker/install.sh and CI)")
    p.add_argument("--jobs", type=int, metavar="N", help="processes compiling side by side (default: one a core)")
    p.set_defaults(func=run)


def run(args):
    from ..warm import GROUPS, warm

    groups = tuple(GROUPS) if args.all else tuple(g.strip() for g in args.groups.split(",") if g.strip())
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups:
        raise ConfigError("for", f"must name groups of {', '.join(GROUPS)} (got {args.groups!r})")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("jobs", f"must be an integer >= 1 (got {args.jobs})")
    r = warm(groups, args.jobs)
    names = ", ".join(dict.fromkeys(groups))
    procs = f"{r.jobs} process" + ("es" if r.jobs > 1 else "")
    print(f"compiled core cached: {names} ({r.seconds:.1f} s, {procs}, {len(r.units)} units)")
    return 0
