"""Compile the kernels of the core into numba's disk cache, by what they serve (:data:`GROUPS`), in parallel.

numba compiles a kernel the first time it is called and keeps the machine code on disk (``ringsumo._jit``), so
a command that finds a kernel uncompiled pays for it then, once, and says so on stderr. The kernels are
compiled per choice of flavour, IDM form and geometry (ringsumo.kernels.Choice): a command compiles the
choices it runs and no others. ``ringsumo warm`` pays in advance for what the pipeline runs (:data:`DEFAULT`:
the forward runs, the optimiser's loss and adjoint and the stability analysis on the pipeline's places);
``ringsumo warm --all`` for everything the tests call too (the complex-step checks, calibration, the
environments), which docker/install.sh and .ci/run do after installing. The work is split in units (a group's
kernels on one place: :data:`PLACES`) shared among processes: numba compiles on one core, and each
specialisation has its own cache entry, so processes compiling different places never compile the same kernel.
Part of the CLI layer: it drives the optimizer's kernels too.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .progress import Task, shown

if TYPE_CHECKING:
    from .ring import Horizon
    from .scenario import Scenario

_log = logging.getLogger(__name__)
# a place: (built-in scenario, flavour), one kernel choice each (flavour, its IDM form, the geometry)
PLACES: dict[str, tuple[str, str]] = {
    "paper": ("paper", "forward-euler"),  # forward Euler on a ring
    "sumo-twin": ("sumo-twin", "sumo"),  # SUMO's step on its lanes
    "sumo-ballistic": ("sumo-twin", "sumo-ballistic"),  # SUMO's ballistic step on its lanes
    "road": ("road", "sumo"),  # SUMO's step on an open road
}


def _scenario(place: str) -> Scenario:
    from .scenario import BUILTINS

    name, flavour = PLACES[place]
    base = BUILTINS[name].replace(flavour=flavour, n_vehicles=6, horizon_steps=3)
    return base.replace(warmup_steps=3) if base.geo.periodic else base.replace(leader_cruise_s=0.5)


def _problems(place: str) -> Iterator[tuple[Horizon, np.ndarray]]:
    from .models.controllers import CONTROLLERS, PAPER_CONTROLLERS
    from .ring import horizon_problem

    sc = _scenario(place)
    for c in PAPER_CONTROLLERS:  # the controllers the pipeline optimises (``none`` runs in each)
        yield horizon_problem(sc, c), np.array(CONTROLLERS[c].x0)


def _run(place: str) -> None:
    """The forward run of each controller, its objective and energy, lane positions to ring coordinates, and
    the SUMO coupling's controller and command-speed kernels: what simulate and validate call."""
    from ringsumo.optimizer.loss import objective

    from .models.controllers import PAPER_CONTROLLERS
    from .ring import run

    sc = _scenario(place)
    for c in ("none", *PAPER_CONTROLLERS):
        r = run(sc, c)
        objective(r.v, r.gaps, r.system, r.moved)
        r.ring_x  # noqa: B018  (lane positions to ring coordinates)
    for problem, p in _problems(place):
        problem.system.controller_accel(np.ones(1), np.ones(1), np.ones(1), p)
        problem.system.command_speed(np.ones(1), np.ones(1))


def _loss(place: str) -> None:
    """optimize, sweeps, the pipeline: the loss of one ring and of a batch (the global search's parallel
    kernel; a population of SOA_MIN_RINGS or more on the paper's ring laid out for SIMD, and its rollout)."""
    from ringsumo.optimizer.loss import loss

    from .soa import SOA_MIN_RINGS

    for problem, p in _problems(place):
        loss(problem, p)
        loss(problem, np.tile(p, (4, 1)))
        loss(problem, np.tile(p, (SOA_MIN_RINGS, 1)))  # the paper's batch laid out for SIMD (ringsumo.soa)
        problem.rollout(np.tile(p, (SOA_MIN_RINGS, 1)), record=False)


def _gradient(place: str) -> None:
    """optimize, sweeps, the pipeline: the adjoint gradient of one ring and of a batch (multistart; one kernel
    serves both, the batch's rings shared among threads)."""
    from ringsumo.optimizer.adjoint import loss_and_grad

    for problem, p in _problems(place):
        loss_and_grad(problem, p)
        loss_and_grad(problem, np.tile(p, (4, 1)))


def _check(place: str) -> None:
    """``gradient --check cs`` and the tests: the complex128 forward and loss of the complex-step checks."""
    from ringsumo.optimizer.loss import loss, objective

    for problem, p in _problems(place):
        loss(problem, p.astype(complex))
        X, V = problem.rollout(p.astype(complex))
        objective(V, problem.system.gaps(X), problem.system)


def _calibrate(place: str) -> None:
    """calibrate: the calibration kernel's loss, gradient and complex-step forward."""
    from ringsumo.optimizer.calibration import CalibrationProblem, Observed

    from .ring import run

    sc = _scenario(place)
    r = run(sc, "none")
    obs = Observed.from_positions(r.ring_x, r.v, sc.dt, sc.vehicle_length, sc.length)
    cp = CalibrationProblem(obs, r.system.flavour.CODE, r.system.form, sc.human_table(), "platoon")
    cp.fit_loss_and_grad(cp.spec.x0)
    cp.fit_loss(cp.spec.x0 + 0j)


def _envs(place: str) -> None:
    """The environments' step (one kernel serves one ring and many: ringsumo._jit.over_rings)."""
    from .envs import make_vec
    from .soa import SOA_MIN_RINGS

    for N in (2, SOA_MIN_RINGS):  # (the paper's SOA_MIN_RINGS rings step laid out for SIMD)
        vec = make_vec(_scenario(place), num_envs=N)
        vec.reset(seed=0)
        vec.step(np.zeros((N, 1), np.float32))


def _stability(place: str) -> None:
    """ringsumo stability: the partials kernel called from Python; on the paper's ring under every flavour too
    (the pipeline's integrator table: ringsumo.pipeline.stability)."""
    from .dynamics import FLAVOURS
    from .linear_stability import analyse

    sc = _scenario(place)
    analyse(sc, "idm")
    if place == "paper":
        for flavour in FLAVOURS:
            analyse(sc.replace(flavour=flavour, stale_initial_headway=False), "none")


# Each group's units, by name, with the places each runs on: a unit compiles its kernels for one place's choice
# (one kernel serves one ring and a batch, so the two go in one unit). Listed the longest first in each
# group; the units run in that order (the processes finish together).
RINGS, ALL = ("paper", "sumo-twin", "sumo-ballistic"), tuple(PLACES)
GROUPS: dict[str, dict[str, tuple[Callable[[str], None], tuple[str, ...]]]] = {
    "simulate": {"run": (_run, ALL)},
    "optimize": {"gradient": (_gradient, ALL), "loss": (_loss, ALL)},
    "check": {"complex-forward": (_check, ALL)},
    "calibrate": {"calibration": (_calibrate, RINGS)},
    "envs": {"env-step": (_envs, ALL)},
    "stability": {"stability": (_stability, ("paper", "sumo-twin"))},
}
# every other unit's set-up runs a scenario's warm-up: each place's forward run is compiled first
FIRST = ("simulate", "run")
DEFAULT = ("simulate", "optimize", "stability")  # what ``ringsumo pipeline`` runs
ORDER = ("optimize", "envs", "check", "calibrate", "stability")  # the longest groups first


@dataclass(frozen=True)
class WarmResult:
    seconds: float  # wall time [s] of the whole warm (the cold compile when the cache was empty)
    units: tuple[tuple[str, float], ...]  # ("unit on place", seconds in its process) of each unit, as finished
    jobs: int  # processes used


def _unit(group: str, name: str, place: str) -> tuple[str, float]:
    quiet = os.environ.get("RINGSUMO_QUIET_COMPILE")
    os.environ["RINGSUMO_QUIET_COMPILE"] = "1"  # warm says what it compiles a unit at a time (``progress``)
    try:
        t0 = time.perf_counter()
        GROUPS[group][name][0](place)
        return f"{name} on {place}", time.perf_counter() - t0
    finally:
        if quiet is None:
            del os.environ["RINGSUMO_QUIET_COMPILE"]
        else:
            os.environ["RINGSUMO_QUIET_COMPILE"] = quiet


def units_of(groups: Sequence[str]) -> list[tuple[str, str, str]]:
    """(group, unit, place) of every unit the groups compile, the forward runs first."""
    first = [(*FIRST, p) for p in GROUPS[FIRST[0]][FIRST[1]][1]]
    rest = [
        (g, u, p)
        for g in sorted(dict.fromkeys(groups), key=lambda g: ORDER.index(g) if g in ORDER else -1)
        for u, (_, places) in GROUPS[g].items()
        for p in places
        if (g, u) != FIRST
    ]
    return first + rest


def warm(groups: Sequence[str] = DEFAULT, jobs: int | None = None, progress: bool = False) -> WarmResult:
    """Compile the kernels ``groups`` (names of :data:`GROUPS`) serve: each place's forward run, then the other
    units, in ``jobs`` processes side by side (default: one a core; 1: all in this process). A line as each
    unit finishes, through the ``ringsumo.warm`` logger (``progress``: on stderr, ringsumo.progress.shown)."""
    with shown(progress):
        return _warm(groups, jobs)


def _warm(groups: Sequence[str], jobs: int | None) -> WarmResult:
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise ValueError(f"unknown warm group {unknown[0]!r}: choose from {', '.join(GROUPS)}")
    from . import kernels  # noqa: F401  (the cache guard runs here, once, before any process compiles)

    tasks = units_of(groups)
    n_first = len(GROUPS[FIRST[0]][FIRST[1]][1])
    jobs = max(1, min(len(tasks), jobs or os.cpu_count() or 1))
    t0 = time.perf_counter()
    done: list[tuple[str, float]] = []
    with Task(_log, "warm", len(tasks), "units") as task:

        def finished(r: tuple[str, float]) -> None:
            done.append(r)
            line = f"warm: {r[0]} {r[1]:.1f} s ({len(done)}/{len(tasks)}, {time.perf_counter() - t0:.0f} s in all)"
            task.update(len(done), line)

        if jobs == 1:
            for t in tasks:
                finished(_unit(*t))
        else:
            import multiprocessing as mp

            # spawn: a fresh interpreter (a fork would copy this process's numba state and threads)
            with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as pool:
                for phase in (tasks[:n_first], tasks[n_first:]):  # the forward runs first: every set-up runs one
                    for f in as_completed([pool.submit(_unit, *t) for t in phase]):
                        finished(f.result())
    return WarmResult(time.perf_counter() - t0, tuple(done), jobs)
