"""``ringsumo warm``: the compiled core into numba's disk cache."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("warm", help="compile the simulation core into numba's disk cache (once after installing)")
    p.set_defaults(func=run)


def run(args):
    from ..warm import warm

    t = warm()
    print(f"compiled core cached ({t:.1f} s)")
    return 0
