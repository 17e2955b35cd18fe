"""The safety layer (Scenario.safety, ringsumo.models.safety): the cap itself, its adjoint against complex step
through the real kernels, the same function in SUMO (bit-equal on the twin), how often it binds, bad input."""

import numpy as np
import pytest

import ringsumo
from ringsumo.models.safety import cap, cap_numpy, cap_partials
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import replicate
from ringsumo.sumo.validate import validate

SHORT = {"warmup_steps": 2000, "horizon_steps": 400}
# a linear controller that asks for far more speed than its gap allows: it drives into its leader unguarded
RAMMER = [-50.0, 5.0, 22.0, 0.4, 0.3, 1.0, 2.0]


def test_cap_is_the_safe_speed_within_tau_and_its_partials_are_exact():
    b, s, tau = 4.5, 2.0, 1.0
    for gap, v, vl in [(30.0, 15.0, 10.0), (5.0, 12.0, 0.0), (1.0, 3.0, 2.0), (60.0, 0.0, 20.0)]:
        vs = -b * tau + np.sqrt((b * tau) ** 2 + vl**2 + 2 * b * max(gap - s, 0.0))
        # the safe speed: braking at b from it after tau stops the AV s behind a leader braking at b
        assert vs * tau + vs**2 / (2 * b) == pytest.approx(max(gap - s, 0.0) + vl**2 / (2 * b), rel=1e-12)
        assert cap(gap, v, vl, b, s, tau) == pytest.approx((vs - v) / tau, rel=1e-14)
        assert cap_numpy(np.array([gap]), np.array([v]), np.array([vl]), b, s, tau)[0] == cap(gap, v, vl, b, s, tau)
        c, dg, dv, dvl = cap_partials(gap, v, vl, b, s, tau)
        h = 1e-30
        assert c == cap(gap, v, vl, b, s, tau)
        assert dg == pytest.approx(cap(gap + 1j * h, v, vl, b, s, tau).imag / h, rel=1e-12, abs=1e-15)
        assert dv == pytest.approx(cap(gap, v + 1j * h, vl, b, s, tau).imag / h, rel=1e-12)
        assert dvl == pytest.approx(cap(gap, v, vl + 1j * h, b, s, tau).imag / h, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("controller,tau", [("fs", 0.5), ("pi", 0.5), ("linear", 2.0)])
def test_adjoint_through_the_layer_equals_complex_step(controller, tau):
    """Short horizons where the cap binds in some steps and not in others: both branches' partials count."""
    sc = ringsumo.load_scenario("sumo-twin", warmup_steps=2000, horizon_steps=120, safety=True, safety_tau=tau)
    r = ringsumo.gradient(sc, controller, check="cs")
    assert r.check.relative_error_norm < 1e-9, r.check.relative_error
    run = ringsumo.simulate(sc, controller)
    binds = ringsumo.ring.RingSystem.from_scenario(sc, controller, run.av_idx).safety_binds(run.gaps, run.v, run.params)
    assert 0.0 < binds < 1.0 and np.any(r.grad != 0.0)


def test_idm_row_keeps_the_humans_delta_before_the_layers_numbers():
    """The IDM controller's row is (v0, T, s0, a, b, delta, b_safe, s_safe, tau): where the layer never binds,
    loss and gradient are those without it, to the bit."""
    sc = ringsumo.load_scenario("sumo-twin", warmup_steps=2000, horizon_steps=120)
    plain, safe = ringsumo.gradient(sc, "idm"), ringsumo.gradient(sc.replace(safety=True), "idm")
    assert plain.loss == safe.loss and np.array_equal(plain.grad, safe.grad)


def test_the_layer_keeps_the_rammer_safe_in_both_simulators_to_the_bit(tmp_path):
    sc = ringsumo.load_scenario("sumo-twin", **SHORT)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    unguarded = validate(sc, "linear", np.array(RAMMER), d)
    assert not unguarded.safe and unguarded.safety is None
    guarded = validate(sc.replace(safety=True), "linear", np.array(RAMMER), d)
    assert guarded.safe, guarded.failures
    assert guarded.max_position_diff_m == 0.0 and guarded.max_speed_diff_mps == 0.0  # the same function in SUMO
    s = guarded.safety
    assert (s["decel_mps2"], s["gap_m"], s["tau_s"]) == (4.5, 2.0, 1.0)
    assert 0.0 < s["binds_internal"] <= 1.0 and s["binds_sumo"] == s["binds_internal"]
    assert guarded.to_json()["safety"] == s


def test_a_controller_that_never_nears_the_cap_is_unchanged():
    """idm with its defaults keeps its distance on the twin: the layer never binds and the run is the same."""
    sc = ringsumo.load_scenario("sumo-twin", **SHORT)
    plain, safe = ringsumo.simulate(sc, "idm"), ringsumo.simulate(sc.replace(safety=True), "idm")
    assert np.array_equal(plain.v, safe.v) and np.array_equal(plain.x, safe.x)
    on = ringsumo.ring.RingSystem.from_scenario(sc.replace(safety=True), "idm", safe.av_idx)
    assert on.safety_binds(safe.gaps, safe.v, safe.params) == 0.0


def test_replication_runs_a_controller_with_and_without_the_layer(tmp_path):
    sc = ringsumo.load_scenario("sumo-twin", **SHORT)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    rep = replicate(sc, {"linear": RAMMER, "linear+safety": RAMMER}, d, [0])  # a failed run stops no other
    plain, safe = rep.summaries["linear"], rep.summaries["linear+safety"]
    # unguarded it collides (SUMO counts it, or the AV passes through its leader and the run stops)
    assert (plain.collisions > 0 or plain.failed_seeds == [0]) and plain.safety_binds is None
    assert safe.collisions == 0 and 0.0 < safe.safety_binds <= 1.0
    assert rep.to_json()["summary"]["linear+safety"]["safety_binds"] == safe.safety_binds


@pytest.mark.parametrize(
    "field,value,words",
    [
        ("safety_decel", "0", "(0, 20] m/s^2"),
        ("safety_gap", "-1", "[0, 50] m"),
        ("safety_tau", "0", "(0, 10] s"),
        ("safety", "1", "true or false"),
    ],
)
def test_bad_safety_fields_one_line_exit_2(cli, tmp_path, field, value, words):
    out = tmp_path / "run"
    r = cli("simulate", "--scenario", "paper", "--set", f"{field}={value}", "--out", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert field in r.stderr and words in r.stderr and not out.exists()
