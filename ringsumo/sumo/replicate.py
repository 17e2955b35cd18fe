"""Replications in SUMO: a scenario run once per random seed, every controller and no control from the same
warm-up (paired), and what SUMO says about them with intervals.

For each seed, SUMO's warm-up (humans only, under the scenario's ``[sumo]`` settings) runs once; its state is
saved at full precision with the random number generators (``--save-state.precision 17``,
``--save-state.rng``) and loaded by a fresh SUMO session (``--load-state``) for each controller's horizon, so
no control and every controller
start from the very same state and draw from the same random streams (tests/test_replicate.py: a run from the
loaded state equals one straight through, to the bit, on the twin). The AVs are placed on SUMO's own state at
the end of that warm-up by the scenario's rule: SUMO's drivers need not form the internal simulator's jam.

A setting in which SUMO draws no random number (``SumoSettings.stochastic`` false: the twin, IDM with a
reaction time, several lanes of identical drivers, ...) gives the same run for every seed; it is run once and
reported as deterministic (an interval of zero width stands for every seed, said so in the table).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SimulationError
from ..metrics import safety
from ..parallel import map_unordered
from ..progress import Task
from ..ring import RingSystem, place_avs, resolve_params
from ..scenario import Scenario
from . import netgen
from .runner import Recorder, SumoRing

_log = logging.getLogger(__name__)

CONFIDENCE = 0.95  # of the intervals of the paired gain (Student's t over the seeds)
STATE_PRECISION = 17  # digits of SUMO's saved state: a double to the bit


@dataclass
class SeedResult:
    """One controller (or no control) over the horizon of one seed in SUMO."""

    controller: str
    seed: int
    mean_speed: float | None = None  # [m/s] over all vehicles and horizon states
    speed_std: float | None = None  # [m/s] over all vehicles and horizon states
    min_gap: float | None = None  # [m] least bumper gap on the own lane
    min_ttc_s: float | None = None  # [s] least time-to-collision (None: nobody closed in)
    collisions: int = 0  # SUMO's count, or the overlaps in its positions if more
    teleports: int = 0
    hard_brakings: int = 0  # braking events beyond metrics.HARD_BRAKE_MPS2
    lane_changes: int = 0  # over the horizon, all vehicles
    av_indices: list[int] = field(default_factory=list)
    safety_binds: float | None = None  # share of the AVs' steps the safety layer capped (a "+safety" name)
    error: str | None = None  # why the run did not finish (the other seeds go on)
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SeedTask:
    """What a worker needs for one seed: the scenario, the controllers and their parameters, the SUMO files."""

    scenario: Scenario
    seed: int
    controllers: tuple[tuple[str, tuple[float, ...]], ...]  # (name, params); "none" is always run first
    files_dir: str
    sumo_options: tuple[str, ...] = ()  # more SUMO command-line options for every session of the seed


def run_seed(task: SeedTask) -> list[SeedResult]:
    """SUMO's warm-up for this seed once, saved; then no control and every controller from the saved state."""
    sc = task.scenario.replace(sumo=dataclasses.replace(task.scenario.sumo, seed=task.seed))
    out: list[SeedResult] = []
    names = ["none"] + [c for c, _ in task.controllers if c != "none"]
    params = dict(task.controllers)
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            state = Path(tmp) / "warmup.xml"
            files = Path(task.files_dir)
            av_idx = place_avs(sc, save_warmup(sc, files, state, task.sumo_options))
            for name in names:
                t1 = time.perf_counter()
                try:
                    out.append(_run_from_state(sc, task, name, params, state, av_idx))
                except SimulationError as e:  # this controller's run only: the others start from the state too
                    out.append(SeedResult(name, task.seed, error=str(e), wall_s=time.perf_counter() - t1))
    except SimulationError as e:
        done = {r.controller for r in out}
        out += [SeedResult(c, task.seed, error=str(e), wall_s=time.perf_counter() - t0) for c in names if c not in done]
    return out


def save_warmup(sc: Scenario, files: Path, state: Path, sumo_options=()) -> np.ndarray:
    """SUMO's warm-up of ``sc`` (its seed) from the inserted state, saved to ``state`` at full precision with the
    random number generators; returns the speeds at its end (where the AVs are placed)."""
    w = sc.warmup_steps
    with SumoRing(sc, files, options=[*state_options(), *sumo_options]) as ring:
        rec = Recorder(ring, w + sc.horizon_steps)
        warm_up(ring, rec, w)
        ring.save_state(state)
    return rec.V[w]


def horizon_from_state(sc: Scenario, files: Path, name: str, params, state: Path, av_idx, sumo_options=()):
    """One controller's (``name``: a controller, "C+safety", or "none") horizon from a saved warm-up (or the
    warm-up driven again where the saved state cannot hold it: shares_warmup), in a SUMO session of its own;
    (the run from the first horizon state on, the system that drove the AVs or None, its parameters)."""
    t1 = time.perf_counter()
    w, h = sc.warmup_steps, sc.horizon_steps
    shared = shares_warmup(sc)
    system = p = None
    load = ["--load-state", str(state)] if shared else []
    with SumoRing(sc, Path(files), options=[*load, *sumo_options]) as ring:
        rec = Recorder(ring, w + h)
        if shared:
            ring.resume(rec, w)
        else:  # the same seed gives the same warm-up: run it again
            warm_up(ring, rec, w)
        if name == "none":
            ring.drive(rec, w, h)
        else:
            controller, safe = split_safety(name)
            system = RingSystem.from_scenario(sc.replace(safety=safe or sc.safety), controller, av_idx)
            p = resolve_params(sc, controller, params)
            ring.drive(rec, w, h, system, p, av_idx)
    run = rec.finish(time.perf_counter() - t1, av_idx if name != "none" else (), first=w)
    return run, system, p


def _run_from_state(sc: Scenario, task: SeedTask, name: str, params: dict, state: Path, av_idx):
    """One controller's (or no control's) horizon from the seed's saved warm-up, in a SUMO session of its own."""
    run, system, p = horizon_from_state(
        sc, Path(task.files_dir), name, params.get(name), state, av_idx, task.sumo_options
    )
    result = seed_result(sc, name, task.seed, run)
    if system is not None and system.safety is not None:
        result.safety_binds = system.safety_binds(run.gaps, run.v, p, run.leader)
    return result


SAFETY_SUFFIX = "+safety"  # a controller's name with it: the controller inside the safety layer (Scenario.safety)


def split_safety(name: str) -> tuple[str, bool]:
    """(controller, inside the safety layer) of a replication's controller name ("fs", "fs+safety")."""
    if name.endswith(SAFETY_SUFFIX):
        return name[: -len(SAFETY_SUFFIX)], True
    return name, False


def shares_warmup(sc: Scenario) -> bool:
    """Whether the controllers' runs can start from the saved warm-up. SUMO 1.28's saved state does not hold
    the driver-state device's error processes (measured: a run from the loaded state parts from the one
    straight through within the first steps), so with the device each run drives the warm-up itself; the
    same seed gives the same warm-up, so the runs stay paired."""
    return not sc.sumo.driver_state


def warm_up(ring: SumoRing, rec: Recorder, w: int):
    """Insert the vehicles and drive the humans alone for ``w`` steps (a road's leader on its profile)."""
    ring.insert(rec)
    if ring.sc.geo.driven:  # a road's leader drives its profile every step
        ring.drive(rec, 0, w)
    else:  # SUMO on its own, in one call
        ring.skip(w)
        rec.record(w)


def state_options() -> list[str]:
    """SUMO's options for a run whose state is saved (the warm-up the controllers' runs start from)."""
    return ["--save-state.precision", str(STATE_PRECISION), "--save-state.rng", "true"]


def seed_result(sc: Scenario, name: str, seed: int, run) -> SeedResult:
    """What a replication reports of one run (from the first horizon state on): speeds, gaps, TTC, brakings."""
    V, G = run.v, run.gaps
    leader = run.leader if run.leader is not None else (np.arange(sc.n_vehicles) - 1) % sc.n_vehicles
    s = safety(V, G, leader, sc.dt, skip_leader=bool(sc.geo.driven))
    lane_changes = int(np.count_nonzero(np.diff(run.lane, axis=0))) if run.lane is not None else 0
    overlaps = int(np.count_nonzero(G <= 0))
    return SeedResult(
        controller=name,
        seed=seed,
        mean_speed=float(V.mean()),
        speed_std=float(V.std()),
        min_gap=float(G.min()),
        min_ttc_s=s["min_ttc_s"],
        collisions=max(int(run.collisions), overlaps),
        teleports=int(run.teleports),
        hard_brakings=s["hard_brakings"],
        lane_changes=lane_changes,
        av_indices=[int(i) for i in run.av_idx] if run.av_idx is not None else [],
        wall_s=run.wall_s,
    )


@dataclass
class GainSummary:
    """The paired gain over no control (controller minus no control on the same seed) [m/s], over the seeds."""

    controller: str
    n_seeds: int
    deterministic: bool  # every seed gives the same run: one run stands for all
    mean_gain: float | None
    std_gain: float | None
    ci_low: float | None  # CONFIDENCE interval of the mean gain (Student's t); equal to the mean if deterministic
    ci_high: float | None
    worst_seed: int | None
    worst_gain: float | None
    mean_speed: float | None  # [m/s] over the seeds
    baseline_mean_speed: float | None
    min_gap: float | None  # [m] least over the seeds
    min_ttc_s: float | None
    collisions: int
    teleports: int
    hard_brakings: int
    lane_changes: int
    failed_seeds: list[int]
    gains: list[float] = field(default_factory=list)  # [m/s] the paired gain of each finished seed, in seed order
    safety_binds: float | None = None  # mean share of the AVs' steps the safety layer capped (None: no layer)

    @property
    def verdict(self) -> str:
        """In words: does the controller hold under this setting?"""
        if self.failed_seeds and self.mean_gain is None:
            return "FAILED (no seed finished)"
        if self.collisions:
            return "FAILS: collisions"
        if self.ci_low is None:
            return "one seed: no interval"
        if self.ci_low > 0:
            return "gain"
        if self.ci_high is not None and self.ci_high < 0:
            return "LOSS"
        return "no clear gain (interval includes 0)"

    def to_json(self) -> dict:
        return {**dataclasses.asdict(self), "verdict": self.verdict, "confidence": CONFIDENCE}


def mean_of(vals) -> float | None:
    """The mean of the values that are not None; None where none is."""
    got = [float(v) for v in vals if v is not None]
    return float(np.mean(got)) if got else None


def summarize(results: list[SeedResult], controller: str, deterministic: bool) -> GainSummary:
    """The paired gains of ``controller`` over the seeds on which both it and no control finished."""
    from scipy import stats

    mine = {r.seed: r for r in results if r.controller == controller}
    base = {r.seed: r for r in results if r.controller == "none"}
    ok = sorted(k for k in mine if mine[k].ok and k in base and base[k].ok)
    failed = sorted(k for k in mine if k not in ok)
    gains = np.array([float(mine[k].mean_speed or 0.0) - float(base[k].mean_speed or 0.0) for k in ok])
    n = len(gains)
    mean = float(gains.mean()) if n else None
    std = float(gains.std(ddof=1)) if n > 1 else (0.0 if n and deterministic else None)
    if n > 1 and std is not None and std > 0:
        lo, hi = stats.t.interval(CONFIDENCE, n - 1, loc=mean, scale=std / math.sqrt(n))
        lo, hi = float(lo), float(hi)
    elif n and (deterministic or (std is not None and std == 0)):
        lo = hi = mean
    else:
        lo = hi = None
    worst = int(ok[int(np.argmin(gains))]) if n else None
    finished = [mine[k] for k in ok]

    def least(vals):
        vals = [v for v in vals if v is not None]
        return min(vals) if vals else None

    return GainSummary(
        controller=controller,
        n_seeds=n,
        deterministic=deterministic,
        mean_gain=mean,
        std_gain=std,
        ci_low=lo,
        ci_high=hi,
        worst_seed=worst,
        worst_gain=float(gains.min()) if n else None,
        mean_speed=float(np.mean(np.array([r.mean_speed for r in finished], dtype=float))) if n else None,
        baseline_mean_speed=float(np.mean(np.array([base[k].mean_speed for k in ok], dtype=float))) if n else None,
        min_gap=least(r.min_gap for r in finished),
        min_ttc_s=least(r.min_ttc_s for r in finished),
        collisions=sum(r.collisions for r in mine.values()),
        teleports=sum(r.teleports for r in mine.values()),
        hard_brakings=sum(r.hard_brakings for r in finished),
        lane_changes=sum(r.lane_changes for r in finished),
        failed_seeds=failed,
        gains=[float(g) for g in gains],
        safety_binds=mean_of(r.safety_binds for r in finished),
    )


@dataclass
class Replication:
    """Every seed of one scenario's SUMO settings, and the summary per controller."""

    scenario: Scenario
    seeds: list[int]  # asked for
    seeds_run: list[int]  # run (the first only, for a deterministic setting)
    deterministic: bool
    runs: list[SeedResult]
    summaries: dict[str, GainSummary]
    wall_s: float

    def to_json(self) -> dict:
        return {
            "setting": self.scenario.sumo.label(),
            "sumo": dataclasses.asdict(self.scenario.sumo),
            "seeds": self.seeds,
            "seeds_run": self.seeds_run,
            "deterministic": self.deterministic,
            "per_seed": [r.to_json() for r in sorted(self.runs, key=lambda r: (r.seed, r.controller))],
            "summary": {c: s.to_json() for c, s in self.summaries.items()},
            "wall_s": self.wall_s,
            "failures": [f"seed {r.seed} ({r.controller}): {r.error}" for r in self.runs if not r.ok],
        }


def seed_tasks(sc: Scenario, controllers: dict, files_dir: Path, seeds, sumo_options=()) -> tuple[list[SeedTask], bool]:
    """The tasks of one setting: one a seed, or only the first seed's where SUMO draws no random number."""
    deterministic = not sc.sumo.stochastic
    run_seeds = list(seeds)[:1] if deterministic else list(seeds)
    ctrl = tuple(
        (c, tuple(float(x) for x in resolve_params(sc, split_safety(c)[0], p)))
        for c, p in controllers.items()
        if c != "none"
    )
    extra = tuple(str(o) for o in sumo_options)
    return [SeedTask(sc, int(k), ctrl, str(files_dir), extra) for k in run_seeds], deterministic


def replicate(
    sc: Scenario,
    controllers: dict,
    files_dir: Path,
    seeds,
    workers: int = 1,
    scheduler: str = "",
    sumo_options=(),
) -> Replication:
    """Run ``controllers`` ({name: params}) and no control in SUMO over ``seeds``, paired, on ``workers``
    processes or a Dask scheduler; SUMO's files for ``sc`` must be in ``files_dir`` (netgen). ``sumo_options``:
    more SUMO options for every session (the emissions device back on, say: ringsumo.sumo.runner)."""
    t0 = time.perf_counter()
    seeds = [int(k) for k in seeds]
    tasks, deterministic = seed_tasks(sc, controllers, files_dir, seeds, sumo_options)
    runs: list[SeedResult] = []
    tag = f"  [sumo {sc.name} {sc.sumo.label()}]"
    with Task(_log, tag, len(tasks), "seeds") as task:  # in this process, as each seed's task comes back
        for k, res in enumerate(map_unordered(run_seed, tasks, workers, scheduler, field="scheduler"), 1):
            runs += res
            r = res[0]
            task.update(k, f"{tag} seed {r.seed} done" + (f": {r.error}" if r.error else ""))
    names = [c for c in controllers if c != "none"]
    summaries = {c: summarize(runs, c, deterministic) for c in names}
    return Replication(sc, seeds, [t.seed for t in tasks], deterministic, runs, summaries, time.perf_counter() - t0)


def write_seed_configs(sc: Scenario, files_dir: Path, seeds) -> list[Path]:
    """One .sumocfg a seed beside the scenario's (``sumo -c ring.seed7.sumocfg`` repeats seed 7's run)."""
    paths = []
    for k in seeds:
        s = sc.replace(sumo=dataclasses.replace(sc.sumo, seed=int(k)))
        p = Path(files_dir) / f"{netgen.NET_NAME}.seed{int(k)}.sumocfg"
        p.write_text(netgen.sumocfg_xml(s))
        paths.append(p)
    return paths


def table_md(rep: Replication) -> str:
    """The per-controller summary as a Markdown table, with the interval and the verdict in words."""
    pct = int(round(100 * CONFIDENCE))
    rows = [
        f"| controller | seeds | mean speed [m/s] | no control [m/s] | gain [m/s] | {pct} % interval | worst seed "
        "| min gap [m] | min TTC [s] | collisions | hard brakings | lane changes | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, s in rep.summaries.items():
        rows.append(
            f"| {c} | {s.n_seeds}{' (deterministic)' if s.deterministic else ''} | {_f(s.mean_speed, 4)} | "
            f"{_f(s.baseline_mean_speed, 4)} | {_f(s.mean_gain, 3, True)} | {interval(s)} | "
            f"{'-' if s.worst_seed is None else f'{s.worst_seed} ({s.worst_gain:+.3f})'} | {_f(s.min_gap, 2)} | "
            f"{_f(s.min_ttc_s, 2)} | {s.collisions} | {s.hard_brakings} | {s.lane_changes} | {s.verdict} |"
        )
    return "\n".join(rows)


def interval(s: GainSummary) -> str:
    if s.ci_low is None or s.ci_high is None:
        return "-"
    return f"[{s.ci_low:+.3f}, {s.ci_high:+.3f}]"


def _f(x, digits: int, sign: bool = False) -> str:
    if x is None:
        return "-"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def figure_cells(rep: Replication, setting: str | None = None) -> list[dict]:
    """The cells of plots.gain_intervals for one replication: one a controller."""
    out = []
    for c, s in rep.summaries.items():
        out.append(
            {
                "setting": setting or rep.scenario.sumo.label(),
                "controller": c,
                "gains": s.gains,
                "mean": s.mean_gain,
                "lo": s.ci_low,
                "hi": s.ci_high,
                "collisions": s.collisions,
                "deterministic": s.deterministic,
            }
        )
    return out
