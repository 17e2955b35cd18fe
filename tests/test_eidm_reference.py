"""SUMO 1.28's EIDM with its random terms off (sigmaleader = sigmagap = sigmaerror = 0) is the pure-Python
reference tests/eidm_reference.py to the bit: every vehicle's lane, lane position and speed at every step of real
libsumo runs, from SUMO's state after insertion on; and so is the internal simulator's EIDM (ringsumo.models.eidm).
On the sumo-twin ring, on a dense ring in stop-and-go (stops, drive-offs after long waits, the stop lines evaluated
again: docs/notes/eidm.md §8) under the Euler and the ballistic step, and on a sparse ring, where a lane is empty
and the look-ahead meets a vehicle's back only or its own lane again (§5.4)."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from eidm_reference import STARTUP_WAIT_MS, Ring, Trajectory, VType, run

from ringsumo.ring import warmup_rollout
from ringsumo.scenario import BUILTINS, Scenario, scenario_from_dict
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing

DETERMINISTIC = {"human_model": "eidm", "eidm_sigma_leader": 0.0, "eidm_sigma_gap": 0.0, "eidm_sigma_error": 0.0}
TWIN = BUILTINS["sumo-twin"]
# twice sumo-twin's cars on its ring: from the equilibrium (6.2 m/s) and one car 5 m/s slower, the wave grows
# into stop-and-go within a few hundred steps, and cars stand for seconds
DENSE = {"n_vehicles": 80, "ring_length": TWIN.length, "perturb_speed": -5.0}
SPARSE = {"n_vehicles": 2, "ring_length": TWIN.length, "perturb_position": 100.0, "perturb_speed": -20.0}
CASES: dict[str, tuple[dict, int, str]] = {  # (scenario changes, steps, step method)
    "sumo-twin": ({}, 1500, "euler"),
    "dense": (DENSE, 4000, "euler"),
    "dense-ballistic": ({**DENSE, "flavour": "sumo-ballistic"}, 4000, "ballistic"),
    "sparse": (SPARSE, 3000, "euler"),
}
# VType field: the vType attribute SUMO reads it from (absent: SUMO's default, VType's)
ATTRIBUTES = {
    "accel": "accel",
    "decel": "decel",
    "emergency_decel": "emergencyDecel",
    "tau": "tau",
    "min_gap": "minGap",
    "delta": "delta",
    "length": "length",
    "max_speed": "maxSpeed",
    "treaction": "treaction",
    "tpreview": "tpreview",
    "ccoolness": "ccoolness",
    "jerkmax": "jerkmax",
    "epsilonacc": "epsilonacc",
    "taccmax": "taccmax",
    "mflatness": "Mflatness",
    "mbegin": "Mbegin",
}


def scenario(changes: dict, steps: int) -> Scenario:
    return scenario_from_dict({"sumo": DETERMINISTIC, "warmup_steps": 0, "horizon_steps": steps, **changes}, TWIN)


def vtype_of(routes, sc: Scenario) -> VType:
    """The reference's vType from the one the project wrote, checked to be in the reference's scope."""
    vtypes = ET.parse(routes).getroot().findall("vType")
    assert len(vtypes) == 1, "the reference drives one vType"
    a = vtypes[0].attrib
    assert a["carFollowModel"] == "EIDM"
    assert float(a["sigmaleader"]) == float(a["sigmagap"]) == float(a["sigmaerror"]) == 0.0
    assert float(a["stepping"]) == sc.dt and a["speedFactor"] == "1" and "actionStepLength" not in a
    assert sc.lane_speed >= float(a["maxSpeed"])  # so the desired speed is maxSpeed (§2)
    return VType(**{field: float(a[name]) for field, name in ATTRIBUTES.items() if name in a})


def sumo_run(sc: Scenario, files_dir, steps: int) -> tuple[Trajectory, float]:
    """SUMO's states 0 (after insertion) to ``steps``, and its lanes' length [m]."""
    n = sc.n_vehicles
    lanes = np.zeros((steps + 1, n), dtype=np.int64)
    positions, speeds = np.zeros((steps + 1, n)), np.zeros((steps + 1, n))
    collisions = 0
    with SumoRing(sc, files_dir) as ring:
        ls = ring.ls
        for t in range(steps + 1):
            ls.simulationStep()  # (the first inserts every vehicle, moving none)
            collisions += ls.simulation.getCollidingVehiclesNumber()
            positions[t], speeds[t] = ring.read()
            lanes[t] = [int(ls.vehicle.getRoadID(vid)[1:]) for vid in ring.ids]
        lane_length = ls.lane.getLength("e0_0")
        assert ls.lane.getLength("e1_0") == lane_length
    assert collisions == 0
    return Trajectory(lanes, positions, speeds), lane_length


def first_difference(ref: Trajectory, sumo: Trajectory) -> str:
    differs = (ref.lanes != sumo.lanes) | (ref.positions != sumo.positions) | (ref.speeds != sumo.speeds)
    t, i = np.argwhere(differs)[0]
    state = [(int(r.lanes[t, i]), float(r.positions[t, i]), float(r.speeds[t, i])) for r in (ref, sumo)]
    return f"step {t}, vehicle {i}: (lane, position, speed) reference {state[0]!r}, SUMO {state[1]!r}"


def standing_steps(V: np.ndarray) -> np.ndarray:
    """(steps + 1, n): for how many states in a row each vehicle has stood (speed 0), this one included."""
    run_ = np.zeros(V.shape, dtype=np.int64)
    for t in range(V.shape[0]):
        run_[t] = np.where(V[t] == 0.0, (run_[t - 1] if t else 0) + 1, 0)
    return run_


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_sumo_eidm_is_the_reference_to_the_bit(case, tmp_path):
    changes, steps, method = CASES[case]
    sc = scenario(changes, steps)
    assert (("step-method.ballistic", "true") in netgen.sumo_options(sc)) == (method == "ballistic")
    files = netgen.write_scenario_files(sc, tmp_path)
    vtype = vtype_of(files["routes"], sc)
    sumo, lane_length = sumo_run(sc, files["sumocfg"].parent, steps)
    ref = run(vtype, Ring(lane_length, sc.dt, method), sumo.lanes[0], sumo.positions[0], sumo.speeds[0], steps)
    same = (
        np.array_equal(ref.lanes, sumo.lanes)
        and np.array_equal(ref.positions, sumo.positions)
        and np.array_equal(ref.speeds, sumo.speeds)
    )
    assert same, first_difference(ref, sumo)
    # and the internal simulator's EIDM (ringsumo.models.eidm) is SUMO's over the whole run too
    X, V, memory = warmup_rollout(sc.replace(warmup_steps=steps, horizon_steps=1), record=True, memory=True)
    assert np.array_equal(X, sumo.positions) and np.array_equal(V, sumo.speeds)
    assert np.array_equal(memory[:, 0], sumo.lanes[-1])
    V = sumo.speeds
    if case.startswith("dense"):  # the stop-and-go ran: stops, and drive-offs after waits that hold a start
        drive_off = (V[:-1] == 0.0) & (V[1:] > 0.0)
        assert drive_off.any()
        waited = standing_steps(V)[:-1] * sc.dt * 1000 > STARTUP_WAIT_MS
        assert (drive_off & waited).any()
    if case == "sparse":  # a lane without a vehicle's front: its last vehicle is a back, or none (§5.4)
        assert ((sumo.lanes == 0).all(axis=1) | (sumo.lanes == 1).all(axis=1)).any()
