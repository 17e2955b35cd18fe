"""One optimiser entry: ringsumo.optimizer.minimize dispatches on METHODS, checks options, returns one result."""

import numpy as np
import pytest

from ringsumo.errors import ConfigError
from ringsumo.optimizer import METHODS, OptimizeResult, minimize, options_of
from ringsumo.optimizer.global_search import global_optimize
from ringsumo.optimizer.multistart import multistart, random_starts
from ringsumo.optimizer.optimize import optimize
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS


@pytest.fixture(scope="module")
def problem():
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=3000, horizon_steps=300)
    return horizon_problem(sc, "idm")


def test_registry_names_every_method():
    assert set(METHODS) == {"local", "global", "multistart"}
    assert "budget" in options_of("global") and "restarts" in options_of("local")
    assert "starts" in options_of("multistart")


def test_unknown_method_and_option_raise_with_the_allowed_ones(problem):
    with pytest.raises(ConfigError, match="method: must be one of local, global, multistart"):
        minimize(problem, "newton")
    with pytest.raises(ConfigError, match="method.budget: is not an option of local; it takes x0"):
        minimize(problem, "local", budget=100)


def test_each_method_is_its_private_solver(problem):
    """minimize returns exactly what the method's own function gives (the same deterministic search)."""
    a = minimize(problem, "local", maxiter=3)
    b = optimize(problem, maxiter=3)
    assert isinstance(a, OptimizeResult) and a.method == "local" and np.array_equal(a.params, b.params)
    g = minimize(problem, "global", budget=48, maxiter=2, seed=1)
    h = global_optimize(problem, budget=48, maxiter=2, seed=1)
    assert g.method == "global" and np.array_equal(g.params, h.params) and g.objective == h.objective


def test_multistart_is_the_best_start_counted_over_all(problem):
    r = minimize(problem, "multistart", starts=3, seed=2, maxiter=3)
    best, runs = multistart(problem, random_starts(problem.spec.bounds, 3, 2, problem.spec.x0), maxiter=3)
    assert r.method == "multistart" and np.array_equal(r.params, best.params)
    assert r.objective == min(o.objective for o in runs)
    assert r.n_evals == sum(o.n_evals for o in runs) and r.n_iter == sum(o.n_iter for o in runs)


def test_cli_method_and_starts(cli, tmp_path):
    r = cli("optimize", "--scenario", "sumo-twin", "--controller", "idm", "--method", "nope", "--out", tmp_path / "o")
    assert r.returncode == 2 and "invalid choice: 'nope'" in r.stderr and "multistart" in r.stderr
    r = cli("optimize", "--scenario", "sumo-twin", "--controller", "idm", "--starts", "3", "--out", tmp_path / "o")
    assert r.returncode == 2 and "starts: applies to --method multistart only" in r.stderr
    assert not (tmp_path / "o").exists()
