"""The ``ringsumo`` command. This module and ringsumo.pipeline are the only places that join the simulator,
the optimiser and SUMO."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from .ensemble import load_ensemble
from .errors import ConfigError, Interrupted, SimulationError, signal_name, signal_of
from .io import OutputDir, stderr_progress, to_json
from .models.controllers import CONTROLLERS, get_controller
from .scenario import builtin_names, load_scenario


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parse_value(text: str):
    """A TOML value (30, 0.8, "sumo", [1, 2], {v0 = 0.1}), or else the text itself, as a string. Text that
    parses only as more than one value (``30\nhuman = 5``) is the text too: the rest was silently dropped."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except (tomllib.TOMLDecodeError, RecursionError):  # (tomllib recurses once per level of nested arrays)
        return text
    return doc["v"] if list(doc) == ["v"] else text


def overrides_from_args(pairs) -> dict:
    """``--set key=value`` (``human.a=0.8``, ``horizon_steps=1000``) into a nested dict."""
    out: dict = {}
    for pair in pairs or ():
        if "=" not in pair:
            raise ConfigError("set", f"expects key=value (got {pair!r})")
        key, value = pair.split("=", 1)
        parts = key.strip().split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
            if not isinstance(d, dict):
                raise ConfigError(f"set.{key}", f"'{p}' is a table of fields; set its fields as {p}.NAME=VALUE")
        if isinstance(d.get(parts[-1]), dict):
            raise ConfigError(f"set.{key}", "is a table of fields; set its fields one by one")
        d[parts[-1]] = _parse_value(value.strip())
    return out


def scenario_from_args(args):
    return load_scenario(args.scenario, overrides_from_args(args.set))


def params_from_run(path: str, controller: str) -> list[float]:
    """The parameters of an earlier run: its directory or its results.json, at full precision."""
    import json
    from pathlib import Path

    f = Path(path)
    f = f / "results.json" if f.is_dir() else f
    try:
        res = json.loads(f.read_text())
    except (OSError, ValueError, RecursionError) as e:  # (json recurses once per level of nesting)
        raise ConfigError("params-from", f"cannot read the results of a run from {f}: {e}") from None
    if not isinstance(res, dict) or "params" not in res:
        raise ConfigError("params-from", f"{f} holds no parameters (is it a ringsumo results.json?)")
    if res.get("controller") not in (None, controller):
        raise ConfigError(
            "params-from", f"{f} holds parameters of controller '{res['controller']}', not '{controller}'"
        )
    values = res["params"]
    if not isinstance(values, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise ConfigError("params-from", f"{f}: params must be a list of numbers (got {values!r:.60})")
    return [float(v) for v in values]


def params_from_args(sc, controller: str, text: str | None, field: str = "params", params_from: str | None = None):
    from .ring import scenario_spec

    spec = scenario_spec(sc, controller)
    if params_from is not None:
        if text is not None:
            raise ConfigError("params-from", "give either --params or --params-from, not both")
        values = params_from_run(params_from, controller)
        if len(values) != spec.n_params:
            raise ConfigError(
                "params-from",
                f"the run has {len(values)} parameters; controller '{controller}' on "
                f"this scenario takes {spec.n_params} ({', '.join(spec.param_names)})",
            )
        return spec.check_params(values, "params-from")
    if text is None:
        return np.asarray(spec.default_params, dtype=float)
    try:
        values = [float(t) for t in text.split(",") if t.strip() != ""]
    except ValueError:
        raise ConfigError(field, f"must be comma-separated numbers (got {text!r})") from None
    if len(values) != spec.n_params:
        raise ConfigError(
            field,
            f"controller '{controller}' takes {spec.n_params} parameters "
            f"({', '.join(spec.param_names) or 'none'}), got {len(values)}",
        )
    return spec.check_params(values, field)


def bounds_from_args(text: str | None):
    if text is None:
        return None
    try:
        nums = [float(t) for t in text.replace(":", ",").split(",") if t.strip() != ""]
    except ValueError:
        raise ConfigError("bounds", f"must be low:high pairs separated by commas (got {text!r})") from None
    if len(nums) % 2:
        raise ConfigError("bounds", "must be low:high pairs separated by commas")
    return [(nums[i], nums[i + 1]) for i in range(0, len(nums), 2)]


progress = stderr_progress


PIPELINE_BUDGET = 1000  # rollouts an optimisation in the pipeline: its nine optimisations within its 45 s target
# (measured: 1,500 took 54.5 s with the road stage, 1,000 39.3 s, with Table 1 and sumo-twin as good)


def method_args(p, budget=None):
    from .jobs import DEFAULT_METHOD, METHODS

    p.add_argument(
        "--method",
        choices=METHODS,
        default=DEFAULT_METHOD,
        help="global: CMA-ES over batched rollouts, then adjoint L-BFGS-B from the best points and from "
        "x0 (default); local: adjoint L-BFGS-B from x0 (the paper's method)",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=budget,
        help="global: rollouts the population search may spend (default "
        f"{budget if budget else 'ringsumo.optimizer.global_search.DEFAULT_BUDGET = 6000'})",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the global search (default 0)")


def check_method_args(args):
    from ringsumo.optimizer.global_search import DEFAULT_POPSIZE

    if args.budget is not None and args.budget < DEFAULT_POPSIZE:
        raise ConfigError(
            "budget", f"must be an integer >= {DEFAULT_POPSIZE} rollouts, one generation (got {args.budget})"
        )
    if args.seed < 0:
        raise ConfigError("seed", f"must be an integer >= 0 (got {args.seed})")


# -- subcommands -------------------------------------------------------------------------------------
# Each command checks its input before it imports the heavy parts (scipy, matplotlib, SUMO): bad input answers
# in a fraction of a second.
def cmd_simulate(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from . import jobs

    with OutputDir(args.out) as out:
        res = jobs.simulate_job(
            sc, args.controller, p, out.path, figures=not args.no_figures, trajectories=args.trajectories
        )
    m = res["metrics"]
    print(
        f"{sc.name}  controller={args.controller}  mean speed {m['mean_speed']:.4f} m/s  "
        f"flow {m['flow_veh_per_h']:.1f} veh/h  min gap {m['min_gap']:.3f} m  "
        f"collisions {m['collisions']['count']}  objective {res['objective']!r}"
    )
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


def cmd_gradient(args):
    sc = scenario_from_args(args)
    if args.controller == "none":
        raise ConfigError("controller", "'none' has no parameters; choose one that has (ringsumo scenarios)")
    if not args.fd_step > 0:
        raise ConfigError("fd-step", f"must be > 0 (got {args.fd_step})")
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from . import jobs

    out = jobs.gradient_job(sc, args.controller, p, check=args.check, fd_step=args.fd_step)
    sys.stdout.write(to_json(out))
    if args.check == "cs" and not out["relative_error_norm"] <= CS_CHECK_TOL:
        # complex step differentiates the controller's own accel: a disagreement means its partials are wrong
        w = out["worst_parameter"]
        print(
            f"ringsumo gradient: failed: the adjoint gradient disagrees with complex step (relative error "
            f"{out['relative_error_norm']:.2e} > {CS_CHECK_TOL:g}), most at parameter {w['name']} "
            f"({w['relative_error']:.2e}): check the controller's partials",
            file=sys.stderr,
        )
        return 1
    return 0


CS_CHECK_TOL = 1e-6  # adjoint against complex step: they agree to ~1e-9 wherever the partials are right


def cmd_optimize(args):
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

    from .ring import scenario_spec

    check_start(scenario_spec(sc, args.controller), x0, bounds)  # fail before any output exists
    ens = load_ensemble(args.scenario, overrides_from_args(args.set))
    from . import jobs

    opts = jobs.OptimizeOptions(
        method=args.method,
        budget=args.budget,
        seed=args.seed,
        maxiter=args.maxiter,
        x0=x0,
        bounds=bounds,
        restarts=args.restarts,
        keep_best_on_interrupt=True,  # Ctrl-C / SIGTERM: results.json keeps the best so far, marked interrupted
    )
    if ens is not None:
        _no_ensemble_files(args)
        with OutputDir(args.out) as out:
            res = jobs.optimize_ensemble_job(ens, args.controller, out.path, opts, progress, not args.no_figures)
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
            return _interrupted_exit(args, res["interrupted_by"])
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
            sc, args.controller, out.path, opts, progress, not args.no_figures, trajectories=args.trajectories
        )
    o = res["optimization"]
    print(
        f"{sc.name}  {args.controller} optimised ({o['method']}): mean speed {o['mean_speed']:.4f} m/s  objective "
        f"{o['objective']!r}  evals {o['n_evals']}  {o['wall_s']:.1f} s  ({o['message']})"
    )
    # full precision (repr): printed parameters re-run to the same objective; or use --params-from RUN
    print("params " + ", ".join(f"{n}={v!r}" for n, v in zip(o["param_names"], o["params"], strict=True)))
    if res["interrupted"]:
        return _interrupted_exit(args, res["interrupted_by"])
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


def _no_ensemble_files(args):
    for flag in ("trajectories", "fcd"):
        if getattr(args, flag, False):
            raise ConfigError(
                flag, "is written for one scenario, not an ensemble: run the member's scenario.toml on its own"
            )


def _interrupted_exit(args, by: str) -> int:
    """An optimisation stopped by a signal kept its best point: say so, exit as the signal asks (130 / 143)."""
    print(
        f"ringsumo {args.command}: interrupted by {by}; kept the best parameters found so far in "
        f"{args.out}/results.json (marked interrupted)",
        file=sys.stderr,
    )
    return 128 + int(signal.Signals[by])


def cmd_netgen(args):
    overrides = overrides_from_args(args.set)
    scenarios = [load_scenario(name, overrides) for name in args.scenario or list(builtin_names())]
    from .sumo import netgen

    with OutputDir(args.out) as out:  # like every command: a new or empty directory, nothing partial left
        written = [(sc, netgen.write_scenario_files(sc, out.path)) for sc in scenarios]
    for sc, files in written:
        print(f"{sc.name}: " + ", ".join(str(args.out / f.relative_to(out.path)) for f in files.values()))
    return 0


def cmd_validate(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    ens = load_ensemble(args.scenario, overrides_from_args(args.set))
    from . import jobs

    if ens is not None:
        _no_ensemble_files(args)
        with OutputDir(args.out) as out:
            res = jobs.validate_ensemble_job(ens, args.controller, p, out.path, progress=progress)
        print(res["table_md"])
        if res["failures"]:
            print("validation FAILED: " + "; ".join(res["failures"]), file=sys.stderr)
            return 1
        return 0

    if args.fcd_period is not None and not args.fcd:
        raise ConfigError("fcd-period", "applies with --fcd only")
    fcd_period = None
    if args.fcd:
        from .sumo.fcd import DEFAULT_PERIOD, period_steps

        fcd_period = DEFAULT_PERIOD if args.fcd_period is None else args.fcd_period
        period_steps(sc, fcd_period)  # a bad period fails before any output exists
    with OutputDir(args.out) as out:
        res = jobs.validate_job(
            sc,
            args.controller,
            p,
            out.path,
            figures=not args.no_figures,
            progress=progress,
            trajectories=args.trajectories,
            fcd_period=fcd_period,
        )
    print(res["table_md"])
    if not res["passed"]:
        print("validation FAILED: " + "; ".join(res["failures"]), file=sys.stderr)
        return 1
    if res.get("agree") is False:
        print(
            "warning: the simulators disagree although the flavour reproduces SUMO's step "
            f"(first at step {res['first_divergence_step']}); see results.json",
            file=sys.stderr,
        )
    return 0


def cmd_pipeline(args):
    from . import pipeline

    out = args.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}"
    if args.workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (got {args.workers})")
    check_method_args(args)
    try:
        return pipeline.run_pipeline(
            out,
            quick=args.quick,
            progress=progress,
            workers=args.workers,
            method=args.method,
            budget=args.budget,
            seed=args.seed,
        )
    except KeyboardInterrupt as e:  # run_pipeline kept the finished stages before passing it on
        kept = (
            f"the stages that finished are in {out}/results.json and report.md (marked interrupted)"
            if (Path(out) / "results.json").exists()
            else "no partial output left"
        )
        print(f"ringsumo pipeline: interrupted by {signal_name(e)}; {kept}", file=sys.stderr)
        return 128 + signal_of(e)


def cmd_sweep(args):
    from . import sweep

    if args.workers is not None and args.workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (got {args.workers})")
    try:
        summary = sweep.run_sweep(args.file, args.out, workers=args.workers, progress=progress)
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


def cmd_watch(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from .sumo import watch

    res = watch.watch(sc, args.controller, p, args.end, args.screenshot, progress)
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


def cmd_animate(args):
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
    from .animate import animate_npz

    info = animate_npz(npz, out, fps=args.fps, every=args.every, title=title)
    print(
        f"wrote {out}: {info['frames']} frames, a frame every {info['seconds_per_frame']:g} s of simulated time, "
        f"{info['bytes'] / 1e6:.2f} MB"
    )
    return 0


def cmd_warm(args):
    from .warm import warm

    t = warm()
    print(f"compiled core cached ({t:.1f} s)")
    return 0


def cmd_scenarios(args):
    for name in builtin_names():
        sc = load_scenario(name)
        where = f"road {sc.length:g} m, leader {sc.leader_profile}" if sc.is_road else f"ring L={sc.length:.3f} m"
        print(
            f"{name:10s} n={sc.n_vehicles} {where} v_eq={sc.equilibrium_speed:.3f} m/s "
            f"a={sc.human.a} flavour={sc.flavour} dt={sc.dt} warm-up {sc.warmup_steps} steps "
            f"({sc.warmup_steps * sc.dt:g} s), horizon {sc.horizon_steps} steps ({sc.horizon_steps * sc.dt:g} s) "
            f"AVs={sc.n_av} ({sc.av_placement}, {sc.av_policy} parameters)"
        )
    from .models import external

    extra = {}
    for name in external.installed():
        try:
            extra[name] = get_controller(name)
        except ConfigError as e:  # a broken third-party package: listed, not fatal
            print(f"controller {name:7s} (cannot load: {e})")
    for name, spec in {**CONTROLLERS, **extra}.items():
        print(f"controller {name:7s} {spec.description}")
        for n, u, d, x, (lo, hi) in zip(
            spec.param_names, spec.param_units, spec.default_params, spec.x0, spec.bounds, strict=True
        ):
            print(f"    {n:8s} [{u}]  default {d:g}  start {x:g}  bounds [{lo:g}, {hi:g}]")
    print("with av_policy = per-av each AV has its own parameters, named like d1@20 (d1 of the AV that is vehicle 20)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    ap = _Parser(
        prog="ringsumo",
        description="Optimise an AV controller on a ring road with an exact adjoint, "
        "then validate it in SUMO through libsumo.",
    )
    ap.add_argument("--version", action="version", version=f"ringsumo {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(p, controller=True, out=True):
        p.add_argument("--scenario", default="paper", help=f"built-in ({', '.join(builtin_names())}) or FILE.toml")
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override a scenario field, e.g. --set human.a=0.8 --set horizon_steps=1000",
        )
        if controller:
            p.add_argument(
                "--controller",
                default="fs",
                help=f"AV controller: {', '.join(CONTROLLERS)}, a controller another package installs (entry "
                "point group ringsumo.controllers), or module:attribute of a ringsumo ExternalController",
            )
        if out:
            p.add_argument("--out", required=True, help="output directory (must be new or empty)")
            p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
            p.add_argument(
                "--trajectories",
                action="store_true",
                help="also write trajectories.npz: time, positions, speeds, gaps, AV indices (docs/results.md)",
            )

    p = sub.add_parser("simulate", help="run a scenario in the internal simulator")
    common(p)
    p.add_argument("--params", help="comma-separated controller parameters (default: the paper's defaults)")
    p.add_argument(
        "--params-from", metavar="RUN", help="the parameters of an earlier run: its directory or results.json"
    )
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("gradient", help="the loss and its adjoint gradient as JSON")
    common(p, out=False)
    p.add_argument("--params", help="comma-separated controller parameters (default: the paper's defaults)")
    p.add_argument(
        "--params-from", metavar="RUN", help="the parameters of an earlier run: its directory or results.json"
    )
    p.add_argument(
        "--check",
        nargs="?",
        const="cs",
        choices=["cs", "fd"],
        help="compare with an independent derivative: cs (the default) complex step, which agrees with the "
        "adjoint to rounding; fd central finite differences, which on a long rough horizon do not "
        "settle as the step shrinks (use them on short horizons)",
    )
    p.add_argument("--fd-step", type=float, default=1e-5, help="relative finite-difference step (default 1e-5)")
    p.set_defaults(func=cmd_gradient)

    p = sub.add_parser("optimize", help="L-BFGS-B with the adjoint gradient")
    common(p)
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
    p.set_defaults(func=cmd_optimize)

    p = sub.add_parser("netgen", help="generate the SUMO network, routes and sumocfg of scenarios")
    p.add_argument(
        "--scenario", action="append", help="built-in name or FILE.toml (repeatable; default: every built-in)"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a field of every scenario, e.g. --set n_vehicles=30",
    )
    p.add_argument(
        "--out",
        required=True,
        type=Path,
        help="new or empty directory; one folder per scenario in it (refresh the committed nets with "
        "`rm -r sumo_nets && ringsumo netgen --out sumo_nets`)",
    )
    p.set_defaults(func=cmd_netgen)

    p = sub.add_parser("validate", help="run the scenario in the internal simulator and in SUMO and compare")
    common(p)
    p.add_argument("--params", help="comma-separated controller parameters (default: the paper's defaults)")
    p.add_argument(
        "--params-from", metavar="RUN", help="the parameters of an earlier run: its directory or results.json"
    )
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
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("pipeline", help="reproduce Table 1, validate on sumo-twin in SUMO, transfer and sensitivity")
    p.add_argument("--out", help="output directory (default runs/<timestamp>)")
    p.add_argument("--quick", action="store_true", help="short horizons, for smoke runs")
    p.add_argument("--workers", type=int, default=2, help="processes for the independent stages (default 2)")
    method_args(p, budget=PIPELINE_BUDGET)
    p.set_defaults(func=cmd_pipeline)

    p = sub.add_parser(
        "sweep", help="penetration x controller x scenario grid, optimised or evaluated, optionally in SUMO"
    )
    p.add_argument("file", help="sweep TOML file ([sweep] table)")
    p.add_argument("--out", required=True, help="output directory; rerun with the same directory to resume")
    p.add_argument("--workers", type=int, help="local processes (default: the file's workers, 2)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("watch", help="watch the scenario in sumo-gui, driven by the coupling validate runs (TraCI)")
    common(p, out=False)
    p.add_argument("--params", help="comma-separated controller parameters (default: the paper's defaults)")
    p.add_argument(
        "--params-from", metavar="RUN", help="the parameters of an earlier run: its directory or results.json"
    )
    p.add_argument(
        "--end", type=float, metavar="SECONDS", help="stop after this much simulated time (default: warm-up + horizon)"
    )
    p.add_argument(
        "--screenshot",
        metavar="FILE.png",
        help="save sumo-gui's view at the end and quit (a new file); without it the window stays open at the end",
    )
    p.set_defaults(func=cmd_watch)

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
    p.set_defaults(func=cmd_animate)

    p = sub.add_parser("scenarios", help="list the built-in scenarios and controllers")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("warm", help="compile the simulation core into numba's disk cache (once after installing)")
    p.set_defaults(func=cmd_warm)
    return ap


NUMERIC_OPTIONS = ("--params", "--x0", "--bounds")  # values that may start with a minus sign


def _is_negative_number(v: str | None) -> bool:
    return v is not None and v[:1] == "-" and (v[1:2].isdigit() or v[1:2] == ".")


def _join_negative_values(argv: list[str]) -> list[str]:
    """argparse reads ``--params -1,2`` as two options; hand such a value over as ``--params=-1,2``."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in NUMERIC_OPTIONS and i + 1 < len(argv) and _is_negative_number(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def install_signal_handlers() -> dict:
    """SIGINT and SIGTERM become :class:`~ringsumo.errors.Interrupted` where the program is: the staging
    folders are removed on the way out, an optimisation keeps its best point, the exit status is 130 / 143.
    Returns the previous handlers."""
    return {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, signal.SIGTERM)}


def main(argv=None) -> int:
    args = build_parser().parse_args(_join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    previous = install_signal_handlers()
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"ringsumo {args.command}: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"ringsumo {args.command}: failed: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        print(f"ringsumo {args.command}: interrupted by {signal_name(e)}; no partial output left", file=sys.stderr)
        return 128 + signal_of(e)
    except BrokenPipeError:  # the reader went away (`ringsumo scenarios | head`): nothing left to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except Exception as e:  # a bug or an environment problem: one line; the traceback on request
        if os.environ.get("RINGSUMO_DEBUG"):
            raise
        first = str(e).splitlines()[0] if str(e) else ""
        print(
            f"ringsumo {args.command}: failed: {type(e).__name__}: {first} (set RINGSUMO_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 1
    finally:  # main() called from Python (the tests, a notebook) leaves the caller's handlers as they were
        for s, h in previous.items():
            signal.signal(s, h)


if __name__ == "__main__":
    sys.exit(main())
