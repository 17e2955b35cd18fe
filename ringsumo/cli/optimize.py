"""``ringsumo optimize``: a controller's parameters optimised on a scenario or an ensemble (optimizer.minimize), or
with ``--in sumo`` by a search whose every evaluation is SUMO runs (jobs.optimize_in_sumo_job)."""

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
    p.add_argument("--maxiter", type=int, help="L-BFGS-B iterations of each local run and polish (default 200)")
    p.add_argument(
        "--restarts",
        type=int,
        default=0,
        help="local: restart L-BFGS-B from the best of 64 batched random probes, up to N times (default 0)",
    )
    method_args(p)
    p.add_argument(
        "--in",
        dest="where",
        choices=WHERE,
        default="internal",
        help="internal: in the compiled simulator, with its exact adjoint (default); sumo: every evaluation is SUMO "
        "runs of the controller at the candidate's parameters from saved warm-ups, the same SUMO seeds for every "
        "candidate (CMA-ES alone; --budget counts candidates, default "
        f"{DEFAULT_SUMO_BUDGET})",
    )
    p.add_argument(
        "--seeds",
        metavar="N|LIST",
        help="--in sumo: SUMO's seeds of every evaluation, a count N (the seeds 0 .. N-1) or a comma-separated list "
        f"(one seed K: 'K,'); default the scenario's sumo.seeds, else {DEFAULT_SUMO_SEEDS}; a setting in which SUMO "
        "draws no random number runs the first only",
    )
    p.add_argument(
        "--popsize",
        type=int,
        help="--in sumo: candidates a generation (default pycma's 4 + 3 ln(parameters), at most the budget)",
    )
    p.add_argument("--workers", type=int, help="--in sumo: processes for the SUMO runs (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="--in sumo: run them on this Dask scheduler instead")
    p.set_defaults(func=run)


WHERE = ("internal", "sumo")  # where the evaluations run (--in)
DEFAULT_SUMO_BUDGET = 120  # candidates a search in SUMO evaluates unless --budget says
DEFAULT_SUMO_SEEDS = 3  # SUMO seeds of every evaluation unless --seeds or the scenario's sumo.seeds say
SUMO_ONLY = ("seeds", "popsize", "workers", "scheduler")


def sumo_seeds(text: str | None, sc) -> list[int]:
    """--seeds: a count N (0 .. N-1) or a comma-separated list; none: the scenario's sumo.seeds, else the default."""
    from ..sumo_settings import MAX_SEEDS

    if text is None:
        return list(sc.sumo.seeds) or list(range(DEFAULT_SUMO_SEEDS))
    allowed = f"a count in [1, {MAX_SEEDS}] or a comma-separated list of seeds in [0, 2^31)"
    try:
        if "," in text:
            seeds = [int(t) for t in text.split(",") if t.strip()]
        else:
            n = int(text)
            if not 1 <= n <= MAX_SEEDS:
                raise ConfigError("seeds", f"must be {allowed} (got {text!r})")
            seeds = list(range(n))
    except ValueError:
        raise ConfigError("seeds", f"must be {allowed} (got {text!r})") from None
    if not seeds or len(seeds) > MAX_SEEDS or not all(0 <= k < 2**31 for k in seeds):
        raise ConfigError("seeds", f"must be {allowed} (got {text!r})")
    if len(set(seeds)) != len(seeds):
        raise ConfigError("seeds", f"must not repeat a seed (got {text!r})")
    return seeds


def run(args):
    if args.where == "sumo":
        return run_in_sumo(args)
    sc, x0, bounds = internal_inputs(args)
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
        return report_ensemble(args, ens, res)
    with OutputDir(args.out) as out:
        res = jobs.optimize_job(
            sc, args.controller, out.path, opts, not args.no_figures, trajectories=args.trajectories
        )
    return report_scenario(args, sc, res)


def internal_inputs(args):
    """``optimize`` (--in internal): every input checked before anything runs or is written (one line, exit 2);
    the scenario, the start (None: the controller's) and the bounds. Sets ``args.maxiter``'s default."""
    for flag in SUMO_ONLY:
        if getattr(args, flag) is not None:
            raise ConfigError(flag, "applies to --in sumo only")
    sc = scenario_from_args(args)
    if args.controller == "none":
        raise ConfigError("controller", "'none' has no parameters; choose one that has (ringsumo scenarios)")
    args.maxiter = 200 if args.maxiter is None else args.maxiter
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
    return sc, x0, bounds


def report_ensemble(args, ens, res: dict) -> int:
    """An ensemble's optimisation on stdout (each member's figures), and its exit status: 1 where a member
    collides under the optimised parameters."""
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


def report_scenario(args, sc, res: dict) -> int:
    """One scenario's optimisation on stdout, a warning where L-BFGS-B did not converge (with what to try), and
    the exit status."""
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


def run_in_sumo(args):
    """``optimize --in sumo``: every input checked before anything runs or is written (one line, exit 2)."""
    sc = scenario_from_args(args)
    if args.controller == "none":
        raise ConfigError("controller", "'none' has no parameters; choose one that has (ringsumo scenarios)")
    if load_ensemble(args.scenario, overrides_from_args(args.set)) is not None:
        raise ConfigError("in", "sumo optimises on one scenario, not an ensemble: run a member's scenario.toml")
    if args.method != "global":
        raise ConfigError(
            "method", f"--in sumo searches by CMA-ES alone (global): SUMO gives no gradient (got {args.method})"
        )
    for flag, given in (
        ("maxiter", args.maxiter is not None),
        ("restarts", args.restarts != 0),
        ("starts", args.starts != 2),
    ):
        if given:
            raise ConfigError(flag, "applies to --in internal only (the search in SUMO has no L-BFGS-B)")
    if args.trajectories:
        raise ConfigError("trajectories", "applies to --in internal only (a search in SUMO writes no trajectories)")
    budget = DEFAULT_SUMO_BUDGET if args.budget is None else args.budget
    if budget < 2:
        raise ConfigError("budget", f"must be an integer >= 2 candidates with --in sumo (got {budget})")
    if args.popsize is not None and not 2 <= args.popsize <= budget:
        raise ConfigError("popsize", f"must be an integer in [2, budget = {budget}] (got {args.popsize})")
    if args.seed < 0:
        raise ConfigError("seed", f"must be an integer >= 0 (got {args.seed})")
    workers = 2 if args.workers is None else args.workers
    if workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (got {workers})")
    seeds = sumo_seeds(args.seeds, sc)
    x0 = params_from_args(sc, args.controller, args.x0, "x0") if args.x0 else None
    bounds = bounds_from_args(args.bounds)
    from ringsumo.optimizer.optimize import check_start

    from ..ring import scenario_spec

    check_start(scenario_spec(sc, args.controller), x0, bounds)
    from .. import jobs

    opts = jobs.OptimizeOptions(
        method="global", budget=budget, seed=args.seed, x0=x0, bounds=bounds, keep_best_on_interrupt=True
    )
    with OutputDir(args.out) as out:
        res = jobs.optimize_in_sumo_job(
            sc, args.controller, out.path, opts, seeds, workers, args.scheduler or "", args.popsize
        )
    s = res["sumo"]["summary"]
    gain = "-" if s is None or s["mean_gain"] is None else f"{s['mean_gain']:+.3f} m/s"
    print(
        f"{sc.name}  {args.controller} optimised in SUMO ({res['sumo_setting']}; seeds "
        f"{','.join(map(str, res['seeds_run']))}): mean speed {res['mean_speed']:.4f} m/s  gain {gain} over no "
        f"control  objective {res['objective']!r}  evals {res['n_evals']}  {res['wall_s']:.1f} s"
    )
    print(
        "params "
        + ", ".join(f"{n}={v!r}" for n, v in zip(res["optimization"]["param_names"], res["params"], strict=True))
    )
    if res["interrupted"]:
        return interrupted_exit(args, res["interrupted_by"])
    if s is not None and (s["collisions"] or s["failed_seeds"]):
        print(
            f"ringsumo optimize: failed: the best candidate collides ({s['collisions']} collision(s)) or did not "
            f"finish (seeds {s['failed_seeds']}) in SUMO; see {args.out}/results.json",
            file=sys.stderr,
        )
        return 1
    return 0
