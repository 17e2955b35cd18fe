"""The Python API: a few functions over the same jobs the command line runs (``import ringsumo``).

    sc = ringsumo.load_scenario("paper", horizon_steps=300)    # a built-in or a TOML file, field overrides
    r = ringsumo.simulate(sc, "fs")                             # .mean_speed .objective .min_gap .collisions .x .v
    g = ringsumo.gradient(sc, "fs")                             # .loss .grad .param_names
    o = ringsumo.optimize(sc, "idm", maxiter=5)                 # scipy.optimize.OptimizeResult
    v = ringsumo.validate(sc, "fs")                             # .safe .agree .max_position_diff_m ...
    v = ringsumo.validate(sc, "fs", seeds=5)                    # ... and .replication: SUMO over seeds, paired

Part of the CLI layer (it joins the simulator, the optimiser and SUMO); everything heavy is imported when a
function runs, so ``import ringsumo`` stays light.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .ensemble import nest
from .scenario import Scenario
from .scenario import load_scenario as _load


def load_scenario(spec: str | Path | Scenario, **overrides) -> Scenario:
    """A built-in by name, a TOML file, or a Scenario, with fields overridden: ``horizon_steps=300``,
    ``human={"a": 0.8}`` or, dotted as on the command line, ``**{"human.a": 0.8}``."""
    if isinstance(spec, Scenario):
        from .scenario import scenario_from_dict

        return scenario_from_dict(nest(overrides, "scenario"), spec) if overrides else spec
    return _load(spec, nest(overrides, "scenario") if overrides else None)


class SimulationResult:
    """A horizon in the internal simulator: metrics, the loss, and the recorded states (steps+1, n)."""

    def __init__(self, run, metrics: dict, objective: float):
        self.run = run
        self.metrics = metrics
        self.mean_speed: float = metrics["mean_speed"]
        self.min_gap: float = metrics["min_gap"]
        self.collisions: int = metrics["collisions"]["count"]
        self.objective = objective
        self.x, self.v, self.gaps, self.av_idx = run.ring_x, run.v, run.gaps, run.av_idx
        self.params = run.params

    def __repr__(self) -> str:
        return (
            f"SimulationResult(mean_speed={self.mean_speed:.6g}, objective={self.objective:.9g}, "
            f"min_gap={self.min_gap:.4g}, collisions={self.collisions})"
        )


def simulate(sc: Scenario, controller: str = "none", params=None) -> SimulationResult:
    """Warm-up, AV placement and horizon under ``controller`` (``params``: its defaults when None)."""
    from ringsumo.optimizer.loss import objective

    from .metrics import summarize
    from .ring import resolve_params, run

    r = run(sc, controller, resolve_params(sc, controller, params))
    return SimulationResult(
        r, summarize(r.v, r.gaps, sc.flow_length, sc.n_vehicles), float(objective(r.v, r.gaps, r.system))
    )


class GradientResult:
    def __init__(self, loss: float, grad: np.ndarray, param_names: tuple[str, ...], finite: bool):
        self.loss, self.grad, self.param_names, self.finite = loss, grad, param_names, finite

    def __repr__(self) -> str:
        return f"GradientResult(loss={self.loss:.9g}, grad={np.array2string(self.grad, precision=4)})"


def gradient(sc: Scenario, controller: str, params=None) -> GradientResult:
    """The loss of the horizon and its exact (adjoint) gradient with respect to the controller parameters."""
    from ringsumo.optimizer.adjoint import loss_and_grad

    from .ring import horizon_problem, resolve_params

    problem = horizon_problem(sc, controller)
    r = loss_and_grad(problem, resolve_params(sc, controller, params))
    return GradientResult(float(r.loss), np.asarray(r.grad), problem.spec.param_names, r.grad_finite)


def optimize(
    sc: Scenario,
    controller: str,
    method: str = "global",
    x0=None,
    bounds=None,
    maxiter: int = 200,
    budget: int | None = None,
    seed: int = 0,
):
    """Optimise the controller on the scenario (``method`` global, local or
    multistart: ``ringsumo.optimizer.METHODS``, as ``ringsumo optimize``).

    Returns a ``scipy.optimize.OptimizeResult``: ``x``, ``fun``, ``nfev`` (loss evaluations: rollouts and
    gradients), ``nit`` (generations or iterations), ``success``, ``message``, and ``mean_speed``,
    ``param_names``, ``method``, ``wall_s``."""
    from scipy.optimize import OptimizeResult

    from .jobs import OptimizeOptions, optimize_scenario

    opts = OptimizeOptions(method=method, budget=budget, seed=seed, maxiter=maxiter, x0=x0, bounds=bounds)
    o = optimize_scenario(sc, controller, opts)
    return OptimizeResult(
        x=np.asarray(o.params),
        fun=o.objective,
        nfev=o.n_evals,
        nit=o.n_iter,
        success=o.success,
        message=o.message,
        mean_speed=o.mean_speed,
        param_names=o.param_names,
        method=o.method,
        wall_s=o.wall_s,
    )


class ValidationResult:
    """Both simulators from the same state. ``safe``: no collision, teleport or lost vehicle in SUMO;
    ``agree``: the trajectories agree within tolerance (None where the flavour is not meant to match SUMO,
    forward Euler); ``record``: everything ``ringsumo validate`` writes to results.json."""

    def __init__(self, record: dict):
        self.record = record
        self.safe: bool = bool(record.get("safe", record["passed"]))
        self.failures: list[str] = record["failures"]
        self.agree: bool | None = record.get("agree")
        self.max_position_diff_m = record.get("max_position_diff_m")
        self.max_speed_diff_mps = record.get("max_speed_diff_mps")
        self.internal: dict | None = record.get("internal")
        self.sumo: dict | None = record.get("sumo")
        self.replication: Any = None  # with seeds: a ringsumo.sumo.replicate.Replication (.summaries, .runs)

    def __repr__(self) -> str:
        return (
            f"ValidationResult(safe={self.safe}, agree={self.agree}, "
            f"max_position_diff_m={self.max_position_diff_m}, max_speed_diff_mps={self.max_speed_diff_mps})"
        )


def validate(
    sc: Scenario, controller: str = "none", params=None, seeds=None, workers: int = 1, scheduler: str = ""
) -> ValidationResult:
    """Run the scenario in the internal simulator and in SUMO (libsumo, generated files in a temporary folder).

    ``seeds`` (a count N for 0 .. N-1, or a list; default the scenario's sumo.seeds): SUMO also once per seed,
    the controller and no control paired on each (``.replication``: its ``summaries[controller]`` holds the
    mean gain and its 95 % interval), on ``workers`` processes or a Dask ``scheduler``."""
    from .ring import resolve_params
    from .sumo import netgen
    from .sumo.validate import validate as _validate

    p = resolve_params(sc, controller, params)
    seeds = list(range(seeds)) if isinstance(seeds, int) else list(seeds or sc.sumo.seeds)
    with tempfile.TemporaryDirectory() as d:
        files = netgen.write_scenario_files(sc, d, "net")
        res = _validate(sc, controller, p, files["sumocfg"].parent)
        rep = None
        if seeds:
            from .sumo.replicate import replicate

            ctrl = {controller: p} if controller != "none" else {}
            rep = replicate(sc, ctrl, files["sumocfg"].parent, seeds, workers, scheduler)
            res["replications"] = rep.to_json()
    res.pop("_trajectories", None)
    out = ValidationResult(res)
    out.replication = rep
    return out
