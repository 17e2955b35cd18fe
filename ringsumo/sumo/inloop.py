"""A controller's parameters judged in SUMO itself: the evaluations of ``ringsumo optimize --in sumo``.

The search (CMA-ES, ringsumo.optimizer.global_search.cma_search) hands over candidates; each is scored by SUMO
runs of the controller at those parameters, one per seed, every candidate on the same seeds from the same
saved warm-ups (common random numbers: two candidates differ by their parameters only, not by SUMO's draws).

Per seed, SUMO's warm-up (humans only, under the scenario's ``[sumo]`` settings) runs once (:func:`warm_up`):
its state is saved at full precision with the random number generators, the AVs are placed on SUMO's own state
by the scenario's rule, and no control is run from the state for the baseline. Every evaluation
(:func:`evaluate`) is then a fresh SUMO session loading that state (ringsumo.sumo.replicate: a run from the
loaded state equals one straight through, to the bit) and driving the horizon under the controller. A setting
in which SUMO draws no random number runs its first seed only: every seed would give the same run.

The score (:func:`sumo_objective`) is the loss the internal optimiser minimises (ringsumo.optimizer.loss), on
SUMO's recorded horizon states: the paper's speed and oscillation terms, the headway penalty below 0.2 m, and
the scenario's energy, hard-braking and time-to-collision terms where their weights are set (on several lanes
the time-to-collision term takes each vehicle's leader on its own lane, which changes with lane changes); plus
PENALTY_PER_COLLISION for every collision SUMO counts (its own tally, or the overlaps in its positions if more).
The loss's own headway penalty makes a brief touch cost about what 0.05 m/s of mean speed buys (optimizer.loss),
which is the internal optimiser's trade; in SUMO, where humans cut in, a controller that collides is no
reference, so a collision costs more than the whole loss of a run spans (|F| <= states x vehicles x (v^2 + v),
about 10^8 on these rings): every candidate that collides ranks below every one that does not (CMA-ES uses
ranks only), and among those that collide, fewer collisions rank higher. A run SUMO cannot finish (a vehicle
lost, an AV that passed through its leader) scores +inf. A candidate's objective is the mean over the seeds.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ringsumo.optimizer.loss import TTC, objective

from ..errors import SimulationError
from ..ring import RingSystem, place_avs, resolve_params
from ..scenario import Scenario
from .replicate import SeedResult, horizon_from_state, save_warmup, seed_result

PENALTY_PER_COLLISION = 1.0e9  # added to the loss for every collision SUMO counts (module docstring)


@dataclass(frozen=True)
class WarmTask:
    """One seed's warm-up to run and save (on the pool)."""

    scenario: Scenario
    seed: int
    files_dir: str
    state_dir: str
    sumo_options: tuple[str, ...] = ()


@dataclass(frozen=True)
class WarmState:
    """One seed's saved warm-up: where its state is, the AVs placed on it, and no control from it."""

    seed: int
    state: str  # SUMO's saved state at the end of the warm-up (ignored where runs drive their own warm-up)
    av_idx: tuple[int, ...]
    baseline: SeedResult  # no control over the horizon from the state
    baseline_objective: float  # the loss of that run (no AV: the paper's terms and the scenario's)


@dataclass(frozen=True)
class EvalTask:
    """One candidate on one seed (on the pool): ``key`` says which candidate, for the caller."""

    scenario: Scenario
    controller: str
    params: tuple[float, ...]
    warm: WarmState
    files_dir: str
    key: int = 0
    sumo_options: tuple[str, ...] = ()


@dataclass
class Evaluation:
    """One candidate's SUMO run on one seed: its score and what replicate reports of a run."""

    key: int
    seed: int
    objective: float  # +inf where the run did not finish
    result: SeedResult

    def to_json(self) -> dict:
        return {"seed": self.seed, "objective": self.objective, **self.result.to_json()}


def seeds_to_run(sc: Scenario, seeds) -> tuple[list[int], bool]:
    """(the seeds every candidate runs, deterministic): only the first where SUMO draws no random number."""
    seeds = [int(k) for k in seeds]
    deterministic = not sc.sumo.stochastic
    return (seeds[:1] if deterministic else seeds), deterministic


def _on_seed(sc: Scenario, seed: int) -> Scenario:
    return sc.replace(sumo=dataclasses.replace(sc.sumo, seed=int(seed)))


def warm_up(task: WarmTask) -> WarmState:
    """SUMO's warm-up of this seed, saved into ``state_dir``; the AVs placed on it; no control from it."""
    sc = _on_seed(task.scenario, task.seed)
    state = Path(task.state_dir) / f"warmup.seed{task.seed}.xml"
    files = Path(task.files_dir)
    v_end = save_warmup(sc, files, state, task.sumo_options)
    av_idx = tuple(int(i) for i in place_avs(sc, v_end))
    t0 = time.perf_counter()
    run, _, _ = horizon_from_state(sc, files, "none", None, state, av_idx, task.sumo_options)
    base = seed_result(sc, "none", task.seed, run)
    base.wall_s = time.perf_counter() - t0
    return WarmState(task.seed, str(state), av_idx, base, sumo_objective(sc, RingSystem.from_scenario(sc), run))


def evaluate(task: EvalTask) -> Evaluation:
    """The candidate ``task.params`` in SUMO on the seed's saved warm-up: its score and its run's figures."""
    sc = _on_seed(task.scenario, task.warm.seed)
    t0 = time.perf_counter()
    try:
        p = resolve_params(sc, task.controller, task.params)
        run, system, _ = horizon_from_state(
            sc, Path(task.files_dir), task.controller, p, Path(task.warm.state), task.warm.av_idx, task.sumo_options
        )
    except SimulationError as e:
        res = SeedResult(task.controller, task.warm.seed, error=str(e), wall_s=time.perf_counter() - t0)
        return Evaluation(task.key, task.warm.seed, math.inf, res)
    res = seed_result(sc, task.controller, task.warm.seed, run)
    res.wall_s = time.perf_counter() - t0
    assert system is not None
    return Evaluation(task.key, task.warm.seed, sumo_objective(sc, system, run), res)


def sumo_objective(sc: Scenario, system: RingSystem, run) -> float:
    """The internal loss F of a SUMO run's horizon (its recorded states: ``run`` from the first horizon state on)
    with the scenario's terms (``system.energy``), plus PENALTY_PER_COLLISION a collision (module docstring)."""
    E = np.asarray(system.energy, dtype=float)
    V, G = np.asarray(run.v, dtype=float), np.asarray(run.gaps, dtype=float)
    extra = 0.0
    if run.leader is not None and E[TTC] != 0.0:  # several lanes: each vehicle's leader on its own lane
        extra = ttc_term(E[TTC], E[TTC + 1], V, G, run.leader)
        E = E.copy()
        E[TTC] = 0.0
    F = float(objective(V, G, SimpleNamespace(energy=E, dt=sc.dt))) + extra
    collisions = max(int(run.collisions), int(np.count_nonzero(G <= 0)))
    return F + PENALTY_PER_COLLISION * collisions


def ttc_term(w: float, tau: float, V, G, leader) -> float:
    """w x the sum over states and vehicles closing in on their leader (``leader`` (T, n), -1: none) of
    max(0, tau - gap / closing speed)^2: the loss's time-to-collision term (optimizer.loss.ttc_partials)."""
    has = leader >= 0
    vl = np.take_along_axis(V, np.where(has, leader, 0), axis=1)
    c = np.where(has, V - vl, 0.0)
    closing = c > 0
    short = np.where(closing, tau - np.divide(G, c, out=np.zeros_like(G), where=closing), 0.0)
    return float(w * np.sum(np.where(short > 0, short * short, 0.0)))


def state_folder() -> tempfile.TemporaryDirectory:
    """A folder for the saved warm-ups of one search (removed with it)."""
    return tempfile.TemporaryDirectory(prefix="ringsumo-insumo-")
