"""Compile the kernels of the core into numba's disk cache, by what they serve (:data:`GROUPS`), in parallel.

numba compiles a kernel the first time it is called and keeps the machine code on disk (``ringsumo._jit``), so
a command that finds a kernel uncompiled pays for it then, once. ``ringsumo warm`` pays in advance for what the
first commands need (:data:`DEFAULT`: every flavour and controller's forward run, the SUMO coupling and the
energy model, what ``simulate`` and ``validate`` call); ``ringsumo warm --all`` for everything (the optimiser's
loss and adjoint, serial and batched, the complex-step checks, calibration, the environments, the stability
analysis), which docker/install.sh and .ci/run do after installing. The work is split in units (a group on one
flavour) shared among processes: numba compiles on one core, and each process writes its own cache entries.
Part of the CLI layer: it drives the optimizer's kernels too.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .ring import Horizon
    from .scenario import Scenario

FLAVOURS = ("forward-euler", "sumo", "sumo-ballistic")
CONTROLLERS = ("fs", "linear", "idm")  # the built-in controllers the optimiser tunes (``none`` runs in each)


def _scenario(flavour: str) -> Scenario:
    from .scenario import BUILTINS

    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    return base.replace(flavour=flavour, n_vehicles=6, warmup_steps=3, horizon_steps=3)


def _problems(flavour: str) -> Iterator[tuple[Horizon, np.ndarray]]:
    from .models.controllers import CONTROLLERS as SPECS
    from .ring import horizon_problem

    sc = _scenario(flavour)
    for c in CONTROLLERS:
        yield horizon_problem(sc, c), np.array(SPECS[c].x0)


def _run(flavour: str) -> None:
    """The forward run of each controller, its objective and energy, lane positions to ring coordinates, and
    the SUMO coupling's controller and command-speed kernels: what simulate and validate call."""
    from ringsumo.optimizer.loss import objective

    from .ring import run

    sc = _scenario(flavour)
    for c in ("none", *CONTROLLERS):
        r = run(sc, c)
        objective(r.v, r.gaps, r.system)
        r.ring_x  # noqa: B018  (lane positions to ring coordinates)
    for problem, p in _problems(flavour):
        problem.system.controller_accel(np.ones(1), np.ones(1), np.ones(1), p)
        problem.system.command_speed(np.ones(1), np.ones(1))


def _loss(flavour: str) -> None:
    """optimize, sweeps, the pipeline: the loss of one ring and of a batch (the global search's parallel
    kernel)."""
    from ringsumo.optimizer.loss import loss

    for problem, p in _problems(flavour):
        loss(problem, p)
        loss(problem, np.tile(p, (4, 1)))


def _gradient(flavour: str) -> None:
    """optimize, sweeps, the pipeline: the adjoint gradient of one ring and of a batch (multistart)."""
    from ringsumo.optimizer.adjoint import loss_and_grad

    for problem, p in _problems(flavour):
        loss_and_grad(problem, p)
        loss_and_grad(problem, np.tile(p, (4, 1)))


def _check(flavour: str) -> None:
    """``gradient --check cs`` and the tests: the complex128 forward and loss of the complex-step checks."""
    from ringsumo.optimizer.loss import loss, objective

    for problem, p in _problems(flavour):
        loss(problem, p.astype(complex))
        X, V = problem.rollout(p.astype(complex))
        objective(V, problem.system.gaps(X), problem.system)


def _calibrate(flavour: str) -> None:
    """calibrate: the calibration kernel's loss, gradient and complex-step forward."""
    from ringsumo.optimizer.calibration import CalibrationProblem, Observed

    from .ring import run

    sc = _scenario(flavour)
    r = run(sc, "none")
    obs = Observed.from_positions(r.ring_x, r.v, sc.dt, sc.vehicle_length, sc.length)
    cp = CalibrationProblem(obs, r.system.flavour.CODE, r.system.form, sc.human_table(), "platoon")
    cp.fit_loss_and_grad(cp.spec.x0)
    cp.fit_loss(cp.spec.x0 + 0j)


def _envs(parallel: bool) -> Callable[[str], None]:
    def f(flavour: str) -> None:
        from .envs import make_vec

        vec = make_vec(_scenario(flavour), num_envs=2, parallel=parallel)
        vec.reset(seed=0)
        vec.step(np.zeros((2, 1), np.float32))

    return f


def _stability(flavour: str) -> None:
    """ringsumo stability: the partials kernel called from Python."""
    from .linear_stability import analyse

    analyse(_scenario(flavour), "idm")


# Each group's units, by name: a unit compiles kernels no other unit compiles (numba compiles one kernel for
# every flavour and controller, whose codes it reads at run time: splitting by flavour would compile the same
# kernel in two processes; a batched kernel calls its one-ring function, so the two go in one unit). The
# seconds are a cold compile of each in .ci/run on a fresh clone (two cores, both busy compiling: ``ringsumo
# warm --all`` prints them); they order the units, the longest first, so that the processes finish together.
ALL, ONE = FLAVOURS, FLAVOURS[:1]  # a unit's flavours: each (the kernels are flavour-generic, but their set-up
# differs by flavour) or one (the analysis compiles the same partials kernel whatever the flavour)
GROUPS: dict[str, dict[str, tuple[float, Callable[[str], None], tuple[str, ...]]]] = {
    "simulate": {"run": (53.0, _run, ALL)},
    "optimize": {"loss": (39.0, _loss, ALL), "gradient": (214.0, _gradient, ALL)},
    "check": {"complex-forward": (58.0, _check, ALL)},
    "calibrate": {"calibration": (40.0, _calibrate, ALL)},
    "envs": {"env-step": (54.0, _envs(False), ALL), "env-step-parallel": (123.0, _envs(True), ALL)},
    "stability": {"stability": (15.0, _stability, ONE)},
}
# every other unit's set-up runs a scenario's warm-up: the forward run is compiled first, alone
FIRST = ("simulate", "run")
DEFAULT = ("simulate",)


@dataclass(frozen=True)
class WarmResult:
    seconds: float  # wall time [s] of the whole warm (the cold compile when the cache was empty)
    units: tuple[tuple[str, float], ...]  # (unit, seconds in its process) of each unit, in the order run
    jobs: int  # processes used


def _unit(group: str, name: str) -> tuple[str, float]:
    t0 = time.perf_counter()
    run, flavours = GROUPS[group][name][1:]
    for flavour in flavours:
        run(flavour)
    return name, time.perf_counter() - t0


def warm(groups: Sequence[str] = DEFAULT, jobs: int | None = None) -> WarmResult:
    """Compile the kernels ``groups`` (names of :data:`GROUPS`) serve: the forward run in this process, then
    the other units in ``jobs`` processes side by side (default: one a core; 1: all in this process)."""
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise ValueError(f"unknown warm group {unknown[0]!r}: choose from {', '.join(GROUPS)}")
    from . import kernels  # noqa: F401  (the cache guard runs here, once, before any process compiles)

    units = [(g, u) for g in dict.fromkeys(groups) for u in GROUPS[g] if (g, u) != FIRST]
    units.sort(key=lambda gu: -GROUPS[gu[0]][gu[1]][0])
    jobs = max(1, min(len(units), jobs or os.cpu_count() or 1))
    t0 = time.perf_counter()
    done = [_unit(*FIRST)]
    if jobs == 1:
        done += [_unit(g, f) for g, f in units]
    elif units:
        import multiprocessing as mp

        # spawn: a fresh interpreter (a fork would copy this process's numba state and threads)
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as pool:
            done += list(pool.map(_unit, *zip(*units, strict=True)))
    return WarmResult(time.perf_counter() - t0, tuple(done), jobs)
