"""Real SUMO through libsumo: generated nets, insertion, lap length, trajectory agreement, failure detection."""

import filecmp
from pathlib import Path

import numpy as np
import pytest
from conftest import parse_xml_strictly

from ringsumo.errors import SimulationError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.ring import RingSystem, initial_ring_state, initial_state
from ringsumo.scenario import BUILTINS
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing, lap_length
from ringsumo.sumo.validate import validate

ROOT = Path(__file__).resolve().parents[1]
# 500 s of warm-up and 150 s controlled on sumo-twin (dt 0.25 s): the stop-and-go wave is growing (speeds spread
# 0.8 m/s at the hand-over, 2.4 m/s at the end without control), so the runs cross every regime of the IDM; the
# sumo flavours agree to the bit over every step of it. The full horizons are in the slow suite (test_slow.py).
SHORT = dict(warmup_steps=2000, horizon_steps=600)


@pytest.mark.parametrize("name", list(BUILTINS))
def test_committed_nets_are_fresh(name, tmp_path):
    files = netgen.write_scenario_files(BUILTINS[name], tmp_path)
    roots = {k: parse_xml_strictly(f).tag for k, f in files.items()}  # nodes, edges, net, routes and sumocfg
    assert roots == {"nodes": "nodes", "edges": "edges", "net": "net", "routes": "routes", "sumocfg": "configuration"}
    for f in files.values():
        committed = ROOT / "sumo_nets" / name / f.name
        assert committed.exists(), f"{committed} missing: {REFRESH}"
        assert filecmp.cmp(f, committed, shallow=False), f"{committed} is stale: {REFRESH}"


@pytest.mark.parametrize("name", [n for n, sc in BUILTINS.items() if not sc.is_road])  # a road has no lap
def test_lap_is_ring_length(name):
    sc = BUILTINS[name]
    assert abs(lap_length(sc, ROOT / "sumo_nets" / name) - sc.length) <= 1e-6


REFRESH = "refresh them with `rm -r sumo_nets && ringsumo netgen --out sumo_nets`"


def test_net_has_curved_edges_and_no_internal_lanes():
    text = (ROOT / "sumo_nets" / "paper" / "ring.net.xml").read_text()
    assert 'function="internal"' not in text
    assert text.count('<edge id="e') == BUILTINS["paper"].sumo_edges


def test_vehicles_inserted_exactly(tmp_path):
    sc = BUILTINS["sumo-twin"].replace(**SHORT)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    x0, v0 = initial_state(sc)
    with SumoRing(sc, d) as ring:
        ls = ring.ls
        ls.simulationStep()
        for i, vid in enumerate(ring.ids):
            edge = int(ls.vehicle.getRoadID(vid)[1:])
            ring = edge * sc.length / sc.sumo_edges + ls.vehicle.getLanePosition(vid)
            assert abs(ring - initial_ring_state(sc)[0][i] % sc.length) < 1e-9
            assert ls.vehicle.getLanePosition(vid) == x0[i]  # the flavour's own state, to the bit
            assert abs(ls.vehicle.getSpeed(vid) - v0[i]) < 1e-12


def test_several_runs_follow_one_another(tmp_path):
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=50, horizon_steps=10)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    system = RingSystem.from_scenario(sc)
    for _ in range(3):
        with SumoRing(sc, d) as ring:
            r = ring.run(system, None, [3], 50, 10)
        assert r.x.shape == (61, 41) and r.collisions == 0


@pytest.mark.parametrize("flavour", ["sumo", "sumo-ballistic"])
@pytest.mark.parametrize("controller", ["none", "fs", "linear", "idm"])
def test_sumo_flavours_reproduce_sumo(flavour, controller, tmp_path):
    sc = BUILTINS["sumo-twin"].replace(flavour=flavour, **SHORT)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, controller, np.array(CONTROLLERS[controller].default_params), d)
    assert res.safe, res.failures
    # the sumo flavours do SUMO's arithmetic: the same trajectories to the bit
    assert res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    assert res.collisions == 0 and res.teleports == 0
    assert res.internal["mean_speed"] == res.sumo["mean_speed"]


def test_collision_fails_validation(tmp_path):
    # a range policy that never asks for less than v_max: the AV drives into its leader
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=6000, horizon_steps=400)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    rammer = np.array([-50.0, 5.0, 22.0, 0.4, 0.3, 1.0, 2.0])
    res = validate(sc, "linear", rammer, d)
    assert not res.safe
    import re

    counts = [int(m) for f in res.failures for m in re.findall(r"(\d+) collision", f)]
    assert counts and max(counts) > 0, res.failures


def test_missing_files_are_a_clear_error(tmp_path):
    sc = BUILTINS["sumo-twin"]
    with pytest.raises(SimulationError, match="SUMO files missing"):
        with SumoRing(sc, tmp_path):
            pass


def test_per_av_parameters_reproduce_sumo(tmp_path):
    """Three AVs, each with its own FollowerStopper: SUMO drives each with its own parameters."""
    sc = BUILTINS["sumo-twin"].replace(n_av=3, av_placement="even", av_policy="per-av", **SHORT)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    base = np.array(CONTROLLERS["fs"].default_params)
    params = np.concatenate(
        [base, base * [1, 1, 1, 0.9, 0.9, 0.9, 1.1, 0.8], base * [1, 1, 1, 1.2, 1.2, 1.2, 0.95, 1.3]]
    )
    res = validate(sc, "fs", params, d)
    assert res.safe, res.failures
    assert res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    shared = validate(sc.replace(av_policy="shared"), "fs", base, d)
    assert res.sumo["mean_speed"] != shared.sumo["mean_speed"]


def test_heterogeneous_drivers_reproduce_sumo(tmp_path):
    """Each human its own IDM parameters (one vType per vehicle in SUMO): the sumo flavour still agrees with
    SUMO to the bit, with an AV under control, and the drivers really differ."""
    sc = BUILTINS["sumo-twin"].replace(
        human_variation=(("T", 0.1), ("a", 0.15), ("s0", 0.1), ("v0", 0.1)),
        human_seed=4,
        n_av=2,
        av_placement="even",
        **SHORT,
    )
    table = sc.human_table()
    assert table.shape == (41, 6) and len(np.unique(table[:, 3])) == 41
    assert np.all(np.abs(table[:, 3] / sc.human.a - 1) <= 0.15) and np.all(table[:, 5] == sc.human.delta)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    assert (d / "ring.rou.xml").read_text().count("<vType") == 41
    res = validate(sc, "fs", np.array(CONTROLLERS["fs"].default_params), d)
    assert res.safe, res.failures
    assert res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    same = validate(
        sc.replace(human_variation=()),
        "fs",
        np.array(CONTROLLERS["fs"].default_params),
        netgen.write_scenario_files(sc.replace(human_variation=()), tmp_path, "same")["sumocfg"].parent,
    )
    assert same.sumo["mean_speed"] != res.sumo["mean_speed"]
