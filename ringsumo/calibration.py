"""``ringsumo calibrate``'s job: read observed trajectories, fit the humans' IDM to them
(ringsumo.optimizer.calibration), write results.json, a figure and ``calibrated.toml``, the scenario with the
fitted drivers, which every command takes as ``--scenario``."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ringsumo.optimizer.calibration import (
    DEFAULT_SPACING_WEIGHT,
    FIT_MAXITER,
    FIT_NAMES,
    FIT_UNITS,
    MODES,
    CalibrationProblem,
    CalibrationResult,
    Observed,
    calibrate,
)

from .dynamics import get_flavour
from .errors import ConfigError
from .io import atomic_write_text, write_results
from .models.idm import FORMS
from .progress import optimisation
from .scenario import HUMAN_FIELDS, Scenario
from .trajectories import read_observed

_log = logging.getLogger(__name__)
DEFAULT_BUDGET = 480  # [rollouts] of the global search per fit: five parameters need few generations
CALIBRATED_FILE = "calibrated.toml"
FIGURE_FILE = "calibration.png"


@dataclass(frozen=True)
class CalibrationOptions:
    """How to fit: what ``ringsumo calibrate`` takes besides the data and the scenario."""

    mode: str = "leader-replay"  # one of MODES
    fit: tuple[str, ...] = FIT_NAMES  # the IDM parameters fitted (delta never)
    per_vehicle: bool = False  # each fitted vehicle its own values, else one set shared by all humans
    segment_s: float | None = None  # [s] segments restarted from the data; None: the whole record in one
    spacing_weight: float = DEFAULT_SPACING_WEIGHT  # [1/s^2] w of the spacing error
    method: str = "global"  # ringsumo.optimizer.METHODS: global (CMA-ES, then L-BFGS-B) or local
    budget: int = DEFAULT_BUDGET  # [rollouts] of the global search, per fit
    seed: int = 0  # of the global search
    t_from: float | None = None  # [s] the rows kept, in the file's clock
    t_to: float | None = None
    av_index: tuple[int, ...] | None = None  # the vehicles replayed rather than fitted (default: the file's AVs)


@dataclass(frozen=True)
class CalibrationRun:
    scenario: Scenario  # the scenario the data were read against
    calibrated: Scenario  # the same with the fitted drivers
    observed: Observed
    problem: CalibrationProblem
    result: CalibrationResult
    record: dict  # results.json


def check_options(sc: Scenario, o: CalibrationOptions) -> int | None:
    """The options checked against the scenario; returns the segment length in steps (None: one segment)."""
    if o.mode not in MODES:
        raise ConfigError("mode", f"must be one of {', '.join(MODES)} (got {o.mode!r})")
    if o.method not in ("global", "local"):
        raise ConfigError("method", f"must be global or local for a calibration (got {o.method!r})")
    if o.budget < 24:
        raise ConfigError("budget", f"must be an integer >= 24 rollouts, one generation (got {o.budget})")
    if o.seed < 0:
        raise ConfigError("seed", f"must be an integer >= 0 (got {o.seed})")
    if not (np.isfinite(o.spacing_weight) and o.spacing_weight >= 0):
        raise ConfigError("spacing-weight", f"must be a number >= 0 [1/s^2] (got {o.spacing_weight!r})")
    if o.segment_s is None:
        return None
    k = round(o.segment_s / sc.dt)
    if not (np.isfinite(o.segment_s) and k >= 1 and abs(k * sc.dt - o.segment_s) <= 1e-9 * max(1.0, o.segment_s)):
        raise ConfigError(
            "segment-s", f"must be a positive multiple of the step dt = {sc.dt:g} s (got {o.segment_s:g})"
        )
    return int(k)


def problem_for(sc: Scenario, observed: Observed, o: CalibrationOptions) -> CalibrationProblem:
    """The fit of ``sc``'s humans to ``observed``, starting from the scenario's own drivers."""
    K = check_options(sc, o)
    flavour = get_flavour(sc.flavour)
    return CalibrationProblem(
        observed,
        flavour.CODE,
        FORMS[flavour.IDM_FORM],
        sc.human_table(),
        mode=o.mode,
        fit=o.fit,
        per_vehicle=o.per_vehicle,
        segment_steps=K,
        spacing_weight=o.spacing_weight,
    )


def calibrated_scenario(sc: Scenario, res: CalibrationResult) -> Scenario:
    """``sc`` with the fitted drivers: shared values in ``[human]``, per-vehicle ones as ``human_per_vehicle``
    columns (the unfitted vehicles, AVs and a road's leader, keep the scenario's values in them). The ring keeps
    its length (ring_length, not the v_eq the new drivers would give another length for) and a road its. Fitted
    per vehicle, v0 holds each driver's desired speed: the calibrated scenario then draws no speed factors."""
    spread = dict(sc.human_variation)
    per = dict(sc.human_per_vehicle)
    human = sc.human
    for f in res.fit:
        spread.pop(f, None)
        j = HUMAN_FIELDS.index(f)
        if res.per_vehicle:
            per[f] = tuple(float(x) for x in res.humans[:, j])
        else:
            per.pop(f, None)
            human = dataclasses.replace(human, **{f: float(res.params[res.fit.index(f)])})
    order = {f: j for j, f in enumerate(HUMAN_FIELDS)}
    fields: dict = dict(
        name=f"{sc.name}-calibrated",
        human=human,
        human_variation=tuple(sorted(spread.items())),
        human_per_vehicle=tuple(sorted(per.items(), key=lambda kc: order[kc[0]])),
    )
    if res.per_vehicle and "v0" in res.fit and sc.sumo.speed_dev > 0:
        # each driver's fitted v0 is its desired speed, its speed factor in it: the calibrated drivers draw none
        # (Scenario.speed_factors would apply a factor twice)
        fields["sumo"] = dataclasses.replace(sc.sumo, speed_dev=0.0)
    return sc.replace(**fields, **sc.geo.pinned_length(sc))


def _per_vehicle_rows(observed: Observed, res: CalibrationResult) -> list[dict]:
    ids = observed.vehicle_id or tuple(str(i) for i in range(observed.n))
    return [
        {
            "vehicle": int(i),
            "id": ids[i],
            **{f: float(res.humans[i, HUMAN_FIELDS.index(f)]) for f in FIT_NAMES},
            "rmse_speed_mps": float(res.rmse_speed_mps[i]),
            "rmse_gap_m": float(res.rmse_gap_m[i]),
            "rmse_speed_before_mps": float(res.rmse_speed_before_mps[i]),
            "rmse_gap_before_m": float(res.rmse_gap_before_m[i]),
        }
        for i in res.vehicles
    ]


def calibration_record(
    sc: Scenario, observed: Observed, problem: CalibrationProblem, res: CalibrationResult, o: CalibrationOptions
) -> dict:
    units = dict(zip(FIT_NAMES, FIT_UNITS, strict=True))
    return {
        "scenario": sc.name,
        "mode": res.mode,
        "fit": list(res.fit),
        "per_vehicle": res.per_vehicle,
        "segment_s": None if o.segment_s is None else float(o.segment_s),
        "segment_steps": int(problem.K),
        "spacing_weight_per_s2": problem.w,
        "method": o.method,
        "budget": o.budget,
        "seed": o.seed,
        "param_names": list(res.param_names),
        "params": [float(x) for x in res.params],
        "param_units": [units[n.split("@")[0]] for n in res.param_names],
        "bounds": [[float(lo), float(hi)] for lo, hi in problem.spec.bounds],
        "x0": [float(x) for x in problem.spec.x0],
        "fitted_vehicles": [int(i) for i in res.vehicles],
        "replayed_vehicles": [int(i) for i in range(observed.n) if i not in set(res.vehicles.tolist())],
        "observed": {
            "n_vehicles": observed.n,
            "steps": observed.steps,
            "dt_s": observed.dt,
            "t_from_s": float(observed.t_s[0]) if observed.t_s.size else 0.0,
            "t_to_s": float(observed.t_s[-1]) if observed.t_s.size else observed.steps * observed.dt,
        },
        "loss_before": res.loss_before,
        "loss_after": res.loss_after,
        "rmse": {
            "speed_mps": {"before": res.overall_rmse_speed_before_mps, "after": res.overall_rmse_speed_mps},
            "gap_m": {"before": res.overall_rmse_gap_before_m, "after": res.overall_rmse_gap_m},
        },
        "vehicles": _per_vehicle_rows(observed, res),
        "fits": res.fits,
        "n_evals": res.n_evals,
        "n_gradients": res.n_gradients,
        "wall_s": res.wall_s,
        "success": res.success,
        "messages": list(res.messages),
        "calibrated_scenario": CALIBRATED_FILE,
    }


def run_calibration(
    sc: Scenario, trajectories, o: CalibrationOptions, out: Path | None = None, net=None, figures: bool = True
) -> CalibrationRun:
    """Read, fit, and (with ``out``) write results.json, calibrated.toml, scenario.toml and the figure."""
    check_options(sc, o)
    observed = read_observed(trajectories, sc, net, o.av_index, o.t_from, o.t_to)
    problem = problem_for(sc, observed, o)
    options = {"budget": o.budget, "seed": o.seed} if o.method == "global" else {}
    # per-vehicle leader replay fits each vehicle on its own (optimizer.calibration.calibrate): one total
    fits = problem.vehicles.size if problem.mode == "leader-replay" and problem.per_vehicle else 1
    with optimisation(_log, f"  [calibrate {sc.name}]", o.method, o.budget, FIT_MAXITER, max(1, fits)) as progress:
        res = calibrate(problem, o.method, **options, progress=progress)
    calibrated = calibrated_scenario(sc, res)
    record = calibration_record(sc, observed, problem, res, o)
    record["trajectories"] = str(trajectories)
    if out is not None:
        out = Path(out)
        atomic_write_text(out / "scenario.toml", sc.to_toml())
        atomic_write_text(out / CALIBRATED_FILE, calibrated.to_toml())
        if figures:
            from . import plots

            X0, V0 = problem.simulate(problem.spec.x0)
            X1, V1 = problem.simulate(res.params)
            plots.calibration(out / FIGURE_FILE, observed, (V0, X0), (V1, X1), res, sc.name)
        write_results(out, record)
    return CalibrationRun(sc, calibrated, observed, problem, res, record)
