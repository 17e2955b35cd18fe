"""Multi-start L-BFGS-B in lockstep: one scipy run per start, all their loss/gradient requests answered by one
batched adjoint call (the B parameter sets as a batch of rings, shared by the cores from 4 up).

Each start runs ``scipy.optimize.minimize`` in its own thread; its ``fun`` posts the parameters and waits. The
coordinating thread waits until every still-running start has posted, evaluates them together with
:func:`ringsumo.optimizer.adjoint.loss_and_grad` on a (B, P) parameter array, and hands each its (F, dF/dp). Each ring
of a batch is computed exactly as it would be alone, so the runs equal sequential ones to the bit.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from scipy.optimize import minimize

from ringsumo.ring import Horizon

from .adjoint import DEFAULT_MEMORY_BUDGET_MB, loss_and_grad
from .loss import loss as horizon_loss
from .optimize import OptimizeResult, UnitBox, check_start


def random_starts(bounds, n: int, seed: int = 0, include=None) -> np.ndarray:
    """``n`` starts: ``include`` (e.g. the paper's x0) first, the rest uniform in the box."""
    lo, hi = np.array(bounds, dtype=float).T
    rng = np.random.default_rng(seed)
    starts = lo + (hi - lo) * rng.random((n, lo.size))
    if include is not None and n >= 1:
        starts[0] = include
    return starts


class _Lockstep:
    """L-BFGS-B runs in threads, one a start, stepped together: each run's request for a loss and gradient
    waits until every active run has asked, then one batched adjoint call (:func:`loss_and_grad` of all the
    points) answers them all."""

    def __init__(self, problem: Horizon, B: int, memory_budget_mb: float):
        self.problem, self.memory_budget_mb = problem, memory_budget_mb
        self.lock = threading.Condition()
        self.requests: dict[int, np.ndarray] = {}
        self.answers: dict[int, tuple] = {}
        self.active = set(range(B))
        self.evals = [0] * B
        self.results: list = [None] * B
        self.errors: list = []

    def fun_for(self, b: int):
        """Run b's objective: its request, answered when the batch is."""

        def fun(p):
            with self.lock:
                self.requests[b] = np.array(p, dtype=float)
                self.lock.notify_all()
                while b not in self.answers:
                    self.lock.wait()
                f, g = self.answers.pop(b)
            self.evals[b] += 1
            return f, g

        return fun

    def run(self, b: int, fun, u0, bounds, maxiter: int) -> None:
        """Thread b: L-BFGS-B from u0 (unit box); an error is kept for the caller."""
        try:
            self.results[b] = minimize(
                fun, u0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": maxiter}
            )
        except BaseException as e:  # surfaced to the caller by multistart
            self.errors.append(e)
        finally:
            with self.lock:
                self.active.discard(b)
                self.lock.notify_all()

    def serve(self) -> None:
        """Answer the runs' requests batch by batch until every run has ended."""
        while True:
            with self.lock:
                while self.active and not set(self.active) <= set(self.requests):
                    self.lock.wait()
                if not self.active:
                    return
                ids = sorted(self.requests)
                P = np.stack([self.requests.pop(b) for b in ids])
            r = loss_and_grad(self.problem, P, self.memory_budget_mb)
            with self.lock:
                for k, b in enumerate(ids):
                    self.answers[b] = (float(np.asarray(r.loss)[k]), np.array(np.asarray(r.grad)[k]))
                self.lock.notify_all()


def multistart(
    problem: Horizon, starts, bounds=None, maxiter: int = 200, memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB
) -> tuple[OptimizeResult, list[OptimizeResult]]:
    """L-BFGS-B from every row of ``starts`` at once; returns (best, all) as OptimizeResults."""
    spec = problem.spec
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    box = None
    for s in starts:
        _, box = check_start(spec, s, bounds)
    B = len(starts)
    unit = UnitBox(box)
    steps = _Lockstep(problem, B, memory_budget_mb)
    t0 = time.perf_counter()
    threads = [
        threading.Thread(
            target=steps.run,
            args=(b, unit.wrap(steps.fun_for(b)), unit.to_unit(starts[b]), unit.bounds, maxiter),
            daemon=True,
        )
        for b in range(B)
    ]
    for t in threads:
        t.start()
    steps.serve()
    for t in threads:
        t.join()
    if steps.errors:
        raise steps.errors[0]
    wall = time.perf_counter() - t0
    xs = np.stack([unit.from_unit(res.x) for res in steps.results])
    final = horizon_loss(problem, xs)
    out = [
        OptimizeResult(
            controller=spec.name,
            params=xs[b],
            param_names=spec.param_names,
            objective=float(final.loss[b]),
            mean_speed=float(final.mean_speed[b]),
            n_evals=steps.evals[b],
            n_iter=int(res.nit),
            wall_s=wall,
            message=str(res.message),
            success=bool(res.success),
            x0=starts[b],
            history=[],
        )
        for b, res in enumerate(steps.results)
    ]
    best = min(out, key=lambda o: o.objective)
    return best, out
