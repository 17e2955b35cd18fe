"""SUMO's Krauss drivers (sigma 0) inside the internal simulator: the same trajectories as SUMO to the bit, an
adjoint that agrees with the complex step through the same kernels, and the choice refused where it does not
apply."""

import numpy as np
import pytest
from conftest import assert_same_flow, flow_over_seeds

from ringsumo import kernels
from ringsumo.dynamics import forward_euler, sumo_euler
from ringsumo.errors import ConfigError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.models.idm import KRAUSS
from ringsumo.optimizer.adjoint import check_gradient
from ringsumo.ring import horizon_problem, run
from ringsumo.scenario import BUILTINS, scenario_from_dict
from ringsumo.sumo import netgen
from ringsumo.sumo.validate import validate

# a crowded ring of unlike drivers started out of equilibrium: within its first seconds humans brake harder
# than their decel (maximumSafeFollowSpeed's emergency branch) and some stop, then the flow settles
HARSH = {
    "sumo": {"human_model": "krauss"},
    "human_variation": {"v0": 0.3, "T": 0.5, "a": 0.4, "b": 0.4, "s0": 0.5},
    "n_vehicles": 36,
    "ring_length": 250.0,
    "perturb_speed": 12.0,
    "perturb_position": 3.0,
    "warmup_steps": 0,
    "horizon_steps": 800,
}


def harsh(**changes):
    return scenario_from_dict({**HARSH, **changes}, BUILTINS["sumo-twin"])


def test_krauss_is_the_internal_model_where_it_is_reproduced():
    sc = harsh()
    assert sc.human_model == "krauss" and sc.twin
    assert harsh(sumo={"human_model": "krauss", "sigma": 0.5}).twin is False  # dawdling: random, not the twin
    assert harsh(flavour="sumo-ballistic").human_model == "idm"  # not reproduced on the ballistic step
    assert harsh(flavour="sumo-ballistic").twin is False
    assert BUILTINS["sumo-twin"].human_model == "idm" and BUILTINS["sumo-twin"].twin


def test_the_harsh_ring_brakes_beyond_decel_and_stops():
    r = run(harsh(), "none")
    hp = r.scenario.human_table()
    decel = (r.v[:-1] - r.v[1:]) / r.scenario.dt
    assert (decel > hp[:, 4] + 1e-3).any()  # the emergency branch ran
    assert (r.v[1:] == 0.0).any()  # and the stop
    assert r.gaps.min() > 0


@pytest.mark.parametrize("controller", ["none", "fs", "pi"])
def test_krauss_reproduces_sumo(controller, tmp_path):
    sc = harsh()
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, controller, np.array(CONTROLLERS[controller].default_params), d)
    assert res.safe, res.failures
    assert res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    assert res.agree is True


@pytest.mark.slow  # (compiles the Krauss adjoint and its complex step, which no other quick test needs)
@pytest.mark.parametrize("controller", ["fs", "linear"])
def test_krauss_adjoint_equals_complex_step(controller):
    sc = harsh(warmup_steps=300, horizon_steps=500)
    problem = horizon_problem(sc, controller)
    p = np.array(CONTROLLERS[controller].default_params, dtype=float)
    g = check_gradient(problem, p, "cs")
    assert np.all(np.isfinite(g.grad)) and np.abs(g.grad).max() > 0
    assert g.check.relative_error_norm < 1e-10, g.check.relative_error


@pytest.mark.parametrize(
    "choice", [(forward_euler.CODE, KRAUSS, kernels.RING), (sumo_euler.CODE, KRAUSS, kernels.ROAD_LANES)]
)
def test_krauss_elsewhere_is_refused_before_compiling(choice):
    with pytest.raises(ConfigError, match="Krauss humans run on the sumo flavour's ring"):
        kernels.rollout[choice]


def test_stability_refuses_krauss_humans(cli, tmp_path):
    r = cli("stability", "--scenario", "sumo-twin", "--set", 'sumo.human_model="krauss"', "--out", str(tmp_path / "s"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "ringsumo stability: error: scenario.sumo.human_model: the stability analysis linearises IDM humans; "
        "this scenario's are krauss (use idm)"
    ]
    assert not (tmp_path / "s").exists()


def noisy(seed: int, **changes):
    return harsh(sumo={"human_model": "krauss", "sigma": 0.5, "seed": seed}, **changes)


def test_dawdling_draws_common_random_numbers_per_seed():
    a, b, c = (run(noisy(s), "none").v for s in (1, 1, 2))
    assert np.array_equal(a, b)  # one seed, one run: the same numbers for every evaluation
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, run(harsh(), "none").v)  # sigma 0.5 dawdles


@pytest.mark.slow  # compiles Krauss's adjoint and its complex forward for this test alone: the slow suite's
def test_dawdling_adjoint_equals_complex_step():
    problem = horizon_problem(noisy(3, warmup_steps=300, horizon_steps=500), "fs")
    g = check_gradient(problem, np.array(CONTROLLERS["fs"].default_params, dtype=float), "cs")
    assert g.check.relative_error_norm < 1e-10, g.check.relative_error


def test_dawdling_speeds_match_sumo_over_seeds(tmp_path):
    # SUMO's Krauss at sigma 0.5 and the internal one, five seeds each: SUMO draws its own numbers, so the runs
    # differ draw by draw; their mean speed and speed spread must agree within the seeds' standard errors
    base = BUILTINS["sumo-twin"]
    dawdling = [{"human_model": "krauss", "sigma": 0.5, "seed": seed} for seed in range(5)]
    R = flow_over_seeds(
        [scenario_from_dict({"sumo": d, "warmup_steps": 1000, "horizon_steps": 1500}, base) for d in dawdling], tmp_path
    )
    assert_same_flow(R)
    # and sigma 0.5 is not sigma 0: the dawdling slows the flow in both
    calm = {"sumo": {"human_model": "krauss"}, "warmup_steps": 1000, "horizon_steps": 1500}
    calm = run(scenario_from_dict(calm, base))
    assert calm.v[1000:].mean() - R[:, 0].mean() > 10 * R[:, 0].std(ddof=1)
