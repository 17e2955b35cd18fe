"""``ringsumo optimize``: a controller's parameters optimised on a scenario or an ensemble (optimizer.minimize)."""

from __future__ import annotations

import sys

from ..ensemble import load_ensemble
from ..errors import ConfigError
from ..io import OutputDir
from .options import (
    bounds_from_args,
    check_method_args,
    energy_line,
    interrupted_exit,
    method_args,
    no_ensemble_files,
    overrides_from_args,
    params_from_args,
    scenario_args,
    scenario_from_args,
)


def add_parser(sub):
    p = sub.add_parser("optimize", help="optimise the controller: global search, then adjoint L-BFGS-B (--method)")
    scenario_args(p)
    p.add_argument("--x0", help="comma-separated start (default: the paper's)")
    p.add_argument("--bounds", help="low:high pairs, comma-separated (default: the paper's)")
    p.add_argument("--maxiter", type=int, default=200)
    p.add_argument(
        "--restarts",
        type=int,
        default=0,
        help="local: restart L-BFGS-B from the best of 64 batched random probes, up to N times (default 0)",
    )
    method_args(p)
    p.set_defaults(func=run)


def run(args):
    sc = scenario_from_args(args)
    if args.controller == "none":
        raise ConfigError("controller", "'none' has no parameters; choose one that has (ringsumo scenarios)")
    if args.maxiter < 1:
        raise ConfigError("maxiter", f"must be an integer >= 1 (got {args.maxiter})")
    if args.restarts < 0:
        raise ConfigError("restarts", f"must be an integer >= 0 (got {args.restarts})")
    if args.restarts and args.method != "local":
        raise ConfigError("restarts", "applies to --method local only")
    check_method_args(args)
    x0 = params_from_args(sc, args.controller, args.x0, "x0") if args.x0 else None
    bounds = bounds_from_args(args.bounds)
    from ringsumo.optimizer.optimize import check_start

    from ..ring import scenario_spec

    check_start(scenario_spec(sc, args.controller), x0, bounds)  # fail before any output exists
    ens = load_ensemble(args.scenario, overrides_from_args(args.set))
    from .. import jobs

    opts = jobs.OptimizeOptions(
        method=args.method,
        budget=args.budget,
        seed=args.seed,
        maxiter=args.maxiter,
        x0=x0,
        bounds=bounds,
        restarts=args.restarts,
        starts=args.starts,
        keep_best_on_interrupt=True,  # Ctrl-C / SIGTERM: results.json keeps the best so far, marked interrupted
    )
    if ens is not None:
        no_ensemble_files(args)
        with OutputDir(args.out) as out:
            res = jobs.optimize_ensemble_job(ens, args.controller, out.path, opts, not args.no_figures)
        print(
            f"{ens.base.name}  {args.controller} optimised on {len(ens.split('train'))} train members "
            f"({res['method']}): mean objective {res['objective']!r}  {res['wall_s']:.1f} s"
        )
        for m in res["members"]:
            print(
                f"  {m['split']:7s} {m['overrides'] or 'base'}: {m['mean_speed']:.4f} m/s  gain {m['gain']:+.3f}  "
                f"min gap {m['min_gap']:.3f} m  collisions {m['collisions']}"
            )
        names = res["optimization"]["param_names"]
        print("params " + ", ".join(f"{n}={v!r}" for n, v in zip(names, res["params"], strict=True)))
        if res["interrupted"]:
            return interrupted_exit(args, res["interrupted_by"])
        if res["collisions"]:
            print(
                f"ringsumo optimize: failed: {res['collisions']} collision step(s) over the members under the "
                f"optimised parameters; see {args.out}/results.json",
                file=sys.stderr,
            )
            return 1
        return 0

    with OutputDir(args.out) as out:
        res = jobs.optimize_job(
            sc, args.controller, out.path, opts, not args.no_figures, trajectories=args.trajectories
        )
    o = res["optimization"]
    print(
        f"{sc.name}  {args.controller} optimised ({o['method']}): mean speed {o['mean_speed']:.4f} m/s  objective "
        f"{o['objective']!r}  evals {o['n_evals']}  {o['wall_s']:.1f} s  ({o['message']})"
    )
    print(energy_line(res["energy"]))
    # full precision (repr): printed parameters re-run to the same objective; or use --params-from RUN
    print("params " + ", ".join(f"{n}={v!r}" for n, v in zip(o["param_names"], o["params"], strict=True)))
    if res["interrupted"]:
        return interrupted_exit(args, res["interrupted_by"])
    if not o["success"]:
        hint = (
            "raise --maxiter"
            if "ITERATIONS REACHED LIMIT" in o["message"]
            else "the loss is rough here, so the result depends on where the line search gave up: try "
            "--method global, or --method local --restarts 3"
        )
        print(
            f"ringsumo optimize: warning: L-BFGS-B stopped without converging ({o['message'].strip()}); {hint}",
            file=sys.stderr,
        )
    return 0
