"""The Python API: a few functions over the same jobs the command line runs (``import ringsumo``).

    sc = ringsumo.load_scenario("paper", horizon_steps=300)    # a built-in or a TOML file, field overrides
    r = ringsumo.simulate(sc, "fs")                             # .mean_speed .objective .min_gap .collisions .x .v
    g = ringsumo.gradient(sc, "fs", check="cs")                 # .loss .grad .param_names .check
    o = ringsumo.optimize(sc, "idm", maxiter=5)                 # .x .fun .nfev .nit (scipy's names) .mean_speed
    v = ringsumo.validate(sc, "fs")                             # .safe .agree .max_position_diff_m ...
    v = ringsumo.validate(sc, "fs", seeds=5)                    # ... and .replication: SUMO over seeds, paired
    s = ringsumo.stability(sc, "fs")                            # .stable .growth_rate_per_s .wave_number ...
    e = ringsumo.load_ensemble("examples/ensemble.toml")        # train / holdout members of a scenario file
    o = ringsumo.optimize(e, "fs")                              # ... the mean loss over its train members
    c = ringsumo.calibrate("fcd.xml", sc, net="net.xml")        # .scenario (fitted drivers) .params .record

Part of the CLI layer (it joins the simulator, the optimiser and SUMO); everything heavy is imported when a
function runs, so ``import ringsumo`` stays light.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from .ensemble import Ensemble, nest
from .scenario import Scenario
from .scenario import load_scenario as _load

if TYPE_CHECKING:  # loaded when a function runs: ``import ringsumo`` stays light
    import numpy as np

    from ringsumo.optimizer.adjoint import GradientResult
    from ringsumo.optimizer.optimize import OptimizeResult

    from .jobs import SimulationRecord
    from .linear_stability import StabilityResult
    from .sumo.validate import ValidationResult


def load_scenario(spec: str | Path | Scenario, **overrides) -> Scenario:
    """A built-in by name, a TOML file, or a Scenario, with fields overridden: ``horizon_steps=300``,
    ``human={"a": 0.8}`` or, dotted as on the command line, ``**{"human.a": 0.8}``."""
    if isinstance(spec, Scenario):
        from .scenario import scenario_from_dict

        return scenario_from_dict(nest(overrides, "scenario"), spec) if overrides else spec
    return _load(spec, nest(overrides, "scenario") if overrides else None)


def load_ensemble(path: str | Path, **overrides) -> Ensemble:
    """The ensemble of a scenario file with an ``[ensemble]`` table (its train and held-out members, each the
    file's scenario with some fields overridden; ``overrides`` apply to the file's scenario first, as in
    :func:`load_scenario`). A file without the table is refused (ConfigError): load it with ``load_scenario``."""
    from .ensemble import load_ensemble as _load_ensemble
    from .errors import ConfigError

    ens = _load_ensemble(path, nest(overrides, "scenario") if overrides else None)
    if ens is None:
        raise ConfigError("ensemble", f"{path} has no [ensemble] table; load it with load_scenario")
    return ens


def simulate(sc: Scenario, controller: str = "none", params=None) -> SimulationRecord:
    """Warm-up, AV placement and horizon under ``controller`` (``params``: its defaults when None)."""
    from .jobs import simulate as _simulate
    from .ring import resolve_params

    return _simulate(sc, controller, resolve_params(sc, controller, params))


def gradient(sc: Scenario, controller: str, params=None, check: str | None = None) -> GradientResult:
    """The loss of the horizon and its exact (adjoint) gradient with respect to the controller parameters;
    ``check`` "cs" (complex step) or "fd" (finite differences) adds an independent derivative (``.check``)."""
    from .jobs import gradient_job
    from .ring import resolve_params

    return gradient_job(sc, controller, resolve_params(sc, controller, params), check)


def optimize(
    sc: Scenario | Ensemble,
    controller: str,
    method: str = "global",
    x0=None,
    bounds=None,
    maxiter: int = 200,
    budget: int | None = None,
    seed: int = 0,
    progress: bool = False,
) -> OptimizeResult:
    """Optimise the controller on the scenario (``method`` global, local or
    multistart: ``ringsumo.optimizer.METHODS``, as ``ringsumo optimize``); on an ensemble
    (:func:`load_ensemble`), the mean loss over its train members, each after its own warm-up.

    Returns a ``ringsumo.optimizer.OptimizeResult``, with scipy's names: ``x``, ``fun``, ``nfev`` (loss
    evaluations: rollouts and gradients), ``nit`` (generations or iterations), ``success``, ``message``; and
    ``mean_speed``, ``param_names``, ``method``, ``wall_s``, ``history``, ``to_json()``.

    ``progress``: show the search's progress on stderr (a bar on a terminal, else lines); by default nothing
    is printed, the lines go to the ``ringsumo`` logger only (ringsumo.progress)."""
    from .jobs import OptimizeOptions, optimize_ensemble, optimize_scenario
    from .progress import shown

    opts = OptimizeOptions(method=method, budget=budget, seed=seed, maxiter=maxiter, x0=x0, bounds=bounds)
    with shown(progress):
        if isinstance(sc, Ensemble):
            return optimize_ensemble(sc, controller, opts)
        return optimize_scenario(sc, controller, opts)


def validate(
    sc: Scenario,
    controller: str = "none",
    params=None,
    seeds=None,
    workers: int = 1,
    scheduler: str = "",
    progress: bool = False,
) -> ValidationResult:
    """Run the scenario in the internal simulator and in SUMO (libsumo, generated files in a temporary folder).

    ``seeds`` (a count N for 0 .. N-1, or a list; default the scenario's sumo.seeds): SUMO also once per seed,
    the controller and no control paired on each (``.replication``: its ``summaries[controller]`` holds the
    mean gain and its 95 % interval), on ``workers`` processes or a Dask ``scheduler``. ``progress``: SUMO's
    steps and the seeds as they finish, on stderr (as :func:`optimize`)."""
    from .progress import shown

    with shown(progress):
        return _validate_run(sc, controller, params, seeds, workers, scheduler)


def _validate_run(sc: Scenario, controller: str, params, seeds, workers: int, scheduler: str) -> ValidationResult:
    from .ring import resolve_params
    from .sumo import netgen
    from .sumo.validate import validate as _validate

    p = resolve_params(sc, controller, params)
    seeds = list(range(seeds)) if isinstance(seeds, int) else list(seeds or sc.sumo.seeds)
    with tempfile.TemporaryDirectory() as d:
        files = netgen.write_scenario_files(sc, d, "net")
        res = _validate(sc, controller, p, files["sumocfg"].parent)
        if seeds and res.compared:
            from .sumo.replicate import replicate

            ctrl = {controller: p} if controller != "none" else {}
            res.replication = replicate(sc, ctrl, files["sumocfg"].parent, seeds, workers, scheduler)
    return res


def stability(sc: Scenario, controller: str = "none", params=None) -> StabilityResult:
    """The linear stability of the scenario's uniform flow under ``controller`` (its defaults unless
    ``params``), as ``ringsumo stability``: a ``ringsumo.linear_stability.StabilityResult`` (``.stable``,
    ``.growth_rate_per_s``, ``.wave_number``, ``.eigenvalues``, ``.continuous_eigenvalues``, ``.equilibrium``,
    on a road ``.transfer``; ``.to_json()`` the results.json record). Refuses (ConfigError) where the
    controller has no uniform-flow equilibrium."""
    from .linear_stability import analyse

    return analyse(sc, controller, params)


class CalibrateResult:
    """A calibration: ``scenario`` the scenario with the fitted drivers (what ``calibrated.toml`` holds),
    ``params`` / ``param_names`` at full precision, ``record`` everything ``ringsumo calibrate`` writes to
    results.json, ``result`` the ringsumo.optimizer.calibration.CalibrationResult."""

    def __init__(self, run):
        self.scenario: Scenario = run.calibrated
        self.result = run.result
        self.record: dict = run.record
        self.params: np.ndarray = run.result.params
        self.param_names: tuple[str, ...] = run.result.param_names
        self.loss_before: float = run.result.loss_before
        self.loss_after: float = run.result.loss_after

    def __repr__(self) -> str:
        r = self.record["rmse"]
        return (
            f"CalibrateResult(mode={self.record['mode']!r}, loss {self.loss_before:.6g} -> {self.loss_after:.6g}, "
            f"speed RMSE {r['speed_mps']['before']:.4g} -> {r['speed_mps']['after']:.4g} m/s)"
        )


def calibrate(
    trajectories,
    sc: Scenario,
    mode: str = "leader-replay",
    fit=("v0", "T", "s0", "a", "b"),
    per_vehicle: bool = False,
    segment_s: float | None = None,
    net=None,
    out=None,
    progress: bool = False,
    **options,
) -> CalibrateResult:
    """Fit the scenario's human IDM to observed ``trajectories`` (trajectories.npz, CSV or SUMO FCD XML with
    its ``net``), as ``ringsumo calibrate``; ``options``: the other fields of ringsumo.calibration
    .CalibrationOptions (spacing_weight, method, budget, seed, t_from, t_to, av_index). With ``out`` (a new
    or empty directory) the command's files are written there too. ``progress``: the fit's progress on
    stderr (as :func:`optimize`)."""
    from .calibration import CalibrationOptions, check_options, run_calibration
    from .io import OutputDir
    from .progress import shown

    o = CalibrationOptions(mode=mode, fit=tuple(fit), per_vehicle=per_vehicle, segment_s=segment_s, **options)
    check_options(sc, o)
    with shown(progress):
        if out is None:
            return CalibrateResult(run_calibration(sc, trajectories, o, None, net=net))
        with OutputDir(out) as d:
            return CalibrateResult(run_calibration(sc, trajectories, o, d.path, net=net))
