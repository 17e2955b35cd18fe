"""Each flavour's step, hand-computed; equilibrium invariance; the simulator's bookkeeping."""

import numpy as np
import pytest

from ringsumo.dynamics import FLAVOURS, forward_euler, sumo_ballistic, sumo_euler
from ringsumo.models.idm import free_term, idm_sumo
from ringsumo.ring import Horizon, RingSystem, initial_ring_state, initial_state, place_avs
from ringsumo.scenario import BUILTINS


def _step(flavour, x, v, a, dt):
    """A flavour's compiled scalar step, over vehicles."""
    out = np.array([flavour.step(*s, dt) for s in zip(x, v, a, strict=True)])
    return out[:, 0], out[:, 1]


def rollout(system, x0, v0, steps, p=None):
    return Horizon(system, x0, v0, steps).rollout(p)


def test_forward_euler_step_and_floor():
    x1, v1 = _step(forward_euler, [10.0, 0.0], [2.0, 1.0], [1.0, -8.0], 0.25)
    np.testing.assert_array_equal(x1, [10.5, 0.25])  # old speed moves the car
    np.testing.assert_array_equal(v1, [2.25, 0.0])  # a = -v/dt where the speed would go negative


def test_sumo_step_uses_new_speed_and_zeroes_tiny_speeds():
    x1, v1 = _step(sumo_euler, [10.0, 0.0, 0.0], [2.0, 1.0, 1e-5], [1.0, -8.0, 0.0], 0.25)
    np.testing.assert_array_equal(v1, [2.25, 0.0, 0.0])  # 1e-5 < 0.1 * NUMERICAL_EPS * dt
    np.testing.assert_array_equal(x1, [10.0 + 0.25 * 2.25, 0.0, 0.0])


def test_ballistic_step_averages_speeds():
    x1, v1 = _step(sumo_ballistic, [10.0], [2.0], [1.0], 0.25)
    assert v1[0] == 2.25 and x1[0] == pytest.approx(10.0 + 0.25 * (2.0 + 2.25) / 2, abs=1e-15)


@pytest.mark.parametrize("flavour", list(FLAVOURS))
@pytest.mark.parametrize("controller", ["none", "fs", "linear", "idm"])
def test_unperturbed_ring_stays_in_equilibrium(flavour, controller):
    sc = BUILTINS["paper"].replace(
        flavour=flavour, perturb_position=0.0, perturb_speed=0.0, stale_initial_headway=False
    )
    x0, v0 = initial_state(sc)
    system = RingSystem.from_scenario(sc)
    X, V = rollout(system, x0, v0, 2000)
    assert np.abs(V - 15.0).max() < 1e-9
    G = system.gaps(X)
    assert np.abs(G - (sc.spacing - sc.vehicle_length)).max() < 1e-9
    if controller == "idm":  # the IDM controller with the humans' parameters is itself in equilibrium
        s2 = RingSystem.from_scenario(sc, "idm", [5])
        X, V = rollout(s2, x0, v0, 2000, np.array([33.33, 1.2, 2.0, 1.1, 1.5]))
        assert np.abs(V - 15.0).max() < 1e-9


def test_positions_rebased_but_gaps_continuous():
    sc = BUILTINS["paper"].replace(perturb_position=0.0, perturb_speed=0.0)
    system = RingSystem.from_scenario(sc)
    x0, v0 = initial_state(sc)
    X, V = rollout(system, x0, v0, 400)  # 400 * 0.25 * 15 = 1500 m: more than a lap
    assert X.max() < 2 * sc.length + 1
    assert np.all(X[:, -1] < sc.length + 15.0)
    assert np.abs(system.gaps(X) - (sc.spacing - 2.0)).max() < 1e-9


def test_overtaking_shows_as_negative_gap():
    sc = BUILTINS["paper"]
    system = RingSystem.from_scenario(sc)
    x, _ = initial_state(sc)
    x = x.copy()
    x[5] = x[4] + 1.0  # vehicle 5 ahead of its leader
    assert system.gaps(x)[5] < 0


def test_av_placement_rules():
    sc = BUILTINS["paper"]
    v = np.full(41, 10.0)
    v[[3, 4, 17, 18]] = 0.0
    assert place_avs(sc, v).tolist() == [18]
    assert place_avs(sc.replace(av_placement="even", n_av=4), v).tolist() == [0, 10, 20, 31]
    r = place_avs(sc.replace(av_placement="random", n_av=5, av_seed=3), v)
    assert len(set(r.tolist())) == 5 and r.tolist() == sorted(r.tolist())
    assert place_avs(sc.replace(av_placement="indices", av_indices=(7, 2)), v).tolist() == [2, 7]


def test_sumo_flavour_anticipates_rearmost_vehicle_of_next_lane():
    # two lanes of 500 m. Ring positions 700, 530 (stopped), 470, 440, 100: vehicles 0, 1 on the second lane.
    # SUMO brakes vehicle 3 for vehicle 1 too (MSVehicle::planMoveInternal looks at the next lane's last car)
    sc = BUILTINS["sumo-twin"].replace(n_vehicles=5, ring_length=1000.0, v_eq=None, perturb_position=0.0)
    system = RingSystem.from_scenario(sc)
    assert system.geometry.lane_length[0] == 500.0
    x = np.array([200.0, 30.0, 470.0, 440.0, 100.0])  # lane positions
    v = np.array([20.0, 0.0, 20.0, 20.0, 20.0])
    g = system.gaps(x)
    np.testing.assert_allclose(g, [398.0, 168.0, 58.0, 28.0, 338.0], atol=1e-9)
    a = system.accel(x, v)
    h = sc.human
    leader_only = [
        idm_sumo(g[i], v[i], v[i - 1], h.v0, h.T, h.s0, h.a, h.b, free_term(v[i], h.v0, h.delta)) for i in range(5)
    ]
    assert a[3] < leader_only[3] - 0.1  # vehicle 3 reacts to vehicle 1, 88 m ahead and stopped
    assert a[2] == leader_only[2]  # vehicle 2's leader is that car already
    assert RingSystem.from_scenario(sc.replace(flavour="forward-euler")).geometry.edges == 0


def test_lane_positions_wrap_and_map_to_the_ring():
    from ringsumo import lanes

    sc = BUILTINS["sumo-twin"].replace(warmup_steps=2000, horizon_steps=1)
    system = RingSystem.from_scenario(sc)
    x0, v0 = initial_state(sc)
    lane = system.geometry.lane_length[0]
    assert x0.max() <= lane
    X, V = rollout(system, x0, v0, 400)
    assert X.max() <= lane and X.min() >= 0
    R = system.ring_positions(X)
    ring0 = initial_ring_state(sc)[0] % sc.length
    np.testing.assert_allclose(R[0], ring0, atol=1e-9)
    moved = np.mod(R[-1] - R[0], sc.length)
    np.testing.assert_allclose(moved, np.mod(sc.dt * V[1:].sum(axis=0), sc.length), atol=1e-6)
    _, p = lanes.ring_to_lanes(ring0, sc.length, 2)
    np.testing.assert_array_equal(p, x0)


def test_overtaking_on_lanes_shows_as_negative_gap():
    sc = BUILTINS["sumo-twin"].replace(n_vehicles=5, ring_length=1000.0, v_eq=None, perturb_position=0.0)
    system = RingSystem.from_scenario(sc)
    x = np.array([200.0, 30.0, 470.0, 471.0, 100.0])  # vehicle 3 is 1 m past its leader, vehicle 2
    assert system.gaps(x)[3] == pytest.approx(-3.0)
