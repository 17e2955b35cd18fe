"""One entry for every optimiser: ``minimize(problem, method=...)`` dispatches on the ``METHODS`` registry
(as scipy.optimize.minimize and torchdiffeq's SOLVERS do) and always returns one
:class:`~ringsumo.optimizer.optimize.OptimizeResult`.

The methods, one meaning each wherever a method is named (``optimize --method``, sweeps, ensembles, the
pipeline, the API):

- ``local``: L-BFGS-B with the exact adjoint gradient from ``x0`` (the controller's start by default), with
  ``restarts`` probed restarts (optimize.py);
- ``global``: CMA-ES over the box at most ``budget`` rollouts, then the local method from the best points and
  from ``x0`` (global_search.py);
- ``multistart``: the local method from ``starts`` points at once (``x0`` first, the rest uniform in the box,
  drawn from ``seed``), every gradient of a round in one batched adjoint call (multistart.py).
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any, Callable

from ringsumo.errors import ConfigError

from .global_search import global_optimize
from .multistart import multistart, random_starts
from .optimize import OptimizeResult, optimize


def _multistart(problem, x0=None, bounds=None, starts: int = 2, seed: int = 0, maxiter: int = 200, **options):
    spec = problem.spec
    box = bounds or spec.bounds
    first = spec.x0 if x0 is None else x0
    best, runs = multistart(problem, random_starts(box, starts, seed, first), bounds=bounds, maxiter=maxiter, **options)
    # one result for the search: the best run, its evaluations and iterations counted over every start
    return dataclasses.replace(
        best,
        method="multistart",
        n_evals=sum(r.n_evals for r in runs),
        n_iter=sum(r.n_iter for r in runs),
        n_gradients=sum(r.n_evals for r in runs),
    )


METHODS: dict[str, Callable[..., OptimizeResult]] = {
    "local": optimize,
    "global": global_optimize,
    "multistart": _multistart,
}
DEFAULT_METHOD = "global"


def options_of(method: str) -> tuple[str, ...]:
    """The keyword options ``method`` takes (besides the problem)."""
    params = list(inspect.signature(_get(method)).parameters.values())[1:]
    return tuple(p.name for p in params if p.kind is not inspect.Parameter.VAR_KEYWORD)


def _get(method: str) -> Callable[..., OptimizeResult]:
    if method not in METHODS:
        raise ConfigError("method", f"must be one of {', '.join(METHODS)} (got {method!r})")
    return METHODS[method]


def minimize(problem, method: str = DEFAULT_METHOD, **options: Any) -> OptimizeResult:
    """Minimise the paper's loss of ``problem`` (a Horizon, or a Members of them) over the controller's
    parameters by ``method`` (one of METHODS); ``options`` are the method's own keywords (``options_of``).
    An unknown method or an option the method does not take raises ConfigError naming the allowed ones."""
    fn = _get(method)
    allowed = options_of(method)
    if method == "multistart":  # it passes the rest to multistart.multistart
        allowed = allowed + ("memory_budget_mb",)
    bad = sorted(set(options) - set(allowed))
    if bad:
        raise ConfigError(f"method.{bad[0]}", f"is not an option of {method}; it takes {', '.join(allowed)}")
    return fn(problem, **options)
