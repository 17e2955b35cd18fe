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
    lock = threading.Condition()
    requests: dict[int, np.ndarray] = {}
    answers: dict[int, tuple] = {}
    active = set(range(B))
    evals = [0] * B
    n_batches = [0]
    results: list = [None] * B
    errors: list = []

    def fun_for(b):
        def fun(p):
            with lock:
                requests[b] = np.array(p, dtype=float)
                lock.notify_all()
                while b not in answers:
                    lock.wait()
                f, g = answers.pop(b)
            evals[b] += 1
            return f, g

        return fun

    def worker(b):
        try:
            results[b] = minimize(
                unit.wrap(fun_for(b)),
                unit.to_unit(starts[b]),
                jac=True,
                method="L-BFGS-B",
                bounds=unit.bounds,
                options={"maxiter": maxiter},
            )
        except BaseException as e:  # surfaced to the caller below
            errors.append(e)
        finally:
            with lock:
                active.discard(b)
                lock.notify_all()

    t0 = time.perf_counter()
    threads = [threading.Thread(target=worker, args=(b,), daemon=True) for b in range(B)]
    for t in threads:
        t.start()
    while True:
        with lock:
            while active and not set(active) <= set(requests):
                lock.wait()
            if not active:
                break
            ids = sorted(requests)
            P = np.stack([requests.pop(b) for b in ids])
        r = loss_and_grad(problem, P, memory_budget_mb)
        n_batches[0] += 1
        with lock:
            for k, b in enumerate(ids):
                answers[b] = (float(np.asarray(r.loss)[k]), np.array(np.asarray(r.grad)[k]))
            lock.notify_all()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    wall = time.perf_counter() - t0
    xs = np.stack([unit.from_unit(res.x) for res in results])
    final = horizon_loss(problem, xs)
    out = []
    for b, res in enumerate(results):
        out.append(
            OptimizeResult(
                controller=spec.name,
                params=xs[b],
                param_names=spec.param_names,
                objective=float(final.loss[b]),
                mean_speed=float(final.mean_speed[b]),
                n_evals=evals[b],
                n_iter=int(res.nit),
                wall_s=wall,
                message=str(res.message),
                success=bool(res.success),
                x0=starts[b],
                history=[],
            )
        )
    best = min(out, key=lambda o: o.objective)
    return best, out
