"""L-BFGS-B over an AV controller's parameters with the exact adjoint gradient (scipy.optimize, jac=True)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import minimize

from ringsumo.errors import ConfigError, signal_name
from ringsumo.models.controllers import ControllerSpec, with_parameters
from ringsumo.ring import Horizon

from .adjoint import DEFAULT_MEMORY_BUDGET_MB, GradientResult, loss_and_grad
from .loss import LossResult
from .loss import loss as horizon_loss


def evaluate_loss(problem, p):
    """The loss of ``problem`` at p: a Horizon's (optimizer.loss), or that of a problem which evaluates itself
    (``fit_loss``: the calibration's, optimizer.calibration), so that one set of optimisers serves both."""
    own = getattr(problem, "fit_loss", None)
    return own(p) if own is not None else horizon_loss(problem, p)


def evaluate_gradient(problem, p, memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB):
    """The loss and its exact gradient at p (see :func:`evaluate_loss`)."""
    own = getattr(problem, "fit_loss_and_grad", None)
    return own(p, memory_budget_mb) if own is not None else loss_and_grad(problem, p, memory_budget_mb)


LBFGSB_FTOL = 2.220446049250313e-09  # scipy's defaults for L-BFGS-B (factr 1e7 times the machine epsilon)
LBFGSB_GTOL = 1e-5


class AdjointFun:
    """``fun(p) -> (F, dF/dp)`` for ``scipy.optimize.minimize(fun, p0, jac=True)``.

    ``last`` holds the latest :class:`~ringsumo.optimizer.adjoint.GradientResult`, ``n_evals`` the count,
    ``n_overflows`` how many of them had a gradient beyond float range, ``best_p`` / ``best_f`` the best point
    evaluated so far (what an interrupted optimisation keeps).
    """

    def __init__(self, problem: Horizon, memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB):
        self.problem, self.memory_budget_mb = problem, memory_budget_mb
        self.n_evals = 0
        self.n_overflows = 0
        self.last: GradientResult | None = None
        self.best_p: np.ndarray | None = None
        self.best_f = np.inf

    def __call__(self, p) -> tuple[float, np.ndarray]:
        r = evaluate_gradient(self.problem, p, self.memory_budget_mb)
        self.last = r
        self.n_evals += 1
        self.n_overflows += not r.grad_finite
        if r.loss < self.best_f:
            self.best_f, self.best_p = float(r.loss), np.array(p, dtype=float)
        return float(r.loss), np.asarray(r.grad, dtype=float)


class LossFun:
    """``fun(p) -> F`` by one forward rollout and nothing else: what scipy's finite differences (``jac=None``)
    call, P + 1 times per gradient. ``last`` holds the latest :class:`~ringsumo.optimizer.loss.LossResult`."""

    def __init__(self, problem: Horizon):
        self.problem = problem
        self.n_evals = 0
        self.n_overflows = 0  # (a forward pass has no gradient to overflow)
        self.last: LossResult | None = None
        self.best_p: np.ndarray | None = None
        self.best_f = np.inf

    def __call__(self, p) -> float:
        r = evaluate_loss(self.problem, np.asarray(p, dtype=float))
        self.last = r
        self.n_evals += 1
        if r.loss < self.best_f:
            self.best_f, self.best_p = float(r.loss), np.array(p, dtype=float)
        return float(r.loss)


def make_fun(problem: Horizon, memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB) -> AdjointFun:
    return AdjointFun(problem, memory_budget_mb)


def make_loss(problem: Horizon) -> LossFun:
    return LossFun(problem)


def check_start(spec: ControllerSpec, x0=None, bounds=None):
    """The start and the box, defaulting to the paper's, checked: right length, low < high, x0 inside."""
    x0 = np.asarray(spec.x0 if x0 is None else x0, dtype=float)
    bounds = spec.bounds if bounds is None else bounds
    try:
        bounds = tuple((float(lo), float(hi)) for lo, hi in bounds)
    except (TypeError, ValueError):
        raise ConfigError("bounds", "must be a list of (low, high) pairs") from None
    n = spec.n_params
    if n == 0:
        raise ConfigError(
            "controller",
            f"'{spec.name}' has no parameters to optimise; choose one of {', '.join(with_parameters())} "
            "or module:attribute of an ExternalController",
        )
    if x0.ndim != 1 or x0.size != n:
        raise ConfigError(
            "x0", f"controller '{spec.name}' takes {n} parameters ({', '.join(spec.param_names)}), got {x0.size}"
        )
    if len(bounds) != n:
        raise ConfigError("bounds", f"controller '{spec.name}' needs {n} (low, high) pairs, got {len(bounds)}")
    for name, (lo, hi) in zip(spec.param_names, bounds, strict=True):
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ConfigError(f"bounds.{name}", f"needs finite low < high (got ({lo:g}, {hi:g}))")
    for name, xi, (lo, hi) in zip(spec.param_names, x0, bounds, strict=True):
        if not (lo <= xi <= hi):
            raise ConfigError(f"x0.{name}", f"must lie in its bounds [{lo:g}, {hi:g}] (got {xi:g})")
    return x0, bounds


class UnitBox:
    """L-BFGS-B works on the parameters mapped to [0, 1] each: the controllers mix scales (a gain near 1 /s
    beside a speed near 15 m/s and gaps up to 200 m), and the unit box makes the first steps and the curvature
    estimate comparable across them. Measured on FS (paper): 42 instead of 109 evaluations, lower objective."""

    def __init__(self, box):
        self.lo, hi = np.array(box, dtype=float).T
        self.span = hi - self.lo
        self.bounds = [(0.0, 1.0)] * len(self.lo)

    def to_unit(self, p):
        return (np.asarray(p, dtype=float) - self.lo) / self.span

    def from_unit(self, u):
        return np.clip(self.lo + self.span * np.asarray(u), self.lo, self.lo + self.span)

    def wrap(self, fun):
        """``fun(p) -> (F, dF/dp)`` as a function of the unit-box coordinates."""

        def ufun(u):
            f, g = fun(self.from_unit(u))
            return f, g * self.span

        return ufun


@dataclass(frozen=True)
class OptimizeResult:
    controller: str
    params: np.ndarray
    param_names: tuple[str, ...]
    objective: float
    mean_speed: float
    n_evals: int
    n_iter: int
    wall_s: float
    message: str
    success: bool
    x0: np.ndarray
    history: list = field(default_factory=list)  # (iteration, objective, mean_speed, wall_s so far) per iteration
    method: str = "local"  # "local": L-BFGS-B from x0; "global": CMA-ES, then L-BFGS-B (global_search.py)
    n_rollouts: int = 0  # forward-only loss evaluations (a population's members, finite-difference probes)
    n_gradients: int = 0  # adjoint evaluations (loss and gradient)
    interrupted_by: str | None = None  # "SIGINT" / "SIGTERM": stopped early, ``params`` the best found so far

    @property
    def interrupted(self) -> bool:
        return self.interrupted_by is not None

    # scipy.optimize.OptimizeResult's names, for callers who know scipy's
    @property
    def x(self) -> np.ndarray:
        return self.params

    @property
    def fun(self) -> float:
        return self.objective

    @property
    def nfev(self) -> int:
        return self.n_evals

    @property
    def nit(self) -> int:
        return self.n_iter

    def to_json(self) -> dict:
        return {
            "controller": self.controller,
            "params": [float(p) for p in self.params],
            "param_names": list(self.param_names),
            "objective": float(self.objective),
            "mean_speed": float(self.mean_speed),
            "n_evals": self.n_evals,
            "n_iter": self.n_iter,
            "wall_s": self.wall_s,
            "message": self.message,
            "success": self.success,
            "x0": [float(p) for p in self.x0],
            "method": self.method,
            "n_rollouts": self.n_rollouts,
            "n_gradients": self.n_gradients,
            "interrupted": self.interrupted,
            "interrupted_by": self.interrupted_by,
            "history": [{"iter": i, "objective": f, "mean_speed": m, "wall_s": w} for i, f, m, w in self.history],
        }

    def time_to(self, target: float) -> float | None:
        """Wall time [s] after which an iteration first reached an objective <= target (None: never)."""
        return next((w for _, f, _, w in self.history if f <= target), None)


def _local_result(problem, fun, res, unit, p0, history, n_iter, wall, jac, interrupted) -> OptimizeResult:
    """:func:`optimize`'s result: L-BFGS-B's last point (``res``), or after an interrupt the best point evaluated,
    re-evaluated once for its loss and mean speed."""
    spec = problem.spec
    if interrupted:
        x = fun.best_p if fun.best_p is not None else p0
        message = f"interrupted by {interrupted} after {fun.n_evals} evaluations: the best point evaluated so far"
        n_iter, success = len(history), False
    else:
        x = unit.from_unit(res.x)
        message, success = str(res.message), bool(res.success)
    final = evaluate_loss(problem, x)
    if jac and fun.n_overflows:
        message += (
            f" (the adjoint gradient overflowed at {fun.n_overflows} of {fun.n_evals} evaluations: "
            "the loss is that sensitive there)"
        )
    return OptimizeResult(
        controller=spec.name,
        params=x,
        param_names=spec.param_names,
        objective=float(final.loss),
        mean_speed=float(final.mean_speed),
        n_evals=fun.n_evals,
        n_iter=n_iter,
        wall_s=wall,
        message=message,
        success=success,
        x0=p0,
        history=history,
        method="local",
        n_rollouts=0 if jac else fun.n_evals,
        n_gradients=fun.n_evals if jac else 0,
        interrupted_by=interrupted,
    )


def _restarted(problem, ufun, unit, u, jac, callback, options, restarts, probe, probe_sigma, seed):
    """L-BFGS-B from the unit-box point u, then up to ``restarts`` times from the best of ``probe`` perturbations
    of its result where one is better (:func:`optimize`); the last run's result and the iterations of all."""
    rng = np.random.default_rng(seed)
    n_iter = 0  # over every restart: each run of L-BFGS-B counts its own iterations only
    for attempt in range(restarts + 1):
        res = minimize(
            ufun,
            u,
            jac=True if jac else None,
            method="L-BFGS-B",
            bounds=unit.bounds,
            callback=callback,
            options=options,
        )
        n_iter += int(res.nit)
        if attempt == restarts:
            break
        U = np.clip(res.x + rng.normal(0.0, probe_sigma, (probe, len(res.x))), 0.0, 1.0)
        F = evaluate_loss(problem, unit.from_unit(U)).loss
        k = int(np.argmin(F))
        if not F[k] < res.fun:
            break
        u = U[k]
    return res, n_iter


def optimize(
    problem: Horizon,
    x0=None,
    bounds=None,
    maxiter: int = 200,
    progress: Callable[[int, float, float], None] | None = None,
    memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB,
    jac: bool = True,
    restarts: int = 0,
    probe: int = 64,
    probe_sigma: float = 0.08,
    seed: int = 0,
    keep_best_on_interrupt: bool = False,
    ftol: float = LBFGSB_FTOL,
    gtol: float = LBFGSB_GTOL,
) -> OptimizeResult:
    """Minimise the paper's loss over the controller parameters with L-BFGS-B from ``x0`` inside ``bounds``.

    ``jac=False`` uses scipy's own finite-difference gradient instead of the adjoint (for benchmarks): every
    evaluation is then a forward rollout only, so the comparison charges finite differences nothing extra.

    ``restarts > 0``: the loss of FollowerStopper is discontinuous in its parameters wherever its speed command
    jumps (crossed thresholds), so L-BFGS-B stops in the local minimum of one smooth piece. After each run,
    ``probe`` normal perturbations (``probe_sigma`` of each parameter's range) are evaluated in one batched
    rollout; if one is better, L-BFGS-B starts again from it, up to ``restarts`` times.

    ``ftol``, ``gtol``: L-BFGS-B's stopping tests (scipy's defaults): a relative reduction of the loss (absolute
    below 1) and the largest projected gradient component in the unit box. A calibration, whose loss falls
    towards 0 at an exact fit, sets them far lower.

    ``keep_best_on_interrupt``: a KeyboardInterrupt (or :class:`ringsumo.errors.Interrupted`) ends the run
    with the best point evaluated so far, marked ``interrupted_by``, instead of propagating (the CLI's choice:
    a long run stopped by Ctrl-C or SIGTERM keeps what it found; a library caller gets the exception).
    """
    spec = problem.spec
    p0, box = check_start(spec, x0, bounds)
    fun = make_fun(problem, memory_budget_mb) if jac else make_loss(problem)
    history: list[tuple[int, float, float, float]] = []

    def callback(intermediate_result):
        r = fun.last
        assert r is not None  # scipy calls back after an evaluation
        history.append((len(history) + 1, float(intermediate_result.fun), float(r.mean_speed), time.perf_counter() - t))
        if progress:
            progress(len(history), float(intermediate_result.fun), float(r.mean_speed))

    unit = UnitBox(box)
    ufun = unit.wrap(fun) if jac else (lambda u: fun(unit.from_unit(u)))
    t = time.perf_counter()
    interrupted = None
    options = {"maxiter": maxiter, "ftol": ftol, "gtol": gtol}
    res, n_iter = None, 0
    try:
        res, n_iter = _restarted(
            problem, ufun, unit, unit.to_unit(p0), jac, callback, options, restarts, probe, probe_sigma, seed
        )
    except KeyboardInterrupt as e:
        if not keep_best_on_interrupt:
            raise
        interrupted = signal_name(e)
    wall = time.perf_counter() - t
    return _local_result(problem, fun, res, unit, p0, history, n_iter, wall, jac, interrupted)
