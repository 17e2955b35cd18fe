"""``ringsumo simulate``: a scenario in the internal simulator, its metrics, loss and figures."""

from __future__ import annotations

import sys

from ..io import OutputDir
from .options import energy_line, params_args, params_from_args, scenario_args, scenario_from_args


def add_parser(sub):
    p = sub.add_parser("simulate", help="run a scenario in the internal simulator")
    scenario_args(p)
    params_args(p)
    p.set_defaults(func=run)


def run(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from .. import jobs

    with OutputDir(args.out) as out:
        res = jobs.simulate_job(
            sc, args.controller, p, out.path, figures=not args.no_figures, trajectories=args.trajectories
        )
    m = res.metrics
    print(
        f"{sc.name}  controller={args.controller}  mean speed {m['mean_speed']:.4f} m/s  "
        f"flow {m['flow_veh_per_h']:.1f} veh/h  min gap {m['min_gap']:.3f} m  "
        f"collisions {m['collisions']['count']}  objective {res.objective!r}"
    )
    print(energy_line(res.energy))
    print(f"wrote {args.out}/results.json")
    if m["collisions"]["count"]:
        c = m["collisions"]
        first = f" (first at step {c['first'][0]['step']} of the horizon, vehicle {c['first'][0]['vehicle']})"
        print(
            f"ringsumo simulate: failed: {c['count']} collision(s) (vehicle-steps with gap <= 0) in the run{first}; "
            f"see {args.out}/results.json",
            file=sys.stderr,
        )
        return 1
    return 0
