"""``ringsumo calibrate`` and ``ringsumo.calibrate``: the three readers, the files it writes (results.json,
calibrated.toml that the other commands take, the figure), and bad trajectory files failing in one line."""

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import ringsumo
from ringsumo.cli import main
from ringsumo.ring import run
from ringsumo.scenario import BUILTINS, scenario_from_dict
from ringsumo.trajectories import read_observed, write_npz

ROOT = Path(__file__).resolve().parents[1]
SPREAD = (("T", 0.1), ("a", 0.1), ("b", 0.1), ("s0", 0.1), ("v0", 0.1))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A heterogeneous ring's horizon in ringsumo's trajectories.npz, in CSV, and the scenario that made it."""
    d = tmp_path_factory.mktemp("obs")
    sc = BUILTINS["paper"].replace(warmup_steps=8000, horizon_steps=240, human_variation=SPREAD)
    r = run(sc)
    write_npz(d / "trajectories.npz", r.ring_x, r.v, r.gaps, (), sc.dt, sc.length, sc.warmup_steps, sc.warmup_steps)
    lines = ["vehicle_id,time_s,position_m,speed_mps"]
    for t in range(r.v.shape[0]):
        for i in range(sc.n_vehicles):
            lines.append(f"veh{i:03d},{(sc.warmup_steps + t) * sc.dt!r},{float(r.ring_x[t, i])!r},{float(r.v[t, i])!r}")
    (d / "obs.csv").write_text("\n".join(lines) + "\n")
    (d / "scenario.toml").write_text(BUILTINS["paper"].replace(warmup_steps=8000, horizon_steps=240).to_toml())
    return d, sc, r


def test_npz_and_csv_read_the_same(recorded):
    d, sc, r = recorded
    a = read_observed(d / "trajectories.npz", sc)
    b = read_observed(d / "obs.csv", sc)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)  # (npz: unwrapped when written, CSV: when read)
    np.testing.assert_array_equal(a.v, b.v)
    np.testing.assert_allclose(a.gaps(), r.gaps, atol=1e-9)  # the ring's order and seam recovered


def test_fcd_maps_lane_positions_to_the_ring(tmp_path):
    """The FCD the coupling writes (lane, pos on it) back to ring coordinates through the net."""
    from ringsumo.sumo import fcd, netgen

    sc = BUILTINS["sumo-twin"].replace(warmup_steps=400, horizon_steps=40)
    r = run(sc)
    files = netgen.write_scenario_files(sc, tmp_path, "net")
    path = fcd.write_internal(tmp_path / "fcd.xml", sc, files["net"], r.ring_x, r.v, period=sc.dt)
    obs = read_observed(path, sc.replace(warmup_steps=0), files["net"])
    np.testing.assert_allclose(obs.gaps(), r.gaps, atol=2e-4)  # FCD's 4 decimals
    np.testing.assert_allclose(obs.v, r.v, atol=1e-4)


def test_calibrate_writes_a_scenario_the_commands_take(recorded, tmp_path, capsys):
    d, sc, _ = recorded
    out = tmp_path / "cal"
    code = main(
        ["calibrate", "--trajectories", str(d / "obs.csv"), "--scenario", str(d / "scenario.toml"), "--per-vehicle",
         "--segment-s", "10", "--av-index", ",".join(map(str, range(3, 41))), "--method", "local", "--fit", "T,a,b",
         "--out", str(out)]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    assert res["fit"] == ["T", "a", "b"] and len(res["params"]) == 3 * 3  # vehicles 0, 1, 2; the rest replayed
    assert res["fitted_vehicles"] == [0, 1, 2] and res["replayed_vehicles"] == list(range(3, 41))
    assert (
        res["loss_after"] < res["loss_before"]
        and res["rmse"]["speed_mps"]["after"] < 0.5 * res["rmse"]["speed_mps"]["before"]
    )
    assert (out / "calibration.png").stat().st_size > 10_000
    cal = ringsumo.load_scenario(out / "calibrated.toml")
    table = cal.human_table()
    truth = sc.human_table()  # (v0 and s0, not fitted, stay wrong: T, a and b make up for them, biased)
    np.testing.assert_array_equal(table[:, [0, 2]], BUILTINS["paper"].human_table()[:, [0, 2]])  # not fitted
    fitted = table[:3, [1, 3, 4]]
    assert np.all(fitted != BUILTINS["paper"].human_table()[:3, [1, 3, 4]]) and np.all(fitted != truth[:3, [1, 3, 4]])
    np.testing.assert_array_equal(table[3:], BUILTINS["paper"].human_table()[3:])  # replayed: the scenario's
    assert cal.length == sc.length  # the observed ring, whatever length the new drivers' equilibrium would give
    assert scenario_from_dict(tomllib.loads((out / "calibrated.toml").read_text())) == cal
    # every key of results.json is documented (docs/results.md, as tests/test_docs.py checks the others)
    spans = re.findall(r"`([^`\n]+)`", (ROOT / "docs" / "results.md").read_text())
    doc = set(spans) | {q for span in spans for q in re.findall(r'"([^"]+)"', span)}
    for keys in (res, res["vehicles"][0], res["observed"], res["rmse"], res["rmse"]["speed_mps"]):
        assert sorted(set(keys) - doc) == []
    assert {p.name for p in out.iterdir()} <= doc
    # the API gives the same fit; calibrate takes its own output as a scenario
    api = ringsumo.calibrate(
        d / "obs.csv", cal, per_vehicle=True, segment_s=10.0, fit=("T", "a", "b"), method="local", av_index=range(3, 41)
    )
    assert api.loss_before == pytest.approx(res["loss_after"], rel=1e-12)  # it starts where the fit ended
    assert api.loss_after <= api.loss_before


BAD = [
    ("obs.csv", "vehicle,time,x,v\n", "line 1 must be the header"),
    ("obs.csv", "vehicle_id,time_s,position_m,speed_mps\nveh000,0.0,1.0,abc\n", "line 2: speed_mps is not a number"),
    ("obs.csv", "vehicle_id,time_s,position_m,speed_mps\nveh000,0.0,1.0\n", "line 2: expected 4 fields"),
    ("obs.csv", "vehicle_id,time_s,position_m,speed_mps\nveh000,0.0,1.0,2.0\nveh000,0.5,2.0,2.0\n", "every step"),
    ("fcd.xml", '<fcd-export>\n<timestep time="0.00">\n<vehicle id="veh000" pos="x" lane="e0_0" speed="1"/>\n',
     "line 3: vehicle pos='x' is not a number"),
    ("fcd.xml", "<fcd-export><timestep", "not well-formed XML"),
    ("t.npz", b"not a zip file", "cannot read it as a .npz"),
    # times 0, 0.3, 0.5, 0.75 s on the paper's step of 0.25 s: 0.3 is off the grid, not the step at 0.25
    ("obs.csv", "vehicle_id,time_s,position_m,speed_mps\n"
     + "".join(f"veh000,{t},{2.0 * t},2.0\n" for t in (0.0, 0.3, 0.5, 0.75)), "0.3 s is off the step grid"),
    ("t.npz", "truncated", "cannot read it as a .npz"),  # a real .npz cut short: zipfile's BadZipFile
    ("t.npz", "bad-crc", "cannot read it as a .npz"),  # a real .npz with bytes inside an array changed
    ("t.txt", "", "must be a .npz, .csv or FCD .xml file"),
]  # fmt: skip


@pytest.mark.parametrize("name,content,message", BAD, ids=[b[2][:24] for b in BAD])
def test_bad_trajectory_file_is_one_line_exit_2(tmp_path, capsys, name, content, message):
    f = tmp_path / name
    if content in ("truncated", "bad-crc"):
        n = BUILTINS["paper"].n_vehicles
        write_npz(f, np.tile(np.arange(n) * 5.0, (50, 1)), np.ones((50, n)), np.ones((50, n)), (), 0.25, 260.0, 0, 0)
        raw = bytearray(f.read_bytes())
        raw = raw[: len(raw) // 2] if content == "truncated" else raw[:200] + b"x" * 64 + raw[264:]
        f.write_bytes(bytes(raw))
    else:
        f.write_bytes(content if isinstance(content, bytes) else content.encode())
    net = ["--net", str(tmp_path / "none.net.xml")] if name.endswith(".xml") else []
    if net:
        from ringsumo.sumo import netgen

        net = ["--net", str(netgen.write_scenario_files(BUILTINS["paper"], tmp_path, "net")["net"])]
    out = tmp_path / "out"
    code = main(["calibrate", "--trajectories", str(f), *net, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "calibrate: error: trajectories: " in err and message in err, err
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))


@pytest.mark.parametrize(
    "args,field",
    [
        (["--mode", "both"], "invalid choice"),
        (["--fit", "T,c1"], "fit: unknown IDM parameter 'c1'"),
        (["--segment-s", "0.1"], "segment-s: must be a positive multiple"),
        (["--spacing-weight", "-1"], "spacing-weight"),
        (["--av-index", "x"], "av-index"),
    ],
)
def test_bad_options_are_one_line_exit_2(recorded, tmp_path, capsys, args, field):
    d, _, _ = recorded
    try:
        code = main(["calibrate", "--trajectories", str(d / "obs.csv"), "--out", str(tmp_path / "o"), *args])
    except SystemExit as e:  # argparse's own check of a choice
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and field in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_calibrated_drivers_reproduce_sumo_to_the_bit(tmp_path):
    """The fitted per-vehicle drivers of calibrated.toml reach SUMO as one vType per vehicle: on the twin the
    sumo flavour and SUMO agree to the bit with them, an AV under control."""
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=1200, horizon_steps=200)
    r = run(sc)
    write_npz(tmp_path / "t.npz", r.ring_x, r.v, r.gaps, (), sc.dt, sc.length, sc.warmup_steps, sc.warmup_steps)
    data = sc.replace(human_variation=(("T", 0.05),))  # the start differs from the data: the fit moves T and a
    c = ringsumo.calibrate(
        tmp_path / "t.npz", data, per_vehicle=True, fit=("T", "a"), method="local", av_index=range(3, 41)
    )
    assert c.scenario.human_per_vehicle and len({row[1] for row in c.scenario.human_table()}) > 1
    v = ringsumo.validate(c.scenario, "fs")
    assert v.safe and v.agree, v.failures
    assert v.max_position_diff_m == 0.0 and v.max_speed_diff_mps == 0.0
