"""``ringsumo validate``: both simulators on the same scenario, compared; with --seeds, SUMO over seeds, paired."""

from __future__ import annotations

import sys

from ..ensemble import load_ensemble
from ..errors import ConfigError
from ..io import OutputDir
from .options import (
    no_ensemble_files,
    overrides_from_args,
    params_args,
    params_from_args,
    scenario_args,
    scenario_from_args,
)


def add_parser(sub):
    p = sub.add_parser("validate", help="run the scenario in the internal simulator and in SUMO and compare")
    scenario_args(p)
    params_args(p)
    p.add_argument(
        "--fcd",
        action="store_true",
        help="write fcd_sumo.xml (SUMO's own --fcd-output) and fcd_internal.xml (the internal run in the same "
        "FCD format), readable with sumolib.xml.parse_fast and SUMO's tools",
    )
    p.add_argument(
        "--fcd-period",
        type=float,
        metavar="SECONDS",
        help="seconds between the states written with --fcd, a multiple of dt (default 1)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        metavar="N",
        help="also run SUMO once per seed 0 .. N-1, the controller and no control paired on each seed "
        "(default: the scenario's sumo.seeds, if any)",
    )
    p.add_argument("--workers", type=int, default=2, help="processes for the seeds (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the seeds on this Dask scheduler instead")
    p.set_defaults(func=run)


def run(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    ens = load_ensemble(args.scenario, overrides_from_args(args.set))
    from .. import jobs

    if ens is not None:
        no_ensemble_files(args)
        with OutputDir(args.out) as out:
            members = jobs.validate_ensemble_job(ens, args.controller, p, out.path)
        print(members["table_md"])
        if members["failures"]:
            print("validation FAILED: " + "; ".join(members["failures"]), file=sys.stderr)
            return 1
        return 0

    if args.fcd_period is not None and not args.fcd:
        raise ConfigError("fcd-period", "applies with --fcd only")
    fcd_period = None
    if args.fcd:
        from ..sumo.fcd import DEFAULT_PERIOD, period_steps

        fcd_period = DEFAULT_PERIOD if args.fcd_period is None else args.fcd_period
        period_steps(sc, fcd_period)  # a bad period fails before any output exists
    seeds = None
    if args.seeds is not None:
        from ..sumo_settings import MAX_SEEDS

        if not 1 <= args.seeds <= MAX_SEEDS:
            raise ConfigError("seeds", f"must be an integer in [1, {MAX_SEEDS}] (got {args.seeds})")
        seeds = list(range(args.seeds))
    if args.workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (got {args.workers})")
    with OutputDir(args.out) as out:
        res = jobs.validate_job(
            sc,
            args.controller,
            p,
            out.path,
            figures=not args.no_figures,
            trajectories=args.trajectories,
            fcd_period=fcd_period,
            seeds=seeds,
            workers=args.workers,
            scheduler=args.scheduler or "",
        )
    print(res.table_md())
    if not res.safe:
        print("validation FAILED: " + "; ".join(res.failures), file=sys.stderr)
        return 1
    if res.agree is False:
        print(
            "warning: the simulators disagree although the flavour reproduces SUMO's step "
            f"(first at step {res.first_divergence_step}); see results.json",
            file=sys.stderr,
        )
    return 0
