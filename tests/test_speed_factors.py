"""SUMO's desired-speed factors (the [sumo] table's speed_dev) inside the internal simulator: its humans draw their
own factors from SUMO's distribution, seeded by the [sumo] seed (Scenario.speed_factors); handed SUMO's own
draws, they drive as SUMO's humans to the bit; with their own, the flow agrees with SUMO's over seeds."""

import dataclasses

import numpy as np
from conftest import assert_same_flow, flow_over_seeds

from ringsumo.calibration import calibrated_scenario
from ringsumo.optimizer.calibration import CalibrationProblem, Observed, calibrate
from ringsumo.ring import horizon_problem, run, warmup_rollout
from ringsumo.scenario import BUILTINS, scenario_from_dict
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing

TWIN = BUILTINS["sumo-twin"]


def spread(seed: int, dev: float = 0.1, **changes):
    return scenario_from_dict({"sumo": {"speed_dev": dev, "seed": seed}, **changes}, TWIN)


def sumo_factors_and_run(sc, files_dir, steps: int):
    """SUMO's speed factor of every vehicle (drawn at insertion) and its states 0 (after insertion) .. steps."""
    n = sc.n_vehicles
    X, V = np.zeros((steps + 1, n)), np.zeros((steps + 1, n))
    with SumoRing(sc, files_dir) as ring:
        ls = ring.ls
        for t in range(steps + 1):
            ls.simulationStep()  # (the first inserts every vehicle)
            X[t], V[t] = ring.read()
        factors = np.array([ls.vehicle.getSpeedFactor(vid) for vid in ring.ids])
    return factors, X, V


def test_without_speed_dev_every_factor_is_one():
    assert np.array_equal(TWIN.speed_factors, np.ones(TWIN.n_vehicles))
    assert np.array_equal(TWIN.internal_human_table(), TWIN.human_table())


def test_a_seed_names_one_draw():
    a, b, c = (spread(s).speed_factors for s in (1, 1, 2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    sc = spread(1)
    assert np.array_equal(sc.internal_human_table()[:, 0], sc.human.v0 * a)  # the desired speeds, nothing else
    assert np.array_equal(sc.internal_human_table()[:, 1:], sc.human_table()[:, 1:])
    assert not horizon_problem(sc).system.humans[0, :, 0].tolist() == sc.human_table()[:, 0].tolist()


def test_the_factors_are_drawn_from_sumos_distribution(tmp_path):
    """SUMO's draws at insertion (libsumo's getSpeedFactor) and the internal ones over five seeds, 205 each: the
    same mean and spread within what 205 draws allow (4 standard errors), both of the distribution speed_dev names."""
    own, sumo = [], []
    for seed in range(5):
        sc = spread(seed, warmup_steps=0, horizon_steps=1)
        d = netgen.write_scenario_files(sc, tmp_path / str(seed))["sumocfg"].parent
        sumo.append(sumo_factors_and_run(sc, d, 0)[0])
        own.append(sc.speed_factors)
    own, sumo = np.concatenate(own), np.concatenate(sumo)
    assert len(set(sumo)) > 150  # SUMO did draw (different factors)
    assert np.array_equal(np.round(sumo, 4), sumo) and np.array_equal(np.round(own, 4), own)  # four decimals
    n = own.size
    assert abs(own.mean() - sumo.mean()) <= 4 * np.sqrt(own.var(ddof=1) / n + sumo.var(ddof=1) / n)
    for sample in (own, sumo):
        assert abs(sample.mean() - 1.0) <= 4 * 0.1 / np.sqrt(n)
        assert abs(sample.std(ddof=1) / 0.1 - 1.0) <= 4 / np.sqrt(2 * (n - 1))


def test_with_sumos_own_factors_the_internal_humans_are_sumos(tmp_path):
    """The factor enters exactly as in SUMO (desired speed f v0): handed SUMO's draws as each vehicle's v0, the
    internal simulator (the `sumo` flavour's IDM) gives SUMO's run to the bit."""
    steps = 1500
    sc = spread(7, warmup_steps=0, horizon_steps=steps)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    factors, X, V = sumo_factors_and_run(sc, d, steps)
    v0 = tuple(float(sc.human.v0 * f) for f in factors)
    theirs = sc.replace(
        sumo=dataclasses.replace(sc.sumo, speed_dev=0.0), human_per_vehicle=(("v0", v0),), warmup_steps=steps
    )
    Xi, Vi = warmup_rollout(theirs, record=True)
    assert np.array_equal(Xi, X) and np.array_equal(Vi, V)
    assert np.ptp(V[-1]) > 0  # (and the drivers do differ)


def test_speed_dev_speeds_match_sumo_over_seeds(tmp_path):
    # five seeds each: the two simulators' draws differ, so the runs differ seed by seed; their mean speed and
    # speed spread must agree within the seeds' standard errors. (At speed_dev 0.2 a draw decides whether the
    # wave survives, and five seeds do not pin the spread: SUMO's seeds 0-4 happen to keep it below 0.25 m/s;
    # over 30 seeds the internal runs with SUMO's draws and with their own average 0.78 and 0.83 m/s.)
    assert_same_flow(
        flow_over_seeds([spread(seed, 0.1, warmup_steps=1000, horizon_steps=1500) for seed in range(5)], tmp_path)
    )


def test_a_per_vehicle_calibration_of_v0_draws_no_factor_twice():
    """Fitted per vehicle, v0 is each driver's desired speed, its factor in it: the calibrated scenario draws none
    (ringsumo.calibration.calibrated_scenario), so the internal drivers are the fitted ones as they are."""
    sc = spread(3, warmup_steps=600, horizon_steps=400)
    r = run(sc, "none")
    obs = Observed.from_positions(r.ring_x, r.v, sc.dt, sc.vehicle_length, sc.length)
    problem = CalibrationProblem(
        obs, r.system.flavour.CODE, r.system.form, sc.human_table(), fit=("v0",), per_vehicle=True, vehicles=[1, 2]
    )
    res = calibrate(problem, "local")
    assert not np.array_equal(res.humans[[1, 2], 0], sc.human_table()[[1, 2], 0])  # the fit moved them
    cal = calibrated_scenario(sc, res)
    assert cal.sumo.speed_dev == 0.0 and sc.sumo.speed_dev == 0.1
    assert np.array_equal(cal.internal_human_table()[:, 0], res.humans[:, 0])
