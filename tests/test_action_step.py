"""SUMO's IDM humans with an action step (a reaction time) inside the internal simulator
(ringsumo.models.action_step): the same trajectories as SUMO to the bit, stops within a step included, an
adjoint that agrees with the complex step through the same kernels, and the choice refused where it does not
apply."""

import numpy as np
import pytest

from ringsumo import kernels
from ringsumo.dynamics import sumo_ballistic, sumo_euler
from ringsumo.errors import ConfigError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.models.idm import ACTION
from ringsumo.optimizer.adjoint import check_gradient, loss_and_grad
from ringsumo.ring import horizon_problem, warmup
from ringsumo.scenario import BUILTINS, scenario_from_dict
from ringsumo.sumo import netgen
from ringsumo.sumo.validate import validate

# a crowded ring of unlike drivers started out of equilibrium: with a reaction time the humans overshoot, some
# stop within a step (a held speed below 0: the ballistic step's stop), and waves form; the warm-up ends off the
# decision phase (301 is odd), so that the horizon starts with accelerations held
ACTING = {
    "flavour": "sumo-ballistic",
    "human_variation": {"v0": 0.3, "T": 0.5, "a": 0.4, "b": 0.4, "s0": 0.5},
    "n_vehicles": 30,
    "ring_length": 400.0,
    "perturb_speed": 8.0,
    "perturb_position": 2.0,
    "warmup_steps": 301,
    "horizon_steps": 300,
}


def acting(k: int, **changes):
    """The ring with a reaction time of k steps (dt = 0.25 s)."""
    return scenario_from_dict({**ACTING, "sumo": {"action_step_length": 0.25 * k}, **changes}, BUILTINS["sumo-twin"])


def test_the_model_is_the_internal_one_where_it_is_reproduced():
    sc = acting(2)
    assert sc.human_model == "idm-action" and sc.action_steps == 2 and sc.twin
    # SUMO switches to the ballistic step itself: on the Euler flavour the internal humans are not SUMO's
    assert acting(2, flavour="sumo").human_model == "idm" and not acting(2, flavour="sumo").twin
    assert BUILTINS["sumo-twin"].action_steps == 1 and BUILTINS["sumo-twin"].human_model == "idm"


def held_stops(V, k: int, dt: float, offset: int) -> int:
    """How many vehicle-steps of recorded speeds V (steps+1, n) held an acceleration that took the speed below
    zero (a stop within the step); ``offset``: the run's step of V[0]."""
    count = 0
    for t in range(1, V.shape[0] - 1):
        if (offset + t) % k:
            u = V[t] + ((V[t] - V[t - 1]) / dt) * dt
            count += int(np.count_nonzero(u < -sumo_euler.speed_floor(dt)))
    return count


@pytest.mark.parametrize(("k", "controller"), [(2, "none"), (2, "fs"), (3, "pi")])
def test_reproduces_sumo(k, controller, tmp_path):
    sc = acting(k)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, controller, np.array(CONTROLLERS[controller].default_params), d)
    assert res.safe, res.failures
    assert res.agree and res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    V = res.trajectories.sumo[1]
    assert held_stops(V, k, sc.dt, 0) > 0  # the stop within a step ran, in both simulators alike


def test_held_steps_keep_sumos_acceleration():
    """Between decisions the speed changes by the acceleration SUMO re-derives from the rounded speeds, not by
    the IDM's; at decisions it does not (the internal warm-up, where nothing else acts)."""
    sc = acting(2, horizon_steps=1)
    from ringsumo.ring import warmup_rollout

    _, V = warmup_rollout(sc, record=True)
    dt = sc.dt
    held = [t for t in range(1, V.shape[0] - 1) if t % 2]
    same = [np.array_equal(V[t + 1], np.maximum(V[t] + ((V[t] - V[t - 1]) / dt) * dt, 0.0)) for t in held]
    assert np.mean(same) > 0.95  # (the rest: a speed zeroed below SUMO's floor)
    decided = [np.array_equal(V[t + 1] - V[t], V[t] - V[t - 1]) for t in range(2, V.shape[0] - 1, 2)]
    assert np.mean(decided) < 0.5


def test_the_adjoint_agrees_with_the_complex_step():
    sc = acting(2, horizon_steps=200, av_placement="even", n_av=2)
    problem = horizon_problem(sc, "fs")
    assert problem.v_prev is not None  # the horizon starts with accelerations held
    r = check_gradient(problem, np.array(CONTROLLERS["fs"].default_params), "cs")
    assert r.check.relative_error_norm < 1e-10


@pytest.mark.slow
@pytest.mark.parametrize(("k", "controller"), [(3, "pi"), (4, "idm")])
def test_the_adjoint_through_checkpoints(k, controller):
    """Recomputed segments carry the held accelerations: the same gradient as the one stored pass, and both
    the complex step's."""
    sc = acting(k, horizon_steps=400, av_placement="even", n_av=2)
    problem = horizon_problem(sc, controller)
    p = np.array(CONTROLLERS[controller].default_params)
    r = check_gradient(problem, p, "cs")
    assert r.check.relative_error_norm < 1e-10
    seg = loss_and_grad(problem, p, memory_budget_mb=0.05)
    assert seg.segment_steps < problem.steps
    assert np.array_equal(seg.grad, r.grad) and seg.loss == r.loss


def test_the_warmup_hands_over_what_is_held():
    sc = acting(2, horizon_steps=1)
    w = warmup(sc)
    assert w.v_prev is not None and not np.array_equal(w.v_prev, w.v)
    assert warmup(BUILTINS["sumo-twin"].replace(warmup_steps=10)).v_prev is None  # nothing held without it


def test_refused_where_it_does_not_apply():
    with pytest.raises(ConfigError, match="sumo-ballistic"):
        kernels.check_choice((sumo_euler.CODE, ACTION, kernels.LANES))
    assert "action step" in kernels.check_choice((sumo_ballistic.CODE, ACTION, kernels.LANES))
    # (the environments run them: tests/test_envs.py)


def test_the_stability_analysis_refuses_them():
    from ringsumo.linear_stability import analyse

    with pytest.raises(ConfigError, match="sumo.action_step_length"):
        analyse(acting(2), "fs")
