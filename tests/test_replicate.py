"""SUMO-side driver settings ([sumo]): the twin stays exact, every other setting changes SUMO's drivers and is
written into the files SUMO ran with, saved-state runs equal straight-through runs to the bit, replications
over seeds on a process pool and on a real Dask scheduler. Real SUMO through libsumo throughout."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ringsumo.errors import ConfigError
from ringsumo.ring import RingSystem, place_avs, resolve_params
from ringsumo.scenario import load_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SeedTask, replicate, run_seed, shares_warmup
from ringsumo.sumo.runner import Recorder, SumoRing
from ringsumo.sumo.validate import validate

SHORT = {"warmup_steps": 1200, "horizon_steps": 300}


def short(**sumo):
    over = dict(SHORT)
    if sumo:
        over["sumo"] = sumo
    return load_scenario("sumo-twin", over)


def files_for(sc, tmp_path, name="net"):
    return netgen.write_scenario_files(sc, tmp_path, name)


def no_control_run(sc, tmp_path):
    d = files_for(sc, tmp_path, f"n{abs(hash(sc.sumo))}")["sumocfg"].parent
    with SumoRing(sc, d) as ring:
        return ring.run(RingSystem.from_scenario(sc), None, [], sc.warmup_steps, sc.horizon_steps)


@pytest.mark.parametrize("sumo", [{}, {"seed": 7}])
def test_twin_stays_exact_with_default_table_and_a_seed(tmp_path, sumo):
    sc = short(**sumo)
    d = files_for(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, "fs", None, d)
    assert res.agree is True and res.max_position_diff_m == 0.0 and res.max_speed_diff_mps == 0.0
    assert res.sumo_av_indices == res.av_indices


# one SUMO-side setting each, and an attribute the files SUMO ran with must then carry
SETTINGS = [
    ({"human_model": "idmm"}, ("vType", "carFollowModel", "IDMM")),
    ({"human_model": "eidm"}, ("vType", "carFollowModel", "EIDM")),
    ({"human_model": "eidm", "eidm_sigma_gap": 0.0}, ("vType", "sigmagap", "0.0")),
    ({"human_model": "krauss", "sigma": 0.5}, ("vType", "sigma", "0.5")),
    ({"speed_dev": 0.1}, ("vType", "speedFactor", "normc(1,0.1,0.2,2.0)")),
    ({"action_step_length": 0.5}, ("vType", "actionStepLength", "0.5")),
    ({"driver_state": True}, ("param", "has.driverstate.device", "true")),
    ({"lanes": 2}, ("vType", "laneChangeModel", "LC2013")),
    ({"lanes": 2, "lc_model": "SL2015"}, ("vType", "laneChangeModel", "SL2015")),
]


@pytest.mark.parametrize("sumo,attr", SETTINGS, ids=[str(s) for s, _ in SETTINGS])
def test_each_setting_changes_sumo_and_is_in_its_files(tmp_path, sumo, attr):
    twin = no_control_run(short(), tmp_path)
    sc = short(**sumo)
    run = no_control_run(sc, tmp_path)
    w = sc.warmup_steps
    a, b = twin.v[w:], run.v[w:]
    assert abs(a.mean() - b.mean()) > 1e-3 or abs(a.std() - b.std()) > 1e-3
    d = tmp_path / f"n{abs(hash(sc.sumo))}"
    routes = ET.parse(d / "ring.rou.xml").getroot()  # strict parser: the files are well-formed XML
    tag, key, value = attr
    if tag == "param":
        assert any(p.get("key") == key and p.get("value") == value for p in routes.iter("param"))
    else:
        assert all(vt.get(key) == value for vt in routes.iter("vType"))
    cfg = ET.parse(d / "ring.sumocfg").getroot()
    options = {e.tag: e.get("value") for e in cfg.iter() if e.get("value") is not None}
    assert options["seed"] == str(sc.sumo.seed)
    if "lanes" in sumo:
        edges = ET.parse(d / "ring.net.xml").getroot()
        assert {len(e.findall("lane")) for e in edges.iter("edge")} == {sumo["lanes"]}
        assert run.lane is not None and set(np.unique(run.lane[0])) == set(range(sumo["lanes"]))
    if sumo.get("lc_model") == "SL2015":
        assert options["lateral-resolution"] == "0.8"
    if "action_step_length" in sumo:
        assert options["step-method.ballistic"] == "true"  # what SUMO switches to with a reaction time


def test_files_repeat_with_plain_sumo(tmp_path):
    """Every value SUMO receives is in the files: plain `sumo -c` runs them (no option from the coupling)."""
    import subprocess

    sc = short(human_model="krauss", sigma=0.3, speed_dev=0.05, lanes=2, seed=3)
    d = files_for(sc, tmp_path)["sumocfg"].parent
    p = subprocess.run([netgen.binary("sumo"), "-c", str(d / "ring.sumocfg"), "--end", "50"], capture_output=True)
    assert p.returncode == 0, p.stderr


def _straight_and_loaded(sc, tmp_path, controller="fs"):
    d = files_for(sc, tmp_path)["sumocfg"].parent
    w, h = sc.warmup_steps, sc.horizon_steps
    # straight through: warm-up and horizon in one run, the AVs placed on SUMO's state at the hand-over
    with SumoRing(sc, d) as ring:
        straight = ring.run(RingSystem.from_scenario(sc, controller), resolve_params(sc, controller), None, w, h)
    av = straight.av_idx
    task = SeedTask(sc, sc.sumo.seed, ((controller, tuple(resolve_params(sc, controller))),), str(d))
    # from the saved state: the replications' path (warm-up skipped in one call, saved, loaded per controller)
    with SumoRing(sc, d, options=["--save-state.precision", "17", "--save-state.rng", "true"]) as ring:
        rec = Recorder(ring, w + h)
        ring.insert(rec)
        ring.skip(w)
        rec.record(w)
        ring.save_state(tmp_path / "state.xml")
        ring.drive(rec, w, 10)  # on past the saved state: what follows must not depend on it
        assert list(place_avs(sc, rec.V[w])) == list(av)
    with SumoRing(sc, d, options=["--load-state", str(tmp_path / "state.xml")]) as ring:
        rec = Recorder(ring, w + h)
        ring.resume(rec, w)
        ring.drive(rec, w, h, RingSystem.from_scenario(sc, controller, av), resolve_params(sc, controller), av)
    return straight, rec, task


@pytest.mark.parametrize(
    "sumo",
    [{}, {"human_model": "krauss", "sigma": 0.5}, {"lanes": 2, "speed_dev": 0.1}, {"driver_state": True}],
    ids=["twin", "krauss", "two-lane", "driver-state"],
)
def test_saved_state_run_equals_straight_through_to_the_bit(tmp_path, sumo):
    sc = short(**sumo)
    straight, rec, task = _straight_and_loaded(sc, tmp_path)
    w = sc.warmup_steps
    same = np.array_equal(straight.v[w:], rec.V[w:]) and np.array_equal(straight.x[w:], rec.X[w:])
    # SUMO's saved state lacks the driver-state device's error processes: those runs repeat the warm-up
    assert same == shares_warmup(sc) == (not sumo.get("driver_state", False))
    # and the replication worker gives the same horizon metrics
    res = {r.controller: r for r in run_seed(task)}
    assert res["fs"].ok and res["fs"].mean_speed == float(straight.v[w:].mean())


def test_seeds_matter_only_where_sumo_draws_random_numbers(tmp_path):
    for sumo, differ in (({"human_model": "krauss", "sigma": 0.5}, True), ({"action_step_length": 0.5}, False)):
        runs = [no_control_run(short(**sumo, seed=k), tmp_path) for k in (1, 2)]
        assert (not np.array_equal(runs[0].v, runs[1].v)) == differ
        assert short(**sumo).sumo.stochastic == differ


@pytest.mark.slow  # a pool and a Dask cluster of two processes each, every one loading the kernels: about 15 s
def test_replications_paired_on_pool_and_dask(tmp_path):
    from distributed import Client, LocalCluster

    sc = short(human_model="krauss", sigma=0.5)
    d = files_for(sc, tmp_path)["sumocfg"].parent
    serial = replicate(sc, {"fs": None}, d, [0, 1, 2])
    pool = replicate(sc, {"fs": None}, d, [0, 1, 2], workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster):
            dask = replicate(sc, {"fs": None}, d, [0, 1, 2], scheduler=cluster.scheduler_address)
    key = lambda rep: sorted((r.seed, r.controller, r.mean_speed, r.min_gap) for r in rep.runs)  # noqa: E731
    assert key(serial) == key(pool) == key(dask)
    s = serial.summaries["fs"]
    gains = [
        next(r for r in serial.runs if r.seed == k and r.controller == "fs").mean_speed
        - next(r for r in serial.runs if r.seed == k and r.controller == "none").mean_speed
        for k in (0, 1, 2)
    ]
    assert s.n_seeds == 3 and s.gains == gains and s.mean_gain == pytest.approx(np.mean(gains))
    assert s.ci_low < s.mean_gain < s.ci_high and s.worst_gain == min(gains)
    assert len({r.mean_speed for r in serial.runs if r.controller == "none"}) == 3  # the seeds differ


def test_deterministic_setting_runs_one_seed(tmp_path):
    sc = short(action_step_length=0.5)
    d = files_for(sc, tmp_path)["sumocfg"].parent
    rep = replicate(sc, {"fs": None}, d, [0, 1, 2, 3])
    assert rep.deterministic and rep.seeds_run == [0]
    s = rep.summaries["fs"]
    assert s.ci_low == s.ci_high == s.mean_gain


def test_validate_seeds_command(cli, tmp_path):
    out = tmp_path / "v"
    r = cli(
        "validate", "--scenario", "sumo-twin", "--controller", "fs", "--set", "warmup_steps=1200",
        "--set", "horizon_steps=300", "--set", 'sumo.human_model="krauss"', "--set", "sumo.sigma=0.5",
        "--seeds", "3", "--out", out,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "results.json").read_text())
    rep = res["replications"]
    assert rep["seeds"] == [0, 1, 2] and len(rep["per_seed"]) == 6 and not rep["deterministic"]
    s = rep["summary"]["fs"]
    assert s["ci_low"] <= s["mean_gain"] <= s["ci_high"] and s["confidence"] == 0.95
    assert res["agree"] is None and "not the internal IDM" in res["agreement_not_expected_because"]
    assert "95 % interval" in (out / "table.md").read_text()
    assert (out / "gain_by_seed.png").exists()
    for k in (0, 1, 2):  # `sumo -c` repeats a seed's run
        cfg = ET.parse(out / "sumo" / f"ring.seed{k}.sumocfg").getroot()
        assert {e.tag: e.get("value") for e in cfg.iter()}["seed"] == str(k)


BAD = [
    ("sumo.human_model", '"wiedemann"', "scenario.sumo.human_model: must be one of idm, idmm, eidm, krauss"),
    ("sumo.lc_model", '"LC9"', "scenario.sumo.lc_model: must be one of LC2013, SL2015"),
    ("sumo.sigma", "1.5", "scenario.sumo.sigma: must be in [0, 1]"),
    ("sumo.speed_dev", "-0.1", "scenario.sumo.speed_dev: must be in [0, 0.5]"),
    ("sumo.action_step_length", "0.3", "scenario.sumo.action_step_length: must be a positive multiple of dt"),
    ("sumo.eidm_sigma_gap", "0.2", "scenario.sumo.eidm_sigma_gap: applies to eidm only (idm has no such term)"),
    ("sumo.eidm_sigma_leader", "-0.1", "scenario.sumo.eidm_sigma_leader: must be a number >= 0 [1/s]"),
    ("sumo.lanes", "0", "scenario.sumo.lanes: must be an integer in [1, 4]"),
    ("sumo.seeds", "0", "scenario.sumo.seeds: must be a count in [1, 10000]"),
    ("sumo.colour", "1", "scenario.sumo.colour: unknown field"),
]


@pytest.mark.parametrize("key,value,line", BAD, ids=[k for k, _, _ in BAD])
def test_bad_sumo_settings_one_line_exit_2_nothing_written(cli, tmp_path, key, value, line):
    out = tmp_path / "v"
    extra = ["--set", 'sumo.human_model="krauss"'] if key == "sumo.sigma" else []
    r = cli("validate", "--scenario", "sumo-twin", "--set", f"{key}={value}", *extra, "--out", out)
    assert r.returncode == 2 and not out.exists()
    assert len(r.stderr.strip().splitlines()) == 1 and line in r.stderr, r.stderr


def test_bad_seeds_option(cli, tmp_path):
    r = cli("validate", "--scenario", "sumo-twin", "--seeds", "0", "--out", tmp_path / "v")
    assert r.returncode == 2 and "seeds: must be an integer in [1, 10000]" in r.stderr and not (tmp_path / "v").exists()


def test_sigma_where_the_model_does_not_dawdle():
    with pytest.raises(ConfigError, match="scenario.sumo.sigma: applies to krauss only"):
        short(sigma=0.5)


def test_eidm_is_random_by_its_sigmas_and_deterministic_without(tmp_path):
    """SUMO's EIDM draws its estimation and driving errors from SUMO's random numbers: two seeds differ at its
    defaults; with its three sigmas 0 it is deterministic (docs/notes/eidm.md), and the settings say so."""
    runs = {}
    for noisy in (True, False):
        sigmas = {} if noisy else {"eidm_sigma_leader": 0, "eidm_sigma_gap": 0, "eidm_sigma_error": 0}
        for seed in (1, 2):
            sc = short(human_model="eidm", seed=seed, **sigmas)
            assert sc.sumo.stochastic is noisy
            runs[noisy, seed] = no_control_run(sc, tmp_path / f"{noisy}{seed}")
    assert not np.array_equal(runs[True, 1].v, runs[True, 2].v)
    assert np.array_equal(runs[False, 1].v, runs[False, 2].v) and np.array_equal(runs[False, 1].x, runs[False, 2].x)
    assert not np.array_equal(runs[False, 1].v, runs[True, 1].v)  # the sigmas reach SUMO


def test_toml_round_trip(tmp_path):
    sc = short(human_model="eidm", lanes=2, lc_model="SL2015", seeds=[3, 5], driver_state=True, eidm_sigma_gap=0.0)
    f = tmp_path / "s.toml"
    f.write_text(sc.to_toml())
    back = load_scenario(str(f))
    assert back.sumo == sc.sumo and "[sumo]" in f.read_text()


def test_a_run_that_fails_is_recorded_and_the_others_go_on(tmp_path):
    """A linear controller whose jam distance is negative drives into its leader: SUMO's AV passes through it,
    the coupling stops that run with its reason; no control on the same seeds finishes."""
    sc = short(human_model="krauss", sigma=0.5)
    d = files_for(sc, tmp_path)["sumocfg"].parent
    rep = replicate(sc, {"linear": [-60.0, 0.8, 22.0, 0.4, 0.6, 10.0, 50.0]}, d, [0, 1], workers=2)
    by = {(r.controller, r.seed): r for r in rep.runs}
    for k in (0, 1):
        assert by[("none", k)].ok and by[("none", k)].mean_speed > 0
        assert "no longer follows" in by[("linear", k)].error
    s = rep.summaries["linear"]
    assert s.failed_seeds == [0, 1] and s.mean_gain is None and s.verdict.startswith("FAILED")


def test_api_validate_with_seeds():
    import ringsumo

    sc = ringsumo.load_scenario("sumo-twin", warmup_steps=1200, horizon_steps=300, **{"sumo.speed_dev": 0.1})
    v = ringsumo.validate(sc, "fs", seeds=2)
    s = v.replication.summaries["fs"]
    assert v.agree is None and v.safe and s.n_seeds == 2 and s.ci_low <= s.mean_gain <= s.ci_high
    assert v.to_json()["replications"]["summary"]["fs"]["mean_gain"] == s.mean_gain


def test_a_run_that_ends_in_the_warm_up_never_hands_the_avs_over(tmp_path):
    """No horizon: the AVs are never handed to the controller (nor coloured), whatever the controller."""
    sc = short()
    d = files_for(sc, tmp_path)["sumocfg"].parent
    with SumoRing(sc, d) as ring:
        r = ring.run(RingSystem.from_scenario(sc, "fs", [5]), resolve_params(sc, "fs"), [5], 200, 0)
        assert ring.ls.vehicle.getSpeedMode("veh005") != 0 and ring.ls.vehicle.getColor("veh005") != (220, 30, 30, 255)
    assert r.x.shape == (201, sc.n_vehicles)
