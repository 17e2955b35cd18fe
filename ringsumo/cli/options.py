"""What the commands share: the parser that fails in one line, --scenario / --set / --controller / --out,
--params / --params-from (written once here), --method and its settings, and the parsing of their values."""

from __future__ import annotations

import argparse
import signal
import sys
import tomllib

import numpy as np

from ..errors import ConfigError
from ..models.controllers import CONTROLLERS, get_controller
from ..scenario import builtin_names, load_scenario


class Parser(argparse.ArgumentParser):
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
    overrides = overrides_from_args(args.set)
    if getattr(args, "safety", False):
        overrides["safety"] = True
    return load_scenario(args.scenario, overrides)


def params_from_run(path: str, controller: str) -> list[float]:
    """The parameters of an earlier run: its directory or its results.json, at full precision."""
    import json
    from pathlib import Path

    f = Path(path)
    if f.suffix == ".npz":  # a neural controller's weights (ringsumo.models.mlp.save)
        load = get_controller(controller).load_params
        if load is None:
            raise ConfigError("params-from", f"an .npz holds mlp weights; controller '{controller}' takes a run")
        return [float(v) for v in load(f)]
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
    from ..ring import scenario_spec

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


def method_args(p, budget=None):
    from ..jobs import DEFAULT_METHOD, METHODS

    p.add_argument(
        "--method",
        choices=METHODS,
        default=DEFAULT_METHOD,
        help="global: CMA-ES over batched rollouts, then adjoint L-BFGS-B from the best points and from "
        "x0 (default); local: adjoint L-BFGS-B from x0 (the paper's method); multistart: adjoint L-BFGS-B "
        "from --starts points at once (x0 and random ones)",
    )
    p.add_argument("--starts", type=int, default=2, help="multistart: starting points, x0 first (default 2)")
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
    if args.starts < 1:
        raise ConfigError("starts", f"must be an integer >= 1 (got {args.starts})")
    if args.starts != 2 and args.method != "multistart":
        raise ConfigError("starts", "applies to --method multistart only")


def no_ensemble_files(args):
    for flag in ("trajectories", "fcd"):
        if getattr(args, flag, False):
            raise ConfigError(
                flag, "is written for one scenario, not an ensemble: run the member's scenario.toml on its own"
            )


def interrupted_exit(args, by: str) -> int:
    """An optimisation stopped by a signal kept its best point: say so, exit as the signal asks (130 / 143)."""
    print(
        f"ringsumo {args.command}: interrupted by {by}; kept the best parameters found so far in "
        f"{args.out}/results.json (marked interrupted)",
        file=sys.stderr,
    )
    return 128 + int(signal.Signals[by])


NUMERIC_OPTIONS = ("--params", "--x0", "--bounds")  # values that may start with a minus sign


def _is_negative_number(v: str | None) -> bool:
    return v is not None and v[:1] == "-" and (v[1:2].isdigit() or v[1:2] == ".")


def join_negative_values(argv: list[str]) -> list[str]:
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


def scenario_args(p, controller=True, out=True):
    """--scenario and --set; --controller; --out, --no-figures and --trajectories: what most commands take."""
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
        p.add_argument(
            "--safety",
            action="store_true",
            help="the controller inside the safety layer: its command capped by the speed from which it still stops "
            "behind its leader (as --set safety=true; safety_decel, safety_gap, safety_tau set its numbers)",
        )
    if out:
        p.add_argument("--out", required=True, help="output directory (must be new or empty)")
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
        p.add_argument(
            "--trajectories",
            action="store_true",
            help="also write trajectories.npz: time, positions, speeds, gaps, AV indices (docs/results.md)",
        )


def params_args(p):
    """--params and --params-from, the same on every command that runs a controller."""
    p.add_argument("--params", help="comma-separated controller parameters (default: the paper's defaults)")
    p.add_argument(
        "--params-from",
        metavar="RUN",
        help="the parameters of an earlier run: its directory or results.json; for mlp also an .npz of its weights",
    )


def calibration_args(p):
    """What ``calibrate`` takes besides --scenario / --set / --out (and what a pipeline stage would share)."""
    from ringsumo.optimizer.calibration import DEFAULT_SPACING_WEIGHT, FIT_NAMES, MODES

    from ..calibration import DEFAULT_BUDGET

    p.add_argument(
        "--trajectories",
        required=True,
        metavar="FILE",
        help="observed trajectories: ringsumo's trajectories.npz, a CSV of vehicle_id,time_s,position_m,speed_mps "
        "(positions along the scenario's ring or road) or SUMO FCD XML (with --net)",
    )
    p.add_argument("--net", metavar="FILE", help="the SUMO net an FCD file was recorded on (FCD input only)")
    p.add_argument(
        "--mode",
        choices=MODES,
        default="leader-replay",
        help="leader-replay: each vehicle follows its observed leader, fitted on its own (default); platoon: "
        "the ring (road) simulated from the observed state, AVs and the road's leader replayed",
    )
    p.add_argument(
        "--fit",
        default=",".join(FIT_NAMES),
        help=f"comma-separated IDM parameters to fit, of {','.join(FIT_NAMES)} (default all; delta never)",
    )
    p.add_argument("--per-vehicle", action="store_true", help="each vehicle its own values (default: shared)")
    p.add_argument(
        "--segment-s",
        type=float,
        metavar="SECONDS",
        help="restart the simulation from the observed state every SECONDS, a multiple of dt (default: never)",
    )
    p.add_argument(
        "--spacing-weight",
        type=float,
        default=DEFAULT_SPACING_WEIGHT,
        metavar="W",
        help=f"weight of the squared spacing error against the squared speed error [1/s^2] "
        f"(default {DEFAULT_SPACING_WEIGHT:g})",
    )
    p.add_argument("--from-s", type=float, metavar="T", help="fit the rows from time T [s] of the file on")
    p.add_argument("--to-s", type=float, metavar="T", help="fit the rows up to time T [s] of the file")
    p.add_argument("--av-index", metavar="I,J", help="vehicles to replay, not fit (default: the AVs the file records)")
    p.add_argument(
        "--method",
        choices=("global", "local"),
        default="global",
        help="global: CMA-ES, then adjoint L-BFGS-B from the best points and the start (default); local: "
        "adjoint L-BFGS-B from the scenario's drivers",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=DEFAULT_BUDGET,
        help=f"global: rollouts of the population search per fit (default {DEFAULT_BUDGET})",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the global search (default 0)")


def calibration_options_from_args(args):
    from ..calibration import CalibrationOptions

    fit = tuple(f.strip() for f in args.fit.split(",") if f.strip())
    av = None
    if args.av_index is not None:
        try:
            av = tuple(int(t) for t in args.av_index.split(",") if t.strip())
        except ValueError:
            raise ConfigError("av-index", f"must be comma-separated vehicle indices (got {args.av_index!r})") from None
    return CalibrationOptions(
        mode=args.mode,
        fit=fit,
        per_vehicle=args.per_vehicle,
        segment_s=args.segment_s,
        spacing_weight=args.spacing_weight,
        method=args.method,
        budget=args.budget,
        seed=args.seed,
        t_from=args.from_s,
        t_to=args.to_s,
        av_index=av,
    )


def energy_line(e: dict) -> str:
    """The energy block of a results.json in one line (simulate, optimize)."""
    f, saving = e["fuel_l_per_100km"], e["saving_vs_no_control"]

    def num(x, fmt: str) -> str:  # null: a group that did not move over the horizon (or no AVs)
        return "n/a" if x is None else format(x, fmt)

    has_avs = f["avs"] is not None or f["humans"] != f["all"]
    avs = f" (humans {num(f['humans'], '.3f')}, AVs {num(f['avs'], '.3f')})" if has_avs else ""
    co2 = num(e["co2_g_per_km"]["all"], ".1f")
    line = f"fuel {num(f['all'], '.3f')} l/100 km{avs}  CO2 {co2} g/km  [{e['emission_class']}]"
    if saving is not None:
        line += f"  fuel saving over no control {saving['fuel_percent']:+.2f} %"
    return line
