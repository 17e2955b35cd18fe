"""The sweep file: its [sweep] table read and checked into a SweepSpec (see ringsumo.sweep for the format)."""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..fields import Field, Rule, check_rules, check_table
from ..io import read_toml
from ..models.controllers import get_controller, with_parameters
from ..scenario import AV_PLACEMENTS, load_scenario
from .grid import points, scenario_of  # (the grid knows a SweepSpec as a type only)


@dataclass(frozen=True)
class SweepSpec:
    base: str
    controllers: tuple[str, ...]
    n_av: tuple[int, ...]
    av_placement: str = "even"
    mode: str = "optimize"
    method: str = "multistart"
    budget: int = 2000
    starts: int = 2
    maxiter: int = 60
    seed: int = 0
    validate: tuple[int, ...] = ()
    workers: int = 2
    scheduler: str = ""
    robustness: bool = True
    grid: tuple[tuple[str, tuple], ...] = ()
    params: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        d = {
            k: getattr(self, k)
            for k in (
                "base",
                "controllers",
                "n_av",
                "av_placement",
                "mode",
                "starts",
                "maxiter",
                "seed",
                "grid",
                "params",
            )
        }
        if self.method != "multistart":  # (multistart sweeps keep the digest they had as 'local' sweeps)
            d.update(method=self.method, budget=self.budget)
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=list).encode()).hexdigest()[:16]


def _controllers(s: dict, need) -> None:
    """[sweep] controllers: built-in or external (installed, or module:attribute), as for --controller, each
    with parameters to tune (every point reports the uncontrolled ring as its baseline already)."""
    for c in s.get("controllers", DEFAULTS["controllers"]):
        try:
            controller = get_controller(c)
        except ConfigError as e:  # (named as the sweep file names it)
            raise ConfigError("sweep.controllers", e.message) from None
        choice = f"each must be one of {', '.join(with_parameters())} or module:attribute of an ExternalController"
        need(bool(controller.n_params), "controllers", f"'{c}' has no parameters; {choice}")


def _check_evaluated(s: dict, need) -> None:
    """mode = 'evaluate': every controller's parameters given, a list of numbers its spec accepts."""
    if s.get("mode", DEFAULTS["mode"]) != "evaluate":
        return
    params = s.get("params", {})
    for c in s.get("controllers", DEFAULTS["controllers"]):
        need(c in params, f"params.{c}", "mode = 'evaluate' needs the parameters of every controller")
        need(
            isinstance(params[c], list) and all(_is_number(x) for x in params[c]),
            f"params.{c}",
            f"must be a list of numbers (got {params[c]!r})",
        )
        get_controller(c).check_params(params[c], f"sweep.params.{c}")


def _no_dates(s: dict, need) -> None:
    """No scenario field takes a TOML date, and the points' JSON digest cannot hold one."""
    for k, vals in s.get("grid", {}).items():
        need(
            not _has_date(vals),
            f"grid.{k}",
            "values must be numbers, strings, booleans or lists of them, not dates or times",
        )


def _base_loads(s: dict, need) -> None:
    load_scenario(s.get("scenario", DEFAULTS["scenario"]))  # a bad base fails here, before any work


# The [sweep] table, key by key (ringsumo.fields): what load_sweep walks and the reference prints
SWEEP_FIELDS = (
    Field("scenario", str, "the base of every point: a built-in or a TOML file (relative to the sweep file)", "paper"),
    Field(
        "controllers",
        list,
        "the controllers to tune, as for --controller: built-in, installed, module:attribute",
        ["fs"],
        items=Field("", str, ""),
        min_items=1,
    ),
    Field(
        "n_av",
        list,
        "AVs per ring (penetration = n_av / n_vehicles)",
        [1],
        "-",
        items=Field("", int, "", lower=1),
        min_items=1,
    ),
    Field(
        "av_placement",
        str,
        "where the AVs sit (tail-of-jam places one; with more, even)",
        "even",
        choices=AV_PLACEMENTS,
    ),
    Field("mode", str, "optimize, or evaluate at the given params", "optimize", choices=("optimize", "evaluate")),
    Field(
        "method",
        str,
        "multistart: L-BFGS-B from `starts` points; global: CMA-ES, then L-BFGS-B ('local', as older files "
        "say, is read as multistart)",
        "multistart",
        choices=("multistart", "global", "local"),
    ),
    Field("starts", int, "multistart: the paper's x0 plus random starts, run in lockstep", 2, "-", 1),
    Field("budget", int, "global: rollouts per point", 2000, "-", 24),
    Field("maxiter", int, "L-BFGS-B iterations of each start", 60, "-", 1),
    Field("seed", int, "seed of the random starts and of CMA-ES", 0, "-"),
    Field(
        "validate",
        (bool, list),
        "n_av values whose points are also run in SUMO (true: all, false: none)",
        False,
        items=Field("", int, ""),
    ),
    Field("workers", int, "local processes", 2, "-", 1),
    Field("scheduler", str, 'a Dask scheduler address to run the points on instead, e.g. "tcp://127.0.0.1:8786"', ""),
    Field("robustness", bool, "parameters optimised at each grid point, evaluated at the others", True),
    Field(
        "grid",
        dict,
        "[sweep.grid]: any scenario field (dotted for the IDM) = its values",
        {},
        items=Field("", list, "", min_items=1),
    ),
    Field("params", dict, "[sweep.params], mode = evaluate: the parameters of each controller", {}),
    Field("name", str, "a label for the file (not read)", ""),
)
# What the keys cannot say alone, in order; then every grid point must be a valid scenario (load_sweep)
SWEEP_RULES = (
    Rule(("scenario",), "a built-in or a scenario file that loads", _base_loads),
    Rule(("controllers",), "each a controller with parameters (none has none)", _controllers),
    Rule(("params",), "mode = evaluate: a list of numbers for every controller, within its bounds", _check_evaluated),
    Rule(("grid",), "no dates or times; every point a valid scenario", _no_dates),
)
SWEEP_KEYS = {f.name for f in SWEEP_FIELDS}
# the defaults of the keys, read where a file leaves a key out
DEFAULTS = {f.name: f.default for f in SWEEP_FIELDS}


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _has_date(v) -> bool:
    if isinstance(v, (list, tuple)):
        return any(_has_date(x) for x in v)
    if isinstance(v, dict):
        return any(_has_date(x) for x in v.values())
    return isinstance(v, (datetime.date, datetime.time))  # (datetime.datetime is a date)


def load_sweep(path) -> SweepSpec:
    """The sweep file at ``path``, every key checked (a ConfigError naming it: SWEEP_FIELDS, then SWEEP_RULES),
    every grid point a valid scenario."""
    path = Path(path)
    data = read_toml(path, "sweep")
    s = data.get("sweep")
    if not isinstance(s, dict):
        raise ConfigError("sweep", "the file needs a [sweep] table")
    unknown = sorted(set(s) - SWEEP_KEYS)
    if unknown:
        raise ConfigError(f"sweep.{unknown[0]}", f"unknown key; allowed: {', '.join(sorted(SWEEP_KEYS))}")
    check_table(s, SWEEP_FIELDS, "sweep.")
    s = {**DEFAULTS, **s}
    if s["scenario"].endswith(".toml") and not Path(s["scenario"]).is_absolute():
        s["scenario"] = str(path.parent / s["scenario"])
    check_rules(s, SWEEP_RULES, "sweep.")
    n_av = tuple(s["n_av"])
    val = s["validate"]
    method = s["method"]
    if method == "local":
        # what sweeps called 'local' before one optimiser entry existed: L-BFGS-B from `starts` points, which is
        # multistart everywhere now ('local' alone is L-BFGS-B from x0); such files run as they always did
        method = "multistart"
    spec = SweepSpec(
        base=s["scenario"],
        controllers=tuple(s["controllers"]),
        n_av=n_av,
        av_placement=s["av_placement"],
        mode=s["mode"],
        method=method,
        budget=s["budget"],
        starts=s["starts"],
        maxiter=s["maxiter"],
        seed=s["seed"],
        validate=n_av if val is True else () if val is False else tuple(val),
        workers=s["workers"],
        scheduler=s["scheduler"],
        robustness=s["robustness"],
        grid=tuple((k, tuple(v)) for k, v in s["grid"].items()),
        params=dict(s["params"]),
    )
    for p in points(spec):  # every grid point must be a valid scenario: fail now, not in a worker
        scenario_of(p)
    return spec
