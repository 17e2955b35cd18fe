"""Global search over an AV controller's parameters: CMA-ES (Hansen's pycma) on the unit box, every generation
evaluated in one batched compiled rollout, then adjoint L-BFGS-B polishing of the best points.

Why: the long-horizon loss is rough. FollowerStopper's regions and the speed clipping put kinks in it at every
scale, and chaotic growth makes its exact gradient a poor guide away from smooth regions, so a local method
stops wherever it happens to stop (docs/benchmarks.md, landscape scan). A population method sees the loss at
many points at once and is not misled by kinks; the adjoint then finishes the job where the loss is smooth.

Deterministic for a given seed: pycma draws from its own seeded generator, and the compiled loss is the same
to the bit however the population is batched.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ringsumo.errors import signal_name
from ringsumo.ring import Horizon

from .adjoint import DEFAULT_MEMORY_BUDGET_MB, differentiates
from .optimize import LBFGSB_FTOL, LBFGSB_GTOL, OptimizeResult, UnitBox, check_start, evaluate_loss, optimize

DEFAULT_BUDGET = 6000  # rollouts the population search may spend
DEFAULT_POPSIZE = 24  # per generation: large enough to see past the kinks, one batched call on two cores
DEFAULT_SIGMA0 = 0.25  # initial step size, in units of each parameter's range


def default_popsize(n_params: int) -> int:
    """pycma's own population size for ``n_params`` parameters: 4 + floor(3 ln n)."""
    return 4 + int(3 * np.log(n_params))


@dataclass
class Population:
    """What a population search evaluated: every point (in the unit box), its objective and mean speed, and per
    generation the best so far; ``stop``: why it ended; ``interrupted``: the signal that ended it, if one did."""

    U: list = field(default_factory=list)  # per generation, (popsize, n) points in the unit box
    F: list = field(default_factory=list)  # per generation, (popsize,) objectives (+inf: not finite)
    M: list = field(default_factory=list)  # per generation, (popsize,) mean speeds
    history: list = field(default_factory=list)  # (generation, best objective, its mean speed, wall_s so far)
    n_evals: int = 0
    stop: str = ""
    interrupted: str | None = None


def population_search(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    p0,
    box,
    budget: int,
    popsize: int,
    sigma0: float = DEFAULT_SIGMA0,
    seed: int = 0,
    progress: Callable[[int, float, float, int], None] | None = None,
    keep_best_on_interrupt: bool = False,
) -> Population:
    """CMA-ES (pycma) on the unit box of ``box`` from ``p0``: generations of ``popsize`` points while the next
    one fits in ``budget`` evaluations. ``evaluate(P)`` takes a generation's parameters (popsize, n) and returns
    their objectives (to minimise; a non-finite one counts as +inf) and mean speeds. ``progress(generation, best
    objective, its mean speed, evaluations so far)`` after every generation. ``keep_best_on_interrupt``: an
    interrupt (KeyboardInterrupt, SIGTERM through ringsumo.errors) ends the search with what it evaluated."""
    import cma  # pycma, the well-kept reference implementation

    unit = UnitBox(box)
    t0 = time.perf_counter()
    es = cma.CMAEvolutionStrategy(
        unit.to_unit(p0),
        sigma0,
        {
            "bounds": [0.0, 1.0],
            "popsize": popsize,
            "seed": seed + 1,  # pycma reads seed 0 as "from the clock"
            "maxfevals": budget,
            "verbose": -9,
        },
    )
    pop = Population()
    best_f, best_m = np.inf, np.nan
    try:
        while not es.stop() and pop.n_evals + popsize <= budget:
            U = np.clip(np.asarray(es.ask()), 0.0, 1.0)
            f, m = evaluate(unit.from_unit(U))
            F = np.where(np.isfinite(f), f, np.inf)
            es.tell(list(U), list(F))
            pop.n_evals += len(U)
            pop.U.append(U)
            pop.F.append(F)
            pop.M.append(np.asarray(m, dtype=float))
            k = int(np.argmin(F))
            if F[k] < best_f or not pop.history:
                best_f, best_m = float(F[k]), float(pop.M[-1][k])
            pop.history.append((len(pop.history) + 1, best_f, best_m, time.perf_counter() - t0))
            if progress:
                progress(len(pop.history), best_f, best_m, pop.n_evals)
    except KeyboardInterrupt as e:
        if not keep_best_on_interrupt:
            raise
        pop.interrupted = signal_name(e)
    pop.stop = ", ".join(f"{k}" for k in es.stop()) or ("interrupted" if pop.interrupted else "budget spent")
    return pop


def cma_search(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    x0,
    bounds,
    controller: str,
    param_names,
    budget: int,
    popsize: int | None = None,
    sigma0: float = DEFAULT_SIGMA0,
    seed: int = 0,
    progress: Callable[[int, float, float, int], None] | None = None,
    keep_best_on_interrupt: bool = False,
) -> OptimizeResult:
    """The global search's CMA-ES alone, on any objective: ``evaluate`` as in :func:`population_search` (a
    simulator this package does not know, say: ``ringsumo optimize --in sumo`` hands SUMO runs), no gradient and
    so no polish. ``popsize``: pycma's default (:func:`default_popsize`) if None, at most ``budget``. The result:
    the best point evaluated, its objective and mean speed as ``evaluate`` gave them (``x0`` with a NaN
    objective if an interrupt came before the first generation)."""
    p0 = np.asarray(x0, dtype=float)
    box = tuple((float(lo), float(hi)) for lo, hi in bounds)
    popsize = min(popsize or default_popsize(p0.size), budget)
    if popsize < 2:
        raise ValueError(f"a generation needs at least 2 points (budget {budget}, popsize {popsize})")
    unit = UnitBox(box)
    t0 = time.perf_counter()
    pop = population_search(evaluate, p0, box, budget, popsize, sigma0, seed, progress, keep_best_on_interrupt)
    if pop.U:
        U_all, F_all, M_all = np.concatenate(pop.U), np.concatenate(pop.F), np.concatenate(pop.M)
        k = int(np.argmin(F_all))
        params, f, m = unit.from_unit(U_all[k]), float(F_all[k]), float(M_all[k])
    else:
        params, f, m = p0, math.nan, math.nan
    message = (
        f"CMA-ES: {len(pop.history)} generations of {popsize}, {pop.n_evals} evaluations ({pop.stop}); best {f:.6e}"
    )
    if pop.interrupted:
        message = f"interrupted by {pop.interrupted}: the best point evaluated so far. " + message
    return OptimizeResult(
        controller=controller,
        params=params,
        param_names=tuple(param_names),
        objective=f,
        mean_speed=m,
        n_evals=pop.n_evals,
        n_iter=len(pop.history),
        wall_s=time.perf_counter() - t0,
        message=message,
        success=not pop.interrupted,
        x0=p0,
        history=pop.history,
        method="global",
        n_rollouts=pop.n_evals,
        interrupted_by=pop.interrupted,
    )


def global_optimize(
    problem: Horizon,
    x0=None,
    bounds=None,
    budget: int = DEFAULT_BUDGET,
    popsize: int = DEFAULT_POPSIZE,
    sigma0: float = DEFAULT_SIGMA0,
    seed: int = 0,
    polish: int = 2,
    maxiter: int = 200,
    progress: Callable[[int, float, float, int], None] | None = None,
    memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB,
    keep_best_on_interrupt: bool = False,
    ftol: float = LBFGSB_FTOL,
    gtol: float = LBFGSB_GTOL,
) -> OptimizeResult:
    """CMA-ES from ``x0`` (the controller's start by default) in ``bounds``, at most ``budget`` rollouts, then
    L-BFGS-B with the adjoint from the ``polish`` best distinct points found and from ``x0`` itself, so that
    the result is never worse than the local method's. ``progress(generation, best objective, its mean
    speed, rollouts so far)`` after every generation. ``ftol``, ``gtol``: the polish's stopping tests
    (:func:`~ringsumo.optimizer.optimize.optimize`).

    ``keep_best_on_interrupt``: as in :func:`~ringsumo.optimizer.optimize.optimize`, an interrupt ends the
    search with the best point evaluated so far (population members and polishing steps alike)."""
    spec = problem.spec
    p0, box = check_start(spec, x0, bounds)
    unit = UnitBox(box)
    if budget < popsize:
        raise ValueError(f"budget ({budget}) must be at least one generation ({popsize} rollouts)")
    t0 = time.perf_counter()

    def rollouts(P):
        r = evaluate_loss(problem, P)
        return r.loss, r.mean_speed

    pop = population_search(rollouts, p0, box, budget, popsize, sigma0, seed, progress, keep_best_on_interrupt)
    U_all, F_all, M_all = _evaluated(problem, pop, unit, p0)
    order = np.argsort(F_all)
    best = _searched_best(spec, pop, unit.from_unit(U_all[order[0]]), F_all[order[0]], M_all[order[0]], p0)
    polished: list[OptimizeResult] = []
    interrupted = pop.interrupted
    # (an interrupt in the population search leaves nothing polished; nor do EIDM humans, whom the adjoint does not
    # run: the population's best is the result)
    if not interrupted and differentiates(problem):
        local = functools.partial(
            optimize,
            problem,
            bounds=box,
            maxiter=maxiter,
            memory_budget_mb=memory_budget_mb,
            keep_best_on_interrupt=keep_best_on_interrupt,
            ftol=ftol,
            gtol=gtol,
        )
        starts = _polish_starts(unit.to_unit(p0), U_all, order, polish)
        best, polished, interrupted = _polished(local, [unit.from_unit(u) for u in starts], best)
    wall = time.perf_counter() - t0
    final = evaluate_loss(problem, best.params)
    n_gradients = sum(o.n_evals for o in polished)
    return OptimizeResult(
        controller=spec.name,
        params=best.params,
        param_names=spec.param_names,
        objective=float(final.loss),
        mean_speed=float(final.mean_speed),
        n_evals=pop.n_evals + n_gradients,
        n_iter=len(pop.history),
        wall_s=wall,
        message=_message(pop, popsize, float(F_all[order[0]]), polished, interrupted, differentiates(problem)),
        x0=p0,
        history=pop.history,
        method="global",
        n_rollouts=pop.n_evals,
        n_gradients=n_gradients,
        success=not interrupted,
        interrupted_by=interrupted,
    )


def _evaluated(problem: Horizon, pop: Population, unit: UnitBox, p0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every point the population search evaluated (in the unit box), its objective and mean speed; the start
    alone, evaluated here, where an interrupt came before the first generation finished."""
    if not pop.U:
        r = evaluate_loss(problem, p0)
        return unit.to_unit(p0)[None], np.atleast_1d(r.loss), np.atleast_1d(r.mean_speed)
    return np.concatenate(pop.U), np.concatenate(pop.F), np.concatenate(pop.M)


def _searched_best(spec, pop: Population, params, objective, mean_speed, p0) -> OptimizeResult:
    """The population search's best point as a result: what a polish must beat to replace it."""
    return OptimizeResult(
        controller=spec.name,
        params=params,
        param_names=spec.param_names,
        objective=float(objective),
        mean_speed=float(mean_speed),
        n_evals=pop.n_evals,
        n_iter=len(pop.history),
        wall_s=0.0,
        message="",
        success=True,
        x0=p0,
        history=pop.history,
        method="global",
    )


def _polish_starts(u0: np.ndarray, U: np.ndarray, order: np.ndarray, polish: int) -> list[np.ndarray]:
    """Where the polish starts (in the unit box): x0 (what the local method does), then the ``polish`` best
    points (``order``: best first), each at least a tenth of the box (in some coordinate) from the ones kept."""
    starts = [u0]
    for i in order:
        if len(starts) >= polish + 1:
            break
        if all(np.max(np.abs(U[i] - u)) > 0.1 for u in starts):
            starts.append(U[i])
    return starts


def _polished(
    local: Callable[..., OptimizeResult], starts: list, best: OptimizeResult
) -> tuple[OptimizeResult, list[OptimizeResult], str | None]:
    """``local(x0=...)`` (adjoint L-BFGS-B) from each start in turn: the best result (``best`` unless a polish
    beats it), every polish, and the signal that interrupted one (the starts after it are not run)."""
    polished = []
    for x0 in starts:
        o = local(x0=x0)
        polished.append(o)
        if o.objective < best.objective:
            best = o
        if o.interrupted:
            return best, polished, o.interrupted_by
    return best, polished, None


def _message(
    pop: Population, popsize: int, searched: float, polished: list, interrupted: str | None, adjoint: bool = True
) -> str:
    """What the search did: its generations and why they stopped, the best they found, then each polish (none
    without the adjoint: ``adjoint`` False)."""
    n_gradients = sum(o.n_evals for o in polished)
    message = (
        f"CMA-ES: {len(pop.history)} generations of {popsize}, {pop.n_evals} rollouts ({pop.stop}); best "
        f"{searched:.6e}; polished {len(polished)} point(s) with adjoint L-BFGS-B "
        f"({n_gradients} gradients): " + ("; ".join(f"{o.objective:.6e} ({o.message})" for o in polished) or "none")
    )
    if not adjoint:
        message += " (the adjoint does not run EIDM humans: no polish)"
    if interrupted:
        message = f"interrupted by {interrupted}: the best point evaluated so far. " + message
    return message
