"""The open road: a leader on a prescribed profile, followers from equilibrium, in both simulators."""

import json

import numpy as np
import pytest

from ringsumo.errors import ConfigError
from ringsumo.metrics import platoon
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.loss import objective
from ringsumo.ring import Horizon, RingSystem, horizon_problem, place_avs, rollout, run
from ringsumo.scenario import BUILTINS, load_scenario

SHORT = {"horizon_steps": 480, "leader_cruise_s": 20.0}  # one slow-down within 120 s


def _complex_step(problem, p, h=1e-30):
    """dF/dp by complex step: the very kernels, compiled for complex numbers, rolled out once per parameter."""
    cs = np.zeros(len(p))
    for j in range(len(p)):
        pc = p.astype(complex)
        pc[j] += 1j * h
        X, V = rollout(problem, pc)
        cs[j] = objective(V, problem.system.gaps(X)).imag / h
    return cs


def _road(**changes):
    return BUILTINS["road"].replace(**{**SHORT, **changes})


def test_builtin_road_is_a_platoon_behind_a_stop_and_go_leader():
    sc = BUILTINS["road"]
    assert sc.n_vehicles == 41 and sc.v_eq == 15.0 and sc.flavour == "sumo" and sc.is_road
    v = sc.leader_speeds()
    assert v.shape == (sc.horizon_steps + 1,) and v[0] == 15.0
    # a few stop-and-go cycles: slow-downs to the low speed and back, within the horizon
    low = np.flatnonzero(np.diff((v <= sc.leader_low_speed + 1e-9).astype(int)) == 1)
    assert 2 <= len(low) <= 5 and v.min() == sc.leader_low_speed and v.max() == 15.0
    # followers start at the IDM equilibrium spacing behind the leader, at v_eq
    r = run(sc.replace(horizon_steps=1), "none")
    gap = r.gaps[0, 1:]
    assert np.allclose(gap, sc.human.equilibrium_gap(15.0), rtol=1e-12)
    # the road is long enough: the leader never reaches its end
    assert run(sc, "none").x[-1, 0] < sc.length - 150.0


def test_av_placement_on_a_road_never_takes_the_leader():
    sc = BUILTINS["road"]
    assert list(place_avs(sc, None)) == [21]  # the middle of the platoon
    assert 0 not in place_avs(sc.replace(n_av=3), None)
    assert 0 not in place_avs(sc.replace(n_av=40, av_placement="random"), None)
    with pytest.raises(ConfigError, match="av_indices"):
        sc.replace(av_placement="indices", av_indices=(0, 5))


def test_road_too_short_is_refused_with_the_length_needed():
    with pytest.raises(ConfigError, match=r"scenario.road_length: must be >= \d+"):
        BUILTINS["road"].replace(road_length=2000.0)
    ok = BUILTINS["road"].replace(road_length=6000.0)
    assert ok.length == 6000.0


@pytest.mark.parametrize(
    "rows, message",
    [
        ("t,v\n0,15\n", "line 1: the header"),
        ("time_s,speed_mps\n0,15\n10,abc\n", "line 3: expected two numbers"),
        ("time_s,speed_mps\n0,15\n10,12\n5,10\n", "line 4: times must increase"),
        ("time_s,speed_mps\n0,15\n10,-1\n", "line 3: speed must be >= 0"),
        ("time_s,speed_mps\n1,15\n", "line 2: the first time must be 0"),
        ("time_s,speed_mps\n0,15,3\n", "line 2: expected two numbers"),
        ("time_s,speed_mps\n0,15\n10,80\n", "must not exceed lane_speed"),
    ],
)
def test_bad_csv_profile_is_a_one_line_error(cli, tmp_path, rows, message):
    f = tmp_path / "lead.csv"
    f.write_text(rows)
    p = cli("simulate", "--scenario", "road", "--set", f'leader_profile="{f}"', "--out", tmp_path / "o")
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "leader_profile" in lines[0] and message in lines[0], lines[0]
    assert not (tmp_path / "o").exists()


def test_csv_profile_drives_the_leader(tmp_path):
    f = tmp_path / "lead.csv"
    f.write_text("time_s,speed_mps\n0,15\n20,15\n30,5\n60,5\n80,15\n")
    toml = tmp_path / "mine.toml"
    toml.write_text('base = "road"\nleader_profile = "lead.csv"\nhorizon_steps = 400\n')  # relative to the TOML
    sc = load_scenario(str(toml))
    v = sc.leader_speeds()
    t = np.arange(401) * 0.25
    assert np.array_equal(v, np.interp(t, [0, 20, 30, 60, 80], [15, 15, 5, 5, 15]))
    r = run(sc, "fs")
    # the leader follows the profile to rounding (its command v + dt a, as SUMO is handed it)
    assert np.max(np.abs(r.v[:, 0] - v)) < 1e-12
    assert r.gaps[:, 1:].min() > 0


# the road built-in's flavour in the quick suite; the other two compile kernels of their own (a choice each, real
# and complex) that nothing else in the quick suite runs, so they carry the slow mark
@pytest.mark.parametrize(
    "flavour",
    [
        pytest.param("forward-euler", marks=pytest.mark.slow),
        "sumo",
        pytest.param("sumo-ballistic", marks=pytest.mark.slow),
    ],
)
@pytest.mark.parametrize("controller", ["fs", "pi"])
def test_road_adjoint_matches_complex_step(flavour, controller):
    sc = _road(flavour=flavour, horizon_steps=240, leader_cruise_s=5.0)
    problem = horizon_problem(sc, controller)
    p = np.array(CONTROLLERS[controller].x0) * 1.013
    g = loss_and_grad(problem, p)
    cs = _complex_step(problem, p)
    assert np.any(cs != 0)
    np.testing.assert_allclose(g.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())


def test_road_batches_equal_single_runs():
    sc = _road()
    problem = horizon_problem(sc, "pi")
    P = np.array([CONTROLLERS["pi"].x0, np.array(CONTROLLERS["pi"].x0) * 1.05])
    Xb, Vb = rollout(problem, P)
    for b in range(2):
        X, V = rollout(problem, P[b])
        assert np.array_equal(Xb[:, b], X) and np.array_equal(Vb[:, b], V)
    system = RingSystem.batch([sc, sc.replace(human_variation=(("T", 0.1),))], "none")
    x0, v0 = problem.x0, problem.v0
    Xs, _ = Horizon(system, np.stack([x0, x0]), np.stack([v0, v0]), 50).rollout()
    X1, _ = Horizon(RingSystem.from_scenario(sc), x0, v0, 50).rollout()
    assert np.array_equal(Xs[:, 0], X1)


def test_platoon_metrics():
    V = np.array([[10.0, 10.0, 10.0], [12.0, 9.0, 8.0], [10.0, 11.0, 13.0]])
    G = np.array([[1e6, 20.0, 20.0], [1e6, 17.0, 21.0], [1e6, 18.0, 16.0]])
    m = platoon(V, G)
    assert m["amplification"] == pytest.approx(V[:, 2].std() / V[:, 0].std())
    assert m["min_gap"] == 16.0  # the leader's "no one ahead" is not a gap
    # closing speeds: 1 at state 2 (vehicle 2 on 1: 13 - 11 = 2 -> 16/2 = 8 s); vehicle 1 on 0 at state 2: 1 -> 18
    assert m["min_ttc_s"] == pytest.approx(8.0)


@pytest.mark.parametrize("controller", ["fs", "pi", "none"])
def test_validate_road_agrees_with_sumo_to_the_bit(cli, tmp_path, controller):
    out = tmp_path / controller
    p = cli(
        "validate", "--scenario", "road", "--controller", controller, "--set", "horizon_steps=480",
        "--set", "leader_cruise_s=20", "--no-figures", "--out", out,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["max_position_diff_m"] == 0.0 and res["max_speed_diff_mps"] == 0.0
    assert res["safe"] and res["agree"] and res["collisions"] == 0
    assert res["internal"]["platoon"] == res["sumo"]["platoon"]
    assert res["internal"]["platoon"]["min_gap"] > 0


def test_netgen_writes_a_straight_road_of_the_scenarios_length(tmp_path):
    import sumolib

    from ringsumo.sumo import netgen

    sc = _road()
    files = netgen.write_scenario_files(sc, tmp_path)
    net = sumolib.net.readNet(str(files["net"]))
    lanes = [lane for e in net.getEdges() for lane in e.getLanes()]
    assert len(lanes) == 1 and lanes[0].getLength() == sc.length
    (x0, y0), (x1, y1) = lanes[0].getShape()[0], lanes[0].getShape()[-1]
    assert y0 == y1 and x1 - x0 == pytest.approx(sc.length)


def test_road_through_the_python_api_and_a_sweep(tmp_path):
    import ringsumo
    from ringsumo.sweep import run_sweep

    sc = ringsumo.load_scenario("road", horizon_steps=240, leader_cruise_s=5.0)
    r = ringsumo.simulate(sc, "pi")
    assert r.collisions == 0 and r.v.shape == (241, 41)
    g = ringsumo.gradient(sc, "pi")
    assert np.all(np.isfinite(g.grad)) and g.param_names[0] == "U"
    f = tmp_path / "road.toml"
    f.write_text(
        '[sweep]\nscenario = "road"\ncontrollers = ["fs", "pi"]\nn_av = [1, 2]\nmode = "evaluate"\nworkers = 1\n'
        f"[sweep.params]\nfs = {list(CONTROLLERS['fs'].default_params)}\n"
        f"pi = {list(CONTROLLERS['pi'].default_params)}\n"
        "[sweep.grid]\nhorizon_steps = [240]\n"
    )
    summary = run_sweep(f, tmp_path / "s")
    assert summary["ok"] == 4 and not summary["failed"]


def test_per_av_parameters_on_the_road_match_complex_step():
    sc = _road(n_av=2, av_policy="per-av", horizon_steps=200, leader_cruise_s=5.0)
    problem = horizon_problem(sc, "pi")
    assert problem.spec.param_names[0] == "U@11" and problem.spec.n_params == 16
    p = np.tile(np.array(CONTROLLERS["pi"].x0), 2) * np.linspace(0.99, 1.02, 16)
    p[7] = p[15] = 1.0  # gentle gains, away from the acceleration clamp's kinks
    g = loss_and_grad(problem, p)
    cs = _complex_step(problem, p)
    np.testing.assert_allclose(g.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())
    # each AV's parameters act on their own AV: the two halves of the gradient differ
    assert not np.allclose(g.grad[:8], g.grad[8:])


def test_road_too_short_on_the_command_line_is_one_line(cli, tmp_path):
    p = cli("simulate", "--scenario", "road", "--set", "road_length=1500", "--out", tmp_path / "o")
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "scenario.road_length: must be >=" in lines[0] and "for this run" in lines[0]
    assert not (tmp_path / "o").exists()
