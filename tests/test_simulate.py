"""The paper's numbers, determinism, metrics."""

import json

import numpy as np

from ringsumo.metrics import collisions
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.ring import run, warmup
from ringsumo.scenario import BUILTINS


def test_paper_no_control_mean_speed():
    r = run(BUILTINS["paper"], "none")
    assert r.v.shape == (5001, 41)
    assert abs(r.v.mean() - 11.38) <= 0.005
    assert r.gaps.min() > 0


def test_paper_fs_default_mean_speed():
    r = run(BUILTINS["paper"], "fs", CONTROLLERS["fs"].default_params)
    assert abs(r.v.mean() - 14.06) <= 0.005


def test_av_is_tail_of_jam():
    w = warmup(BUILTINS["paper"])
    stopped = np.flatnonzero(w.v == w.v.min())
    assert w.av_idx.tolist() == [stopped.max()]


def test_collisions_are_listed():
    G = np.ones((4, 3))
    G[2, 1] = -0.5
    G[3, 0] = 0.0
    c = collisions(G)
    assert c["count"] == 2 and c["first"][0] == {"step": 2, "vehicle": 1, "gap_m": -0.5}


def test_simulate_is_bit_identical(tmp_path, cli):
    outs = []
    for k in range(2):
        d = tmp_path / f"r{k}"
        p = cli(
            "simulate",
            "--controller",
            "fs",
            "--set",
            "horizon_steps=300",
            "--set",
            "warmup_steps=3000",
            "--no-figures",
            "--out",
            d,
        )
        assert p.returncode == 0, p.stderr
        outs.append(json.loads((d / "results.json").read_text()))
        assert outs[-1]["provenance"]["argv"][-1] == str(d)  # the command line that wrote it
    for r in outs:
        del r["provenance"]
    assert outs[0] == outs[1]  # json reads the floats back exactly: the results agree to the bit
    res = outs[0]
    for key in ("mean_speed", "flow_veh_per_h", "min_gap", "collisions", "objective"):
        assert key in res


def test_a_horizon_the_av_does_not_move_in_says_n_a(tmp_path, cli):
    """Ten steps: the FS AV starts stopped at the tail of the jam, so its fuel per distance is undefined: "n/a" on
    the screen and null in results.json, with no numpy warning (a divide by a distance of 0) on stderr."""
    d = tmp_path / "h10"
    p = cli("simulate", "--controller", "fs", "--set", "horizon_steps=10", "--no-figures", "--out", d)
    assert p.returncode == 0, p.stderr
    assert "Warning" not in p.stderr and "divide" not in p.stderr, p.stderr
    assert "AVs n/a" in p.stdout
    e = json.loads((d / "results.json").read_text())["energy"]
    assert e["fuel_l_per_100km"]["avs"] is None and e["co2_g_per_km"]["avs"] is None
    assert e["fuel_l_per_100km"]["humans"] > 0
