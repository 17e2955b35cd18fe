"""SUMO's EIDM drivers inside the internal simulator (ringsumo.models.eidm). With their random terms off: the
compiled model is the pure-Python reference tests/eidm_reference.py to the bit (which tests/test_eidm_reference.py
pins to libsumo), the internal simulator is SUMO to the bit with AVs driving among them, what the drivers remember
carries from the warm-up into the horizon, and what does not run them says so in one line. With SUMO's default
random terms: common random numbers per seed, and the flow SUMO's in distribution over seeds."""

import numpy as np
import pytest
from conftest import assert_same_flow, flow_over_seeds
from eidm_reference import Ring, VType, run
from test_eidm_reference import DENSE, DETERMINISTIC, SPARSE, TWIN

from ringsumo import kernels
from ringsumo.dynamics import forward_euler, sumo_euler
from ringsumo.envs import RingEnv
from ringsumo.errors import ConfigError
from ringsumo.lanes import ring_to_lanes
from ringsumo.models import eidm
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.models.idm import EIDM
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.global_search import global_optimize
from ringsumo.optimizer.optimize import evaluate_loss
from ringsumo.ring import Horizon, RingSystem, horizon_problem, initial_ring_state, warmup_rollout
from ringsumo.scenario import scenario_from_dict
from ringsumo.sumo import netgen
from ringsumo.sumo.validate import validate

# (scenario changes, steps, step method): the reference's cases of tests/test_eidm_reference.py, shorter
CASES = {
    "sumo-twin": ({}, 600, "euler"),
    "dense": (DENSE, 2000, "euler"),  # stop-and-go: stops, drive-offs, held starts, stop lines evaluated again
    "dense-ballistic": ({**DENSE, "flavour": "sumo-ballistic"}, 2000, "ballistic"),
    "sparse": (SPARSE, 1500, "euler"),  # an empty lane: the look-ahead meets a back only, or its own lane again
}
# the ballistic step's EIDM kernels compile for the slow suite only, which runs that step's libsumo runs in full
# (tests/test_eidm_reference.py): the quick suite runs the Euler step
BALLISTIC = pytest.mark.slow


def scenario(changes=None, warmup=0, horizon=10, sumo=None):
    sumo = {**DETERMINISTIC, **(sumo or {})}
    return scenario_from_dict({"sumo": sumo, "warmup_steps": warmup, "horizon_steps": horizon, **(changes or {})}, TWIN)


def reference(sc, steps, method):
    """The reference's run of the scenario's humans from their insertion (the lanes SUMO's routes give)."""
    x, v = initial_ring_state(sc)
    lanes, pos = ring_to_lanes(x, sc.length, sc.sumo_edges)
    h = sc.human
    vtype = VType(h.a, h.b, 1.0e4, h.T, h.s0, h.delta, sc.vehicle_length, h.v0)
    return run(vtype, Ring(sc.length / sc.sumo_edges, sc.dt, method), lanes, pos, v, steps)


@pytest.mark.parametrize("case", [pytest.param(c, marks=BALLISTIC) if "ballistic" in c else c for c in CASES])
def test_the_internal_eidm_is_the_reference_to_the_bit(case):
    changes, steps, method = CASES[case]
    sc = scenario(changes, warmup=steps)
    assert sc.human_model == "eidm" and sc.twin
    X, V, memory = warmup_rollout(sc, record=True, memory=True)
    ref = reference(sc, steps, method)
    assert np.array_equal(X, ref.positions) and np.array_equal(V, ref.speeds)
    assert np.array_equal(memory[:, eidm.LANE], ref.lanes[-1])  # the lanes it keeps are SUMO's edges
    if case.startswith("dense"):  # the stop-and-go ran: stops and drive-offs
        assert ((V[:-1] == 0.0) & (V[1:] > 0.0)).any()


def test_the_memory_carries_from_the_warmup_into_the_horizon():
    """A horizon started from the warm-up's end and what its humans remember is the one run through, to the bit;
    started as if the humans had just been inserted there, it is not (EIDM remembers)."""
    sc = scenario(DENSE, warmup=1200, horizon=800)
    X, V = warmup_rollout(scenario(DENSE, warmup=2000), record=True)
    Xw, Vw, memory = warmup_rollout(sc, record=True, memory=True)
    system = RingSystem.from_scenario(sc)
    Xh, Vh = Horizon(system, Xw[-1], Vw[-1], 800, t0=1200, memory=memory).rollout()
    assert np.array_equal(Xh, X[1200:]) and np.array_equal(Vh, V[1200:])
    fresh = Horizon(system, Xw[-1], Vw[-1], 800, t0=1200).rollout()[1]
    assert not np.array_equal(fresh, V[1200:])


@pytest.mark.parametrize(
    ("changes", "controller"),
    [({}, "fs"), (DENSE, "pi"), pytest.param({**DENSE, "flavour": "sumo-ballistic"}, "pi", marks=BALLISTIC)],
)
def test_the_internal_eidm_reproduces_sumo_with_avs(changes, controller, tmp_path):
    sc = scenario(changes, warmup=800, horizon=1200)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, controller, np.array(CONTROLLERS[controller].default_params), d)
    assert res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    assert res.agree is True


def test_eidm_is_the_internal_model_only_where_it_is_reproduced():
    assert scenario().human_model == "eidm" and scenario().twin
    assert scenario({"flavour": "sumo-ballistic"}).human_model == "eidm"
    noisy = scenario(sumo={"eidm_sigma_gap": 0.1})  # SUMO draws: the internal EIDM draws its own, no twin
    assert noisy.human_model == "eidm" and not noisy.twin and noisy.eidm_noise == (0.0, 0.1, 0.0)
    assert scenario().eidm_noise == (0.0, 0.0, 0.0)
    for changes in ({"flavour": "forward-euler"}, {"sumo_edges": 4}, {"sumo": {**DETERMINISTIC, "speed_dev": 0.1}}):
        sc = scenario_from_dict({"warmup_steps": 0, "horizon_steps": 10, "sumo": DETERMINISTIC, **changes}, TWIN)
        assert sc.human_model == "idm" and not sc.twin
    different = scenario({"human": {"a": 1.0}})  # other drivers than the twin's: reproduced, a twin all the same
    assert different.human_model == "eidm" and different.twin


@pytest.mark.parametrize("choice", [(forward_euler.CODE, EIDM, kernels.RING), (sumo_euler.CODE, EIDM, kernels.ROAD)])
def test_eidm_elsewhere_is_refused_before_compiling(choice):
    with pytest.raises(ConfigError, match="EIDM humans run on the sumo flavours' ring"):
        kernels.rollout[choice]


def test_what_does_not_run_eidm_humans_says_so():
    problem = horizon_problem(scenario(warmup=100, horizon=100), "fs")
    p = np.array(CONTROLLERS["fs"].default_params)
    with pytest.raises(ConfigError, match="scenario.sumo.human_model: the adjoint does not run EIDM humans"):
        loss_and_grad(problem, p)
    with pytest.raises(ConfigError, match="EIDM humans run in real numbers only"):
        problem.rollout(p + 1e-20j)
    with pytest.raises(ConfigError, match="the environments do not run EIDM humans"):
        RingEnv(scenario(warmup=100, horizon=100))
    with pytest.raises(ConfigError, match="cut-ins and EIDM humans do not combine"):
        scenario({"cut_ins": 1})


@pytest.mark.slow  # (compiles the EIDM loss, which no other quick test needs)
def test_the_global_search_runs_eidm_humans_without_a_polish():
    problem = horizon_problem(scenario(warmup=400, horizon=400), "fs")
    r = global_optimize(problem, budget=16, popsize=8, seed=0)
    assert r.n_rollouts == 16 and r.n_gradients == 0
    assert r.message.endswith("(the adjoint does not run EIDM humans: no polish)")
    assert r.objective == evaluate_loss(problem, r.params).loss  # the population's best, as it is


def test_optimize_refuses_the_adjoint_on_eidm_humans_in_one_line(cli, tmp_path):
    r = cli(
        "optimize",
        "--scenario",
        "sumo-twin",
        *("--set", 'sumo.human_model="eidm"', "--set", "sumo.eidm_sigma_leader=0"),
        *("--set", "sumo.eidm_sigma_gap=0", "--set", "sumo.eidm_sigma_error=0"),
        *("--set", "warmup_steps=100", "--set", "horizon_steps=100", "--controller", "fs"),
        *("--method", "local", "--out", str(tmp_path / "o")),
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("ringsumo optimize: error: scenario.sumo.human_model: the adjoint does not run EIDM")
    assert not (tmp_path / "o").exists()


def noisy(seed: int, **changes):
    """SUMO's EIDM as it ships (its default sigmas: leader 0.02, gap 0.1, error 0.04), seed ``seed``."""
    return scenario_from_dict({"sumo": {"human_model": "eidm", "seed": seed}, **changes}, TWIN)


def test_the_noisy_eidm_draws_common_random_numbers_per_seed():
    sc = noisy(1, warmup_steps=1500, horizon_steps=1)
    assert sc.human_model == "eidm" and sc.eidm_noise == (0.02, 0.1, 0.04) and not sc.twin
    a, b, c = (warmup_rollout(noisy(s, warmup_steps=1500, horizon_steps=1), record=True)[1] for s in (1, 1, 2))
    assert np.array_equal(a, b)  # one seed, one run: the same numbers for every evaluation
    assert not np.array_equal(a, c)
    quiet = warmup_rollout(scenario(warmup=1500), record=True)[1]  # the sigmas 0: SUMO's deterministic EIDM
    assert not np.array_equal(a, quiet)


# FollowerStopper near its sumo-twin optimum (robust_training.py's (a), rounded): it damps the wave clearly
FS_TWIN = (1.39, 0.40, 0.65, 3.05, 3.0, 5.77, 15.0, 0.65)


@pytest.mark.slow  # ten validations of 6,000 steps each: some 12 s of one process
def test_the_noisy_eidm_agrees_with_sumos_with_an_av_among_them(tmp_path):
    """The same with FollowerStopper driving among the noisy humans, five seeds, after a warm-up long enough for
    the wave: the flow with the AV, and the AV's gain over no control on the same seeds, agree between the
    simulators within the seeds' standard errors, and the gain is clear in both."""
    seeds = [noisy(seed, warmup_steps=4000, horizon_steps=2000) for seed in range(5)]
    fs = flow_over_seeds(seeds, tmp_path, "fs", FS_TWIN)
    assert_same_flow(fs)
    none = flow_over_seeds(seeds, tmp_path)
    gain = fs[:, :2] - none[:, :2]  # (internal, SUMO) per seed [m/s]
    se = np.sqrt(gain.var(axis=0, ddof=1).sum() / 5)
    assert abs(gain[:, 0].mean() - gain[:, 1].mean()) <= 4 * se, gain
    assert np.all(gain.mean(axis=0) > 4 * gain.std(axis=0, ddof=1) / np.sqrt(5)), gain


def test_the_noisy_eidm_agrees_with_sumos_over_seeds(tmp_path):
    """SUMO's noisy EIDM and the internal one, five seeds each: SUMO draws its own numbers, so the runs differ seed
    by seed; their mean speed and speed spread agree within the seeds' standard errors. The noise matters: the
    deterministic EIDM's flow is faster than either by many of them."""
    R = flow_over_seeds([noisy(seed, warmup_steps=1000, horizon_steps=1500) for seed in range(5)], tmp_path)
    assert_same_flow(R)
    quiet = warmup_rollout(scenario(warmup=2500), record=True)[1][1000:].mean()  # the same horizon's states
    for col in (0, 1):
        assert quiet - R[:, col].mean() > 4 * R[:, col].std(ddof=1) / np.sqrt(5), (quiet, R[:, col])
