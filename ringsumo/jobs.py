"""One function per CLI job: run, measure, write the files. Part of the CLI layer (with cli/ and pipeline/),
the one place where the simulator, the optimiser and SUMO meet."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ringsumo.optimizer.adjoint import check_gradient, loss_and_grad
from ringsumo.optimizer.loss import objective

from . import provenance
from .io import atomic_write_text, write_json, write_results
from .metrics import run_energy, summarize
from .progress import optimisation
from .ring import horizon_problem, run, scenario_spec
from .scenario import Scenario

if TYPE_CHECKING:  # the SUMO coupling loads when a command validates
    from .sumo.validate import ValidationResult

_log = logging.getLogger(__name__)


def code_record() -> dict:
    """Which code wrote a run, for config.json: the installed version and the git commit (None off a checkout);
    results.json holds the whole record (ringsumo.provenance.collect)."""
    return {"ringsumo_version": provenance.collect()["ringsumo_version"], "ringsumo_commit": provenance.git_commit()}


def config_record(sc: Scenario, controller: str, params, **extra) -> dict:
    """Everything needed to re-run exactly: the resolved scenario, the controller and its parameters."""
    spec = scenario_spec(sc, controller)
    return {
        **code_record(),
        "scenario": sc.to_dict(),
        "controller": controller,
        "param_names": list(spec.param_names),
        "params": [float(v) for v in np.ravel(params)],
        **extra,
    }


def write_config(out: Path, sc: Scenario, controller: str, params, **extra):
    """config.json (everything, for the record) and scenario.toml (loadable: --scenario out/scenario.toml)."""
    write_json(out / "config.json", config_record(sc, controller, params, **extra))
    atomic_write_text(out / "scenario.toml", sc.to_toml())


def energy_of(sc: Scenario, r) -> dict:
    """The energy block of a horizon run, with its saving over the same horizon without control."""
    return run_energy(r, r if r.controller == "none" else run(sc, "none"))


def run_record(sc: Scenario, r, m: dict | None = None, energy: dict | None = None) -> dict:
    """The metrics, loss, AVs and warm-up of a horizon run (``m``: its metrics, when already summarised)."""
    if m is None:
        m = summarize(r.v, r.gaps, sc.flow_length, sc.n_vehicles) | sc.geo.extra_metrics(r.v, r.gaps)
    return {
        "metrics": m,
        "energy": energy if energy is not None else energy_of(sc, r),
        "objective": float(objective(r.v, r.gaps, r.system, r.moved)),
        "av_indices": [int(i) for i in r.av_idx],
        "warmup": {
            "min_gap": r.warmup.min_gap,
            "first_collision": None
            if r.warmup.first_collision is None
            else {"step": r.warmup.first_collision[0], "vehicle": r.warmup.first_collision[1]},
        },
    }


def figures_for_run(out: Path, sc: Scenario, r, label: str, stem: str = ""):
    """spacetime.png and timeseries.png of a horizon run: the figures SimulationRecord.plot() returns."""
    from . import plots

    for kind in plots.RUN_FIGURES:
        plots.save(plots.run_figure(sc, r, label, kind), out / f"{stem}{kind}.png")


def write_run_trajectories(out: Path, sc: Scenario, r) -> None:
    """trajectories.npz of a horizon run (its states from the end of the warm-up on)."""
    from .trajectories import write_npz

    write_npz(
        out / "trajectories.npz", r.ring_x, r.v, r.gaps, r.av_idx, sc.dt, sc.length, sc.warmup_steps, sc.warmup_steps
    )


@dataclass
class SimulationRecord:
    """A horizon in the internal simulator (``ringsumo simulate``, ``ringsumo.simulate``): its metrics
    (ringsumo.metrics.summarize), the loss, and the recorded states; ``to_json()`` is what results.json holds."""

    scenario: Scenario
    controller: str
    run: Any = field(repr=False)  # ringsumo.ring.Run: the recorded states (steps+1, n) and the warm-up's record
    metrics: dict
    objective: float

    @property
    def params(self) -> np.ndarray:
        return self.run.params

    @property
    def mean_speed(self) -> float:
        return self.metrics["mean_speed"]

    @property
    def min_gap(self) -> float:
        return self.metrics["min_gap"]

    @property
    def collisions(self) -> int:
        """Collision steps over the horizon (``metrics["collisions"]`` holds the first ones too)."""
        return self.metrics["collisions"]["count"]

    @property
    def x(self) -> np.ndarray:
        """Positions [m] in ring (road) coordinates."""
        return self.run.ring_x

    @property
    def v(self) -> np.ndarray:
        return self.run.v

    @property
    def gaps(self) -> np.ndarray:
        return self.run.gaps

    @property
    def av_idx(self) -> np.ndarray:
        return self.run.av_idx

    @functools.cached_property
    def energy(self) -> dict:
        """results.json's energy block (ringsumo.metrics.run_energy), with the saving over no control."""
        return energy_of(self.scenario, self.run)

    def plot(self, kind: str = "spacetime"):
        """The figure ``ringsumo simulate`` writes, as a matplotlib Figure: ``kind`` "spacetime" (the horizon's
        trajectories coloured by speed, the AVs black: spacetime.png) or "timeseries" (speeds and gaps over
        time, humans grey, AVs red, the mean black: timeseries.png)."""
        from .plots import run_figure

        return run_figure(self.scenario, self.run, self.controller, kind)

    def to_frame(self):
        """The recorded horizon as a tidy pandas DataFrame (the "pandas" extra), one row per state and vehicle:
        ``step`` (0 at the end of the warm-up), ``time_s`` (step * dt, the figures' time axis), ``vehicle``,
        ``av`` (True for an AV), ``position_m`` (ring or road coordinates, as ``x``), ``speed_mps``, ``gap_m``
        (to the leader, bumper to bumper)."""
        from .frames import pandas

        steps, n = self.v.shape
        step = np.repeat(np.arange(steps), n)
        vehicle = np.tile(np.arange(n), steps)
        return pandas().DataFrame(
            {
                "step": step,
                "time_s": step * self.scenario.dt,
                "vehicle": vehicle,
                "av": np.isin(vehicle, self.av_idx),
                "position_m": self.x.ravel(),
                "speed_mps": self.v.ravel(),
                "gap_m": self.gaps.ravel(),
            }
        )

    def to_json(self) -> dict:
        m = self.metrics
        return {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "params": [float(v) for v in self.params],
            **run_record(self.scenario, self.run, m, self.energy),
            "mean_speed": m["mean_speed"],
            "flow_veh_per_h": m["flow_veh_per_h"],
            "min_gap": m["min_gap"],
            "collisions": m["collisions"],
        }


def simulate(sc: Scenario, controller: str, params) -> SimulationRecord:
    r = run(sc, controller, params)
    m = summarize(r.v, r.gaps, sc.flow_length, sc.n_vehicles) | sc.geo.extra_metrics(r.v, r.gaps)
    return SimulationRecord(sc, controller, r, m, float(objective(r.v, r.gaps, r.system, r.moved)))


def simulate_job(
    sc: Scenario, controller: str, params, out: Path, figures: bool = True, trajectories: bool = False
) -> SimulationRecord:
    rec = simulate(sc, controller, params)
    write_config(out, sc, controller, rec.params)
    if figures:
        figures_for_run(out, sc, rec.run, controller)
    if trajectories:
        write_run_trajectories(out, sc, rec.run)
    write_results(out, rec.to_json())
    return rec


def gradient_job(sc: Scenario, controller: str, params, check: str | None = None, fd_step: float = 1e-5):
    """Loss and adjoint gradient (ringsumo.optimizer.adjoint.GradientResult); ``check`` "cs" adds complex-step
    derivatives (the very kernels, compiled for complex numbers: they agree with the adjoint to rounding),
    "fd" central finite differences."""
    problem = horizon_problem(sc, controller)
    if check:
        return check_gradient(problem, params, check, fd_step)
    return loss_and_grad(problem, params)


# optimize --method: the optimiser registry's names (ringsumo.optimizer.METHODS), one meaning each everywhere
METHODS = ("global", "local", "multistart")
DEFAULT_METHOD = "global"


class OptimizeOptions:
    """How to optimise: the method and its settings, as ``ringsumo optimize`` takes them (--method, --budget,
    --seed, --maxiter, --x0, --bounds, --restarts). One object through the jobs, the pipeline and the API.

    ``keep_best_on_interrupt``: Ctrl-C / SIGTERM end the optimisation with the best point so far, marked
    interrupted (what the CLI asks for), instead of raising (what a library caller expects)."""

    def __init__(
        self,
        method: str = DEFAULT_METHOD,
        budget: int | None = None,
        seed: int = 0,
        maxiter: int = 200,
        x0=None,
        bounds=None,
        restarts: int = 0,
        keep_best_on_interrupt: bool = False,
        starts: int = 2,
    ):
        self.method, self.budget, self.seed, self.maxiter = method, budget, seed, maxiter
        self.x0, self.bounds, self.restarts, self.starts = x0, bounds, restarts, starts
        self.keep_best_on_interrupt = keep_best_on_interrupt

    def record(self, spec) -> dict:
        """For config.json: everything that re-runs the optimisation (the start and box resolved)."""
        return {
            "method": self.method,
            "budget": self.budget,
            "seed": self.seed,
            "maxiter": self.maxiter,
            "restarts": self.restarts,
            "starts": self.starts,
            "x0": [float(v) for v in np.ravel(self.x0 if self.x0 is not None else spec.x0)],
            "bounds": [list(b) for b in (self.bounds or spec.bounds)],
        }


def optimize_problem(problem, tag: str, opts: OptimizeOptions):
    """Optimise a horizon problem (or a Members of them) as ``opts`` says; progress under ``tag``
    (ringsumo.progress.optimisation, through the ``ringsumo.jobs`` logger)."""
    from ringsumo.optimizer import minimize, options_of  # scipy, pycma: imported by the commands that optimise
    from ringsumo.optimizer.global_search import DEFAULT_BUDGET

    budget = opts.budget or DEFAULT_BUDGET
    with optimisation(_log, tag, opts.method, budget, opts.maxiter * (opts.restarts + 1)) as progress:
        options = {
            "x0": opts.x0,
            "bounds": opts.bounds,
            "maxiter": opts.maxiter,
            "seed": opts.seed,
            "budget": budget,
            "restarts": opts.restarts,
            "starts": opts.starts,
            "keep_best_on_interrupt": opts.keep_best_on_interrupt,
            "progress": progress,
        }
        takes = options_of(opts.method)
        return minimize(problem, opts.method, **{k: v for k, v in options.items() if k in takes})


def optimize_scenario(sc: Scenario, controller: str, opts: OptimizeOptions | None = None, **options):
    """Optimise the controller's parameters on the scenario's horizon (``opts``, or its fields as keywords)."""
    opts = opts or OptimizeOptions(**options)
    return optimize_problem(horizon_problem(sc, controller), f"  [{sc.name} {controller}]", opts)


def _optimisation_record(o) -> dict:
    return {
        "optimization": o.to_json(),
        "params": [float(v) for v in o.params],
        "objective": o.objective,
        "mean_speed": o.mean_speed,
        "n_evals": o.n_evals,
        "wall_s": o.wall_s,
        "message": o.message,
        "method": o.method,
        "interrupted": o.interrupted,  # stopped by SIGINT/SIGTERM: params are the best found so far
        "interrupted_by": o.interrupted_by,
    }


def member_record(m, controller: str, params) -> dict:
    """One ensemble member under the optimised parameters, against no control, in the internal simulator."""
    r = run(m.scenario, controller, params)
    base = run(m.scenario, "none")
    ms = summarize(r.v, r.gaps, m.scenario.flow_length, m.scenario.n_vehicles)
    return {
        "split": m.split,
        "index": m.index,
        "overrides": m.overrides,
        "mean_speed": ms["mean_speed"],
        "baseline_mean_speed": float(base.v.mean()),
        "gain": ms["mean_speed"] - float(base.v.mean()),
        "min_gap": ms["min_gap"],
        "collisions": ms["collisions"]["count"],
        "objective": float(objective(r.v, r.gaps, r.system, r.moved)),
    }


def optimize_ensemble(ens, controller: str, opts: OptimizeOptions | None = None, **options):
    """Minimise the ensemble's train members' losses joined by its aggregate (mean, worst, CVaR; each member's
    horizon after its own warm-up), with ``ens.regret`` each less the member's loss without control, and with
    ``ens.shortfall_weight`` w also w times the mean of those regrets above 0."""
    from .optimizer.loss import loss
    from .ring import Members

    train = ens.split("train")
    baselines = [float(loss(horizon_problem(m.scenario, "none"), None).loss) for m in train] if ens.regret else None
    problems = [horizon_problem(m.scenario, controller) for m in train]
    problem = Members(problems, ens.aggregate, ens.level, baselines, ens.shortfall_weight)
    how = "mean" if ens.aggregate == "mean" else "worst" if ens.aggregate == "worst" else f"CVaR {ens.level:g}"
    of = "members' regrets" if ens.regret else "members"
    of += f" + {ens.shortfall_weight:g} x their mean shortfall" if ens.shortfall_weight else ""
    tag = f"  [{ens.base.name}: {how} of {len(problem.problems)} {of}, {controller}]"
    return optimize_problem(problem, tag, opts or OptimizeOptions(**options))


def optimize_ensemble_job(ens, controller: str, out: Path, opts: OptimizeOptions, figures: bool = True) -> dict:
    o = optimize_ensemble(ens, controller, opts)
    members = [member_record(m, controller, o.params) for m in ens.members]
    first = ens.split("train")[0].scenario
    res = {
        "scenario": ens.base.name,
        "controller": controller,
        "in": "internal",
        **_optimisation_record(o),
        "ensemble": ens.to_dict(),
        "members": members,
        "worst_holdout_gain": min((m["gain"] for m in members if m["split"] == "holdout"), default=None),
        "min_gap": min(m["min_gap"] for m in members),
        "collisions": sum(m["collisions"] for m in members),
    }
    write_config(
        out, ens.base, controller, o.params, **opts.record(scenario_spec(first, controller)), ensemble=ens.to_dict()
    )
    if figures:
        figures_for_run(
            out, first, run(first, controller, o.params), f"{controller} optimised on the ensemble (first train member)"
        )
    write_results(out, res)
    return res


def optimize_job(
    sc: Scenario,
    controller: str,
    out: Path,
    opts: OptimizeOptions,
    figures: bool = True,
    trajectories: bool = False,
) -> dict:
    o = optimize_scenario(sc, controller, opts)
    r = run(sc, controller, o.params)
    res = {
        "scenario": sc.name,
        "controller": controller,
        "in": "internal",
        **_optimisation_record(o),
        **run_record(sc, r),
    }
    write_config(out, sc, controller, o.params, **opts.record(scenario_spec(sc, controller)))
    if figures:
        figures_for_run(out, sc, r, f"{controller} optimised")
    if trajectories:
        write_run_trajectories(out, sc, r)
    write_results(out, res)
    return res


def optimize_in_sumo(
    sc: Scenario,
    controller: str,
    opts: OptimizeOptions,
    seeds,
    files_dir: Path,
    workers: int = 1,
    scheduler: str = "",
    popsize: int | None = None,
) -> dict:
    """``optimize --in sumo``: CMA-ES (optimizer.global_search.cma_search) whose every candidate is scored by
    SUMO runs at its parameters (ringsumo.sumo.inloop: the loss on SUMO's recorded horizon, collisions
    penalised), one a seed, every candidate on the same seeds from the same saved warm-ups; the runs of a
    generation on ``workers`` processes or a Dask ``scheduler``, which start once for the whole search.
    ``opts.budget``: candidates. Returns the search's record (results.json's fields, without the internal run)."""
    import time

    from ringsumo.optimizer.global_search import cma_search, default_popsize
    from ringsumo.optimizer.optimize import check_start

    from .parallel import pool
    from .progress import Task
    from .sumo import inloop

    spec = scenario_spec(sc, controller)
    p0, box = check_start(spec, opts.x0, opts.bounds)
    budget = int(opts.budget or 1)
    size = min(popsize or default_popsize(spec.n_params), budget)
    run_seeds, deterministic = inloop.seeds_to_run(sc, seeds)
    tag = f"  [{sc.name} {controller} in SUMO: {sc.sumo.label()}]"
    t0 = time.perf_counter()
    with inloop.state_folder() as tmp, pool(workers, scheduler, field="scheduler") as pmap:
        warm = _sumo_warm_ups(pmap, [inloop.WarmTask(sc, k, str(files_dir), tmp) for k in run_seeds], tag)
        warmup_s = time.perf_counter() - t0
        runs_total = (budget // size) * size * len(run_seeds)
        with Task(_log, tag, runs_total, "SUMO runs") as task:
            scores = SumoScores(sc, controller, warm, run_seeds, str(files_dir), pmap, size, task, tag, budget)
            o = cma_search(
                scores,
                p0,
                box,
                controller,
                spec.param_names,
                budget,
                size,
                seed=opts.seed,
                progress=scores.progress,
                keep_best_on_interrupt=opts.keep_best_on_interrupt,
            )
    summary, per_seed = scores.best_runs(o.params, deterministic)
    return {
        "o": o,
        "in": "sumo",
        "budget": budget,
        "popsize": size,
        "seeds": [int(k) for k in seeds],
        "seeds_run": run_seeds,
        "deterministic": deterministic,
        "sumo_setting": sc.sumo.label(),
        "sumo": {
            "summary": summary,
            "per_seed": per_seed,
            "baseline": [{"objective": warm[k].baseline_objective, **warm[k].baseline.to_json()} for k in run_seeds],
        },
        "evaluations": scores.evaluations,
        "warmup_s": warmup_s,
    }


def _sumo_warm_ups(pmap, tasks: list, tag: str) -> dict:
    """Each seed's warm-up run in SUMO and its state saved (ringsumo.sumo.inloop.warm_up), by seed."""
    from .progress import Task
    from .sumo import inloop

    warm: dict[int, inloop.WarmState] = {}
    with Task(_log, f"{tag} warm-ups", len(tasks), "seeds") as task:
        for i, w in enumerate(pmap(inloop.warm_up, tasks), 1):
            warm[w.seed] = w
            task.update(i, f"{tag} warm-up of seed {w.seed} saved; no control {w.baseline.mean_speed:.4f} m/s")
    return warm


class SumoScores:
    """The objective of :func:`optimize_in_sumo`'s search: a generation's candidates (rows of P) each run in SUMO
    from every seed's saved warm-up (``pmap``'s processes), scored by the mean of the seeds' losses; the mean
    speed only where every seed's run finished. Keeps every evaluation (results.json's ``evaluations``) and the
    best candidate's runs."""

    def __init__(
        self, sc: Scenario, controller: str, warm: dict, seeds, files_dir: str, pmap, size: int, task, tag, budget
    ):
        """``size``: candidates a generation; ``task`` (ringsumo.progress.Task) shows the runs done and, after each
        generation, the best so far (``tag`` names the search, ``budget`` its candidates)."""
        self.sc, self.controller, self.warm, self.seeds = sc, controller, warm, list(seeds)
        self.files_dir, self.pmap, self.size = files_dir, pmap, size
        self.task, self.tag, self.budget = task, tag, budget
        self.evaluations: list[dict] = []
        self.best: dict = {}
        self.done = 0  # SUMO runs finished
        self.base_speed = float(np.mean([float(warm[k].baseline.mean_speed or np.nan) for k in self.seeds]))

    def __call__(self, P) -> tuple[np.ndarray, np.ndarray]:
        from .sumo import inloop

        generation = len(self.evaluations) // self.size + 1
        jobs_ = [
            inloop.EvalTask(self.sc, self.controller, tuple(float(x) for x in p), self.warm[k], self.files_dir, j)
            for j, p in enumerate(P)
            for k in self.seeds
        ]
        per: list[dict[int, inloop.Evaluation]] = [{} for _ in P]
        for e in self.pmap(inloop.evaluate, jobs_):
            per[e.key][e.seed] = e
            self.done += 1
            self.task.update(self.done)
        F, M = np.empty(len(P)), np.empty(len(P))
        for j, p in enumerate(P):
            runs = [per[j][k] for k in self.seeds]
            F[j] = float(np.mean([r.objective for r in runs]))
            ok = [float(r.result.mean_speed or np.nan) for r in runs if r.result.ok]
            M[j] = float(np.mean(ok)) if len(ok) == len(runs) else np.nan
            self.evaluations.append(
                {
                    "generation": generation,
                    "params": [float(x) for x in p],
                    "objective": F[j],
                    "mean_speed": None if np.isnan(M[j]) else M[j],
                    "seeds": list(self.seeds),
                    "per_seed_objective": [r.objective for r in runs],
                }
            )
            if np.isfinite(F[j]) and (not self.best or F[j] < self.best["objective"]):
                self.best.update(objective=F[j], params=np.asarray(p, dtype=float), runs=runs)
        return F, M

    def progress(self, gen: int, f: float, m: float, n: int) -> None:
        """cma_search's report after each generation: the best so far, its gain over no control."""
        gain = f"  gain {m - self.base_speed:+.3f} m/s" if np.isfinite(m) else ""
        self.task.update(
            self.done,
            f"{self.tag} generation {gen:3d}  candidates {n:4d}/{self.budget}  best objective {f:.6e}  mean speed "
            f"{m:.4f} m/s{gain}",
            f"best {f:.6g}, {m:.3f} m/s",
        )

    def best_runs(self, params, deterministic: bool) -> tuple[dict | None, list[dict]]:
        """SUMO's summary of the best candidate against no control on the same seeds, and its run of each seed;
        (None, []) unless ``params`` (the search's result) is that candidate."""
        from .sumo.replicate import summarize as summarize_seeds

        if not (self.best and np.array_equal(self.best["params"], params)):
            return None, []
        results = [r.result for r in self.best["runs"]] + [self.warm[k].baseline for k in self.seeds]
        summary = summarize_seeds(results, self.controller, deterministic).to_json()
        return summary, [r.to_json() for r in self.best["runs"]]


def optimize_in_sumo_job(
    sc: Scenario,
    controller: str,
    out: Path,
    opts: OptimizeOptions,
    seeds,
    workers: int = 1,
    scheduler: str = "",
    popsize: int | None = None,
) -> dict:
    """``optimize --in sumo``: SUMO's files into out/sumo (one .sumocfg a seed beside them), the search
    (:func:`optimize_in_sumo`), then results.json in the shape of a normal optimize's (params, objective,
    n_evals, wall_s, optimization, ...; the internal simulator's run at the parameters beside it) with ``in``,
    the seeds, the budget and SUMO's figures of the best candidate against no control on the same seeds."""
    from .sumo import netgen
    from .sumo.replicate import write_seed_configs

    sumo_dir = netgen.write_scenario_files(sc, out, "sumo")["sumocfg"].parent
    write_seed_configs(sc, sumo_dir, seeds)
    rec = optimize_in_sumo(sc, controller, opts, seeds, sumo_dir, workers, scheduler, popsize)
    o = rec.pop("o")
    r = run(sc, controller, o.params)
    internal = {k: v for k, v in run_record(sc, r).items() if k != "objective"}  # the objective is SUMO's
    res = {"scenario": sc.name, "controller": controller, "in": rec.pop("in"), **_optimisation_record(o), **internal}
    res |= rec
    write_config(
        out,
        sc,
        controller,
        o.params,
        **{**opts.record(scenario_spec(sc, controller)), "budget": rec["budget"]},
        **{"in": "sumo", "seeds": rec["seeds"], "popsize": rec["popsize"]},
    )
    write_results(out, res)
    return res


def validate_scenario(
    sc: Scenario,
    controller: str,
    params,
    out: Path,
    figures: bool = True,
    stem: str = "",
    sumo_dir: Path | None = None,
    trajectories: bool = False,
    fcd_period: float | None = None,
) -> ValidationResult:
    """Generate the SUMO files for ``sc`` (into out/sumo unless given), run both simulators, draw the pair.
    ``trajectories``: trajectories.npz (internal) and trajectories_sumo.npz; ``fcd_period`` [s]: fcd_sumo.xml
    (SUMO's own --fcd-output) and fcd_internal.xml (the internal run in the same format)."""
    from .sumo import fcd, netgen
    from .sumo.validate import validate

    if sumo_dir is None:
        sumo_dir = netgen.write_scenario_files(sc, out, "sumo")["sumocfg"].parent
    options = []
    if fcd_period is not None:
        fcd.period_steps(sc, fcd_period)  # checked before SUMO starts
        options = fcd.sumo_options((out / f"{stem}fcd_sumo.xml").resolve(), fcd_period)
    res = validate(sc, controller, params, sumo_dir, sumo_options=options)
    traj = res.trajectories
    if traj is None:  # SUMO failed before it produced trajectories
        return res
    assert res.internal is not None and res.sumo is not None
    (Xi, Vi, Gi), (Xs, Vs, Gs) = traj.internal, traj.sumo
    if figures:
        from . import plots

        plots.save(plots.validation_figure(res), out / f"{stem}spacetime_internal_vs_sumo.png")
    if trajectories:
        from .trajectories import write_npz

        for name, (X, V, G), av in (
            (f"{stem}trajectories.npz", (Xi, Vi, Gi), traj.av_idx),
            (f"{stem}trajectories_sumo.npz", (Xs, Vs, Gs), traj.sumo_av_idx),
        ):
            write_npz(out / name, X, V, G, av, sc.dt, sc.length, 0, sc.warmup_steps)
    if fcd_period is not None:
        net = sumo_dir / f"{netgen.NET_NAME}.net.xml"
        fcd_av = traj.av_idx if controller != "none" else ()
        fcd.write_internal(out / f"{stem}fcd_internal.xml", sc, net, Xi, Vi, fcd_av, fcd_period)
    return res


def validate_ensemble_job(ens, controller: str, params, out: Path, figures: bool = False) -> dict:
    """Every member in both simulators, under the controller and without control; the gains SUMO gives."""
    members, failures = [], []
    for m in ens.members:
        d = out / f"{m.split}{m.index}"
        d.mkdir(parents=True, exist_ok=True)
        res = validate_scenario(m.scenario, controller, params, d, figures)
        base = validate_scenario(m.scenario, "none", np.zeros(0), d, figures=False, stem="none_", sumo_dir=d / "sumo")
        rec: dict = {
            "split": m.split,
            "index": m.index,
            "overrides": m.overrides,
            "failures": res.failures,
            "agree": res.agree,
            "safe": res.safe,
        }
        if res.compared and base.compared:
            assert res.internal and res.sumo and base.internal and base.sumo
            rec.update(
                internal_mean_speed=res.internal["mean_speed"],
                sumo_mean_speed=res.sumo["mean_speed"],
                sumo_baseline_mean_speed=base.sumo["mean_speed"],
                sumo_gain=res.sumo["mean_speed"] - base.sumo["mean_speed"],
                internal_gain=res.internal["mean_speed"] - base.internal["mean_speed"],
                max_position_diff_m=res.max_position_diff_m,
                collisions=res.collisions,
                teleports=res.teleports,
            )
        failures += [f"{m.split}{m.index} ({m.label}): {f}" for f in res.failures]
        members.append(rec)
    holdout = [r["sumo_gain"] for r in members if r["split"] == "holdout" and "sumo_gain" in r]
    rows = [
        "| split | member | SUMO [m/s] | SUMO no control [m/s] | gain SUMO | gain internal | max dx [m] | collisions |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, r in zip(ens.members, members, strict=True):
        if "sumo_gain" in r:
            rows.append(
                f"| {m.split} | {m.label} | {r['sumo_mean_speed']:.4f} | {r['sumo_baseline_mean_speed']:.4f} | "
                f"{r['sumo_gain']:+.3f} | {r['internal_gain']:+.3f} | {r['max_position_diff_m']:.3g} | "
                f"{r['collisions']} |"
            )
    record = {
        "scenario": ens.base.name,
        "controller": controller,
        "params": [float(v) for v in np.ravel(params)],
        "ensemble": ens.to_dict(),
        "members": members,
        "worst_holdout_sumo_gain": min(holdout, default=None),
        "failures": failures,
        "safe": not failures,
        "table_md": "\n".join(rows),
    }
    write_config(out, ens.base, controller, params, ensemble=ens.to_dict())
    (out / "table.md").write_text(record["table_md"] + "\n")
    write_results(out, record)
    return record


def validate_job(
    sc: Scenario,
    controller: str,
    params,
    out: Path,
    figures: bool = True,
    trajectories: bool = False,
    fcd_period: float | None = None,
    seeds=None,
    workers: int = 1,
    scheduler: str = "",
) -> ValidationResult:
    """validate: both simulators on the scenario; with ``seeds`` (or the scenario's sumo.seeds) also SUMO once
    per seed, the controller and no control paired on each (ringsumo.sumo.replicate)."""
    res = validate_scenario(sc, controller, params, out, figures, trajectories=trajectories, fcd_period=fcd_period)
    seeds = list(seeds) if seeds else list(sc.sumo.seeds)
    if seeds and res.compared:
        from .sumo import replicate as rp

        sumo_dir = out / "sumo"
        rp.write_seed_configs(sc, sumo_dir, seeds)
        ctrl = {controller: params} if controller != "none" else {}
        res.replication = rp.replicate(sc, ctrl, sumo_dir, seeds, workers, scheduler)
        if figures and ctrl:
            from . import plots

            plots.gain_intervals(
                out / "gain_by_seed.png", rp.figure_cells(res.replication), f"{controller} on {sc.name}"
            )
    write_config(out, sc, controller, params)
    (out / "table.md").write_text(res.table_md() + "\n")
    write_results(out, res.to_json())
    return res
