"""``ringsumo watch``: the scenario in sumo-gui, on the coupling validate runs."""

from __future__ import annotations

import sys

from .options import params_args, params_from_args, scenario_args, scenario_from_args


def add_parser(sub):
    p = sub.add_parser("watch", help="watch the scenario in sumo-gui, driven by the coupling validate runs (TraCI)")
    scenario_args(p, out=False)
    params_args(p)
    p.add_argument(
        "--end", type=float, metavar="SECONDS", help="stop after this much simulated time (default: warm-up + horizon)"
    )
    p.add_argument(
        "--screenshot",
        metavar="FILE.png",
        help="save sumo-gui's view at the end and quit (a new file); without it the window stays open at the end",
    )
    p.set_defaults(func=run)


def run(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from ..sumo import watch

    res = watch.watch(sc, args.controller, p, args.end, args.screenshot)
    if "closed_at_s" in res:
        print(f"{sc.name}  controller={args.controller}: the SUMO window was closed at t = {res['closed_at_s']:g} s")
        return 0
    print(
        f"{sc.name}  controller={args.controller} in sumo-gui: {res['steps']} steps ({res['simulated_s']:g} s "
        f"simulated) in {res['wall_s']:.1f} s  mean speed {res['mean_speed']:.4f} m/s  collisions "
        f"{res['collisions']}  teleports {res['teleports']}"
    )
    if res["screenshot"]:
        print(f"wrote {res['screenshot']}")
    if res["collisions"] or res["teleports"]:
        print(
            f"ringsumo watch: failed: {res['collisions']} collision(s) and {res['teleports']} teleport(s) in SUMO",
            file=sys.stderr,
        )
        return 1
    return 0
