"""The sweep file: its [sweep] table read and checked into a SweepSpec (see ringsumo.sweep for the format)."""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..checks import integer
from ..errors import ConfigError
from ..io import read_toml
from ..models.controllers import get_controller, with_parameters
from ..scenario import load_scenario
from .grid import points, scenario_of  # (the grid knows a SweepSpec as a type only)

SWEEP_KEYS = {
    "scenario",
    "controllers",
    "n_av",
    "av_placement",
    "mode",
    "method",
    "starts",
    "budget",
    "maxiter",
    "seed",
    "validate",
    "workers",
    "scheduler",
    "robustness",
    "grid",
    "params",
    "name",
}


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


# the defaults of the optional keys, read where a file leaves a key out
DEFAULTS = {f.name: f.default for f in dataclasses.fields(SweepSpec) if f.default is not dataclasses.MISSING}


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _has_date(v) -> bool:
    if isinstance(v, (list, tuple)):
        return any(_has_date(x) for x in v)
    if isinstance(v, dict):
        return any(_has_date(x) for x in v.values())
    return isinstance(v, (datetime.date, datetime.time))  # (datetime.datetime is a date)


def _err(fld, msg):
    raise ConfigError(f"sweep.{fld}", msg)


def _controllers(s: dict) -> tuple[str, ...]:
    """[sweep] controllers: built-in or external (installed, or module:attribute), as for --controller, each
    with parameters to tune (every point reports the uncontrolled ring as its baseline already)."""
    ctrls = tuple(s.get("controllers", ["fs"]))
    if not ctrls:
        _err("controllers", "must name at least one controller")
    for c in ctrls:
        choice = f"each must be one of {', '.join(with_parameters())} or module:attribute of an ExternalController"
        if not isinstance(c, str):
            _err("controllers", f"{choice} (got {c!r})")
        try:
            controller = get_controller(c)
        except ConfigError as e:
            _err("controllers", e.message)
        if not controller.n_params:
            _err("controllers", f"'{c}' has no parameters; {choice}")
    return ctrls


def _check_evaluated(ctrls, params: dict) -> None:
    """mode = 'evaluate': every controller's parameters given, a list of numbers its spec accepts."""
    for c in ctrls:
        if c not in params:
            _err(f"params.{c}", "mode = 'evaluate' needs the parameters of every controller")
        if not isinstance(params[c], list) or not all(_is_number(x) for x in params[c]):
            _err(f"params.{c}", f"must be a list of numbers (got {params[c]!r})")
        get_controller(c).check_params(params[c], f"sweep.params.{c}")


def _grid(s: dict) -> dict:
    """[sweep.grid]: field = [values], each list non-empty and free of TOML dates (no scenario field takes one,
    and the points' JSON digest cannot hold it)."""
    grid = s.get("grid", {})
    if not isinstance(grid, dict):
        _err("grid", "must be a table of field = [values]")
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            _err(f"grid.{k}", "must be a non-empty list of values")
        if _has_date(vals):
            _err(f"grid.{k}", "values must be numbers, strings, booleans or lists of them, not dates or times")
    return grid


def load_sweep(path) -> SweepSpec:
    """The sweep file at ``path``, every key checked (a ConfigError naming it), every grid point a valid
    scenario."""
    path = Path(path)
    data = read_toml(path, "sweep")
    s = data.get("sweep")
    if not isinstance(s, dict):
        raise ConfigError("sweep", "the file needs a [sweep] table")
    unknown = sorted(set(s) - SWEEP_KEYS)
    if unknown:
        _err(unknown[0], f"unknown key; allowed: {', '.join(sorted(SWEEP_KEYS))}")
    base = s.get("scenario", "paper")
    if str(base).endswith(".toml") and not Path(base).is_absolute():
        base = str(path.parent / base)
    load_scenario(base)  # a bad base fails here, before any work
    for key in ("controllers", "n_av"):
        if key in s and not isinstance(s[key], list):
            _err(key, f"must be a list (got {s[key]!r})")
    for key in ("params", "grid"):
        if key in s and not isinstance(s[key], dict):
            _err(key, f"must be a table (got {s[key]!r})")
    if "validate" in s and not isinstance(s["validate"], (bool, list)):
        _err("validate", f"must be true, false or a list of n_av values (got {s['validate']!r})")
    if not isinstance(s.get("seed", 0), int) or isinstance(s.get("seed", 0), bool):
        _err("seed", f"must be an integer (got {s.get('seed')!r})")
    ctrls = _controllers(s)
    n_av = tuple(s.get("n_av", [1]))
    if not n_av or not all(integer(k) and k >= 1 for k in n_av):
        _err("n_av", f"must be a list of integers >= 1 (got {list(n_av)!r})")
    mode = s.get("mode", "optimize")
    if mode not in ("optimize", "evaluate"):
        _err("mode", f"must be optimize or evaluate (got {mode!r})")
    params = dict(s.get("params", {}))
    if mode == "evaluate":
        _check_evaluated(ctrls, params)
    grid = _grid(s)
    val = s.get("validate", False)
    validate = n_av if val is True else () if val is False else tuple(val)
    if not all(integer(k) for k in validate):  # (an n_av value that is not one validates nothing, silently)
        _err("validate", f"must be true, false or a list of n_av values (got {val!r})")
    method = s.get("method", "multistart")
    if method == "local":
        # what sweeps called 'local' before one optimiser entry existed: L-BFGS-B from `starts` points, which is
        # multistart everywhere now ('local' alone is L-BFGS-B from x0); such files run as they always did
        method = "multistart"
    if method not in ("multistart", "global"):
        _err("method", f"must be multistart or global (got {method!r}; 'local' is read as multistart)")
    for key, lo in (("starts", 1), ("maxiter", 1), ("workers", 1), ("budget", 24)):
        v = s.get(key, DEFAULTS[key])
        if not integer(v) or v < lo:
            _err(key, f"must be an integer >= {lo} (got {v!r})")
    if not isinstance(s.get("scheduler", ""), str):
        _err("scheduler", f'must be a Dask scheduler address such as "tcp://127.0.0.1:8786" (got {s["scheduler"]!r})')
    if not isinstance(s.get("robustness", True), bool):  # (bool("no") is True)
        _err("robustness", f"must be true or false (got {s['robustness']!r})")
    spec = SweepSpec(
        base=str(base),
        controllers=ctrls,
        n_av=n_av,
        av_placement=s.get("av_placement", "even"),
        mode=mode,
        method=method,
        budget=s.get("budget", 2000),
        starts=s.get("starts", 2),
        maxiter=s.get("maxiter", 60),
        seed=s.get("seed", 0),
        validate=validate,
        workers=s.get("workers", 2),
        scheduler=str(s.get("scheduler", "")),
        robustness=bool(s.get("robustness", True)),
        grid=tuple((k, tuple(v)) for k, v in grid.items()),
        params=params,
    )
    for p in points(spec):  # every grid point must be a valid scenario: fail now, not in a worker
        scenario_of(p)
    return spec
