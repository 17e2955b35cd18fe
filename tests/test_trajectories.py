"""Trajectories in standard formats: trajectories.npz for Python, FCD XML for SUMO's tools (sumolib)."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import parse_xml_strictly

SHORT = ["--set", "warmup_steps=400", "--set", "horizon_steps=200"]


def _one_line_error(p, field):
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert p.returncode == 2 and len(lines) == 1 and field in lines[0] and "Traceback" not in p.stderr, p.stderr


def test_simulate_trajectories_npz(cli, tmp_path):
    out = tmp_path / "s"
    p = cli(
        "simulate", "--scenario", "paper", "--controller", "fs", *SHORT, "--trajectories", "--no-figures", "--out", out
    )
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    z = np.load(out / "trajectories.npz")
    n, dt = 41, 0.25
    assert z["speed_mps"].shape == z["position_m"].shape == z["gap_m"].shape == (201, n)
    assert np.allclose(z["t_s"], (400 + np.arange(201)) * dt) and float(z["dt_s"]) == dt
    assert int(z["warmup_steps"]) == 400 and list(z["av_index"]) == res["av_indices"]
    assert list(z["vehicle_id"][:2]) == ["veh000", "veh001"]
    assert float(z["speed_mps"].mean()) == res["mean_speed"]  # the very states the metrics were computed from
    assert float(z["gap_m"].min()) == res["min_gap"]
    # unwrapped: forward Euler moves each car by v dt a step, laps and all
    assert np.allclose(np.diff(z["position_m"], axis=0), z["speed_mps"][:-1] * dt, atol=1e-9)
    assert float(z["position_m"].max()) > float(z["ring_length_m"])  # past the ring's origin, not wrapped


def test_validate_fcd_both_simulators_in_sumos_format(cli, tmp_path):
    import sumolib

    out = tmp_path / "v"
    p = cli(
        "validate", "--scenario", "sumo-twin", "--controller", "fs", *SHORT,
        "--fcd", "--fcd-period", "2", "--trajectories", "--no-figures", "--out", out,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    for name in ("fcd_sumo.xml", "fcd_internal.xml"):  # well-formed: what sumolib.xml.parse and SUMO's tools need
        root = parse_xml_strictly(out / name)
        assert root.tag == "fcd-export" and len(root.findall("timestep")) == 600 // 8 + 1
        assert len(list(sumolib.xml.parse(str(out / name), "timestep"))) == 600 // 8 + 1  # what a user calls
    attrs = ["id", "x", "y", "angle", "type", "speed", "pos", "lane"]
    sumo = list(sumolib.xml.parse_fast(str(out / "fcd_sumo.xml"), "vehicle", attrs))
    internal = list(sumolib.xml.parse_fast(str(out / "fcd_internal.xml"), "vehicle", attrs))
    steps = 600 // 8 + 1  # every 2 s of 0.25 s steps, from time 0
    assert len(sumo) == len(internal) == steps * 41
    # the sumo flavour is SUMO's step to the bit: the two files agree field for field, to the last decimal
    assert [tuple(r) for r in internal] == [tuple(r) for r in sumo]
    times = [t.time for t in sumolib.xml.parse_fast(str(out / "fcd_internal.xml"), "timestep", ["time"])]
    assert times[:2] == [s.time for s in sumolib.xml.parse_fast(str(out / "fcd_sumo.xml"), "timestep", ["time"])][:2]
    a, b = np.load(out / "trajectories.npz"), np.load(out / "trajectories_sumo.npz")
    assert a["speed_mps"].shape == (601, 41) and a["t_s"][0] == 0.0  # the whole run, warm-up included
    assert np.array_equal(a["speed_mps"], b["speed_mps"])
    assert np.allclose(a["position_m"], b["position_m"], rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "extra, field",
    [
        (["--fcd", "--fcd-period", "0.3"], "fcd-period"),
        (["--fcd", "--fcd-period", "-1"], "fcd-period"),
        (["--fcd-period", "1"], "fcd-period"),
    ],
)
def test_bad_fcd_period_is_one_line(cli, tmp_path, extra, field):
    out = tmp_path / "v"
    _one_line_error(cli("validate", "--scenario", "sumo-twin", *SHORT, *extra, "--out", out), field)
    assert not any(Path(tmp_path).iterdir())


def test_internal_fcd_is_well_formed_whatever_the_scenario_name(tmp_path):
    """The scenario's name is the user's text and goes into the file's comment: dashes ("--" is not allowed in an
    XML comment, nor a "-" before its end) and characters XML forbids must not break the file."""
    from ringsumo.ring import initial_ring_state
    from ringsumo.scenario import BUILTINS
    from ringsumo.sumo import fcd, netgen

    name = "my--ring\x01 -"
    sc = BUILTINS["sumo-twin"].replace(name=name, warmup_steps=0, horizon_steps=4)
    net = netgen.write_scenario_files(sc, tmp_path, "net")["net"]
    x, v = initial_ring_state(sc)
    f = fcd.write_internal(tmp_path / "fcd.xml", sc, net, np.tile(x, (5, 1)), np.tile(v, (5, 1)), period=sc.dt)
    root = parse_xml_strictly(f)
    assert len(root.findall("timestep")) == 5 and len(root.findall("timestep/vehicle")) == 5 * sc.n_vehicles
    assert "my- -ring" in f.read_text()  # the name is still there for a reader, its dashes apart
