"""The energy model (ringsumo.models.energy): its partials against complex step, and its fuel and CO2 against
SUMO 1.28's own, per vehicle-step and per vehicle on the twin."""

import numpy as np
import pytest

from ringsumo.metrics import energy
from ringsumo.models import energy as en
from ringsumo.scenario import BUILTINS
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing
from ringsumo.sumo.validate import validate

H = 1e-30
TABLE = en.get_class(en.DEFAULT_CLASS).table
# (v [m/s], a [m/s^2]) in every regime: driving, accelerating, just above the coasting line at high and at low
# speed (below SPEED_DCEL_MIN), a car nearly stopped (the coasting rule does not apply, the polynomial is
# positive), a hard stop (the polynomial negative: clipped to 0), coasting
POINTS = [(15.0, 0.0), (14.2, 0.6), (30.0, -0.45), (2.0, -0.09), (0.3, -1.0), (0.2, -3.0), (12.0, -1.2)]


@pytest.mark.parametrize("v,a", POINTS)
@pytest.mark.parametrize("r", [en.FUEL, en.CO2])
def test_partials_equal_complex_step(v, a, r):
    c = TABLE[r]
    e, de_dv, de_da = en.partials(v, a, c)
    assert e == en.rate(v, a, c)
    assert en.rate(complex(v, H), complex(a), c).imag / H == pytest.approx(de_dv, rel=1e-13, abs=1e-12)
    assert en.rate(complex(v), complex(a, H), c).imag / H == pytest.approx(de_da, rel=1e-13, abs=1e-12)


def test_regimes():
    c = TABLE[en.FUEL]
    assert en.rate(12.0, -1.2, c) == 0.0 and en.coasting(12.0, -1.2, c)  # coasting: engine off
    assert en.rate(0.2, -3.0, c) == 0.0 and not en.coasting(0.2, -3.0, c)  # the polynomial clipped at 0
    assert en.rate(0.0, 0.0, c) == c[0]  # idling at a standstill
    assert en.rate(2.0, -0.09, c) > 0.0 and -0.09 > en.coasting_decel(2.0, c)  # just above the coasting line


def test_step_energy_grad_equals_complex_step():
    c, dt = TABLE[en.FUEL], 0.25
    for vb, v in [(14.0, 14.1), (3.0, 2.9), (0.4, 0.3), (15.0, 14.9)]:
        gb, gv = en.step_energy_grad(vb, v, dt, c)
        assert en.step_energy(complex(vb, H), complex(v), dt, c).imag / H == pytest.approx(gb, rel=1e-13, abs=1e-12)
        assert en.step_energy(complex(vb), complex(v, H), dt, c).imag / H == pytest.approx(gv, rel=1e-13, abs=1e-12)


def test_sumo_default_class_and_every_step_to_the_bit(tmp_path):
    """Every vehicle driven at random speeds by setSpeed (stops, crawling about ZERO_SPEED_ACCURACY, jumps): SUMO's
    fuel and CO2 of each step equal the model's on SUMO's own speed and acceleration, to the bit."""
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=10, horizon_steps=10)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    rng = np.random.default_rng(7)
    n_steps, n = 150, sc.n_vehicles
    with SumoRing(sc, d) as ring:
        ls = ring.ls
        ls.simulationStep()
        assert ls.vehicletype.getEmissionClass("DEFAULT_VEHTYPE") == en.DEFAULT_CLASS  # SUMO's own default
        assert ls.vehicle.getEmissionClass(ring.ids[0]) == sc.emission_class == en.DEFAULT_CLASS
        for vid in ring.ids:
            ls.vehicle.setSpeedMode(vid, 0)
        v_old = np.array([ls.vehicle.getSpeed(i) for i in ring.ids])
        coasts = clipped = 0
        for _ in range(n_steps):
            slow = rng.random(n) < 0.5
            for vid, s in zip(ring.ids, np.where(slow, rng.uniform(0, 1, n), rng.uniform(0, 25, n)), strict=True):
                ls.vehicle.setSpeed(vid, float(s))
            ls.simulationStep()
            for i, vid in enumerate(ring.ids):
                v = ls.vehicle.getSpeed(vid)
                a = (v - v_old[i]) / sc.dt
                assert ls.vehicle.getAcceleration(vid) == a
                assert ls.vehicle.getFuelConsumption(vid) == en.rate(v, a, TABLE[en.FUEL]), (v, a)
                assert ls.vehicle.getCO2Emission(vid) == en.rate(v, a, TABLE[en.CO2]), (v, a)
                coasts += en.coasting(v, a, TABLE[en.FUEL])
                clipped += en.rate(v, a, TABLE[en.FUEL]) == 0.0 and not en.coasting(v, a, TABLE[en.FUEL])
                v_old[i] = v
    assert coasts > 100 and clipped > 100  # both zero branches were exercised


@pytest.mark.parametrize("reader", ["getters", "subscriptions"])
def test_twin_fuel_per_vehicle_equals_sumo(tmp_path, reader):
    """validate on the twin: each vehicle's fuel and CO2 over the horizon, internal and SUMO's, are equal (SUMO's
    values read by getters or by subscription, as sumo-gui's watch reads them)."""
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=1500, horizon_steps=300)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, "fs", None, d, reader=reader)
    e = res.energy
    assert res.trajectories_agree and e is not None
    assert e["fuel_max_abs_diff_g"] == 0.0 and e["co2_max_abs_diff_g"] == 0.0
    assert e["fuel_equal_vehicles"] == sc.n_vehicles
    assert e["internal"]["fuel_g_per_vehicle"] == e["sumo"]["fuel_g_per_vehicle"]
    assert 3.0 < e["sumo"]["fuel_l_per_100km"]["all"] < 15.0  # a petrol car on a ring at 11-15 m/s
    assert e["internal"]["fuel_l_per_100km"]["avs"] is not None and e["sumo"]["saving_vs_no_control"] is None
    assert e["internal"]["saving_vs_no_control"]["fuel_percent"] != 0.0


def test_sessions_run_without_the_emissions_device_and_read_the_same_fuel(tmp_path):
    """The coupling's SUMO sessions leave the emissions device out (it costs SUMO 40 % of a step) and read the
    same fuel and CO2, to the bit, as a session with it; the .sumocfg keeps it for `sumo -c` runs."""
    import xml.etree.ElementTree as ET

    from ringsumo.ring import resolve_params
    from ringsumo.sumo.validate import internal_full_run

    sc = BUILTINS["sumo-twin"].replace(warmup_steps=400, horizon_steps=200)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    cfg = {e.tag: e.get("value") for e in ET.parse(d / f"{netgen.NET_NAME}.sumocfg").getroot().iter()}
    assert cfg["device.emissions.probability"] == "1"
    p = resolve_params(sc, "fs", None)
    _, _, av, system = internal_full_run(sc, "fs", p)
    runs, devices = [], []
    for extra in ((), ("--device.emissions.probability", "1")):
        with SumoRing(sc, d, options=extra, energy=True) as ring:
            runs.append(ring.run(system, p, av, sc.warmup_steps, sc.horizon_steps))
            devices.append(ring.ls.vehicle.getParameter(ring.ids[0], "has.emissions.device"))
    assert devices == ["false", "true"]
    assert np.array_equal(runs[0].x, runs[1].x) and np.isfinite(runs[0].fuel_rate[sc.warmup_steps + 1 :]).all()
    assert np.array_equal(runs[0].fuel_rate, runs[1].fuel_rate, equal_nan=True)
    assert np.array_equal(runs[0].co2_rate, runs[1].co2_rate, equal_nan=True)


@pytest.mark.parametrize("reader", ["getters", "subscriptions"])
def test_sessions_read_fuel_only_when_asked(tmp_path, reader):
    """SUMO's fuel is read only by a session that reports it (``energy``: validate's energy block); any other
    session (replications, the stress stage, a search in SUMO) skips the getters and runs the same states."""
    from ringsumo.ring import resolve_params
    from ringsumo.sumo.validate import internal_full_run

    sc = BUILTINS["sumo-twin"].replace(warmup_steps=300, horizon_steps=100)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    p = resolve_params(sc, "fs", None)
    _, _, av, system = internal_full_run(sc, "fs", p)
    runs = []
    for energy_on in (True, False):
        with SumoRing(sc, d, reader, energy=energy_on) as ring:
            runs.append(ring.run(system, p, av, sc.warmup_steps, sc.horizon_steps))
    assert np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].v, runs[1].v)
    assert np.isfinite(runs[0].fuel_rate[sc.warmup_steps + 1 :]).all()
    assert np.isnan(runs[1].fuel_rate).all() and np.isnan(runs[1].co2_rate).all()


def test_energy_sums_steps_after_the_first_state():
    V = np.array([[10.0, 0.0], [10.0, 0.0], [11.0, 0.0]])
    e = energy(V, 0.5, en.DEFAULT_CLASS, av_idx=[1])
    c = TABLE[en.FUEL]
    expect = (en.rate(10.0, 0.0, c) * 0.5 + en.rate(11.0, 2.0, c) * 0.5) / 1e3
    assert e.fuel_g[0] == expect
    assert e.fuel_g[1] == 2 * en.rate(0.0, 0.0, c) * 0.5 / 1e3  # idling
    assert e.distance_m.tolist() == [10.5, 0.0]
    assert e.fuel_l_per_100km("humans") == pytest.approx(expect / 742.0 / (10.5 / 1e5))
    assert e.co2_g_per_km("all") == pytest.approx(e.co2_g.sum() / (10.5 / 1e3))


# -- the loss's energy term ------------------------------------------------------------------------------------
def _energy_problem(flavour: str, controller: str, weight: float, steps: int = 300):
    from ringsumo.ring import horizon_problem

    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    sc = base.replace(flavour=flavour, warmup_steps=9000, horizon_steps=steps, energy_weight=weight)
    sc = sc.replace(stale_initial_headway=base.stale_initial_headway and flavour == "forward-euler")
    from ringsumo.models.controllers import CONTROLLERS

    return horizon_problem(sc, controller), np.array(CONTROLLERS[controller].x0) * 1.013


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
@pytest.mark.parametrize("controller", ["fs", "linear", "idm"])
def test_energy_gradient_equals_complex_step(flavour, controller):
    """The adjoint's gradient of the loss with the energy term against complex steps through the real kernels:
    the forward-only loss kernel and the recorded rollout with the loss of its states."""
    from ringsumo.optimizer.adjoint import loss_and_grad
    from ringsumo.optimizer.loss import loss, objective

    problem, p = _energy_problem(flavour, controller, weight=20.0)
    g = loss_and_grad(problem, p)
    plain, _ = _energy_problem(flavour, controller, weight=0.0)
    g0 = loss_and_grad(plain, p)
    cs_loss, cs_states = np.zeros(len(p)), np.zeros(len(p))
    for j in range(len(p)):
        pc = p.astype(complex)
        pc[j] += 1e-30j
        cs_loss[j] = loss(problem, pc).loss.imag / 1e-30
        X, V = problem.rollout(pc)
        cs_states[j] = objective(V, problem.system.gaps(X), problem.system).imag / 1e-30
    scale = np.abs(cs_loss).max()
    assert np.abs(g.grad - cs_loss).max() <= 1e-12 * scale  # measured: 2e-16 .. 1.5e-15
    assert np.abs(g.grad - cs_states).max() <= 1e-12 * scale
    assert np.abs(g.grad - g0.grad).max() > 1e-3 * scale  # the energy term moves the gradient


def test_energy_term_is_the_reported_fuel():
    """F with the energy term = the paper's loss + w x the ring's fuel in g that the energy block reports."""
    from ringsumo.optimizer.adjoint import loss_and_grad
    from ringsumo.optimizer.loss import loss, objective

    w = 3.0
    problem, p = _energy_problem("sumo", "fs", weight=w)
    X, V = problem.rollout(p)
    fuel = energy(V, problem.system.dt, en.DEFAULT_CLASS).fuel_g.sum()
    paper = objective(V, problem.system.gaps(X))
    assert loss(problem, p).loss == pytest.approx(paper + w * fuel, rel=1e-13)
    assert (
        loss_and_grad(problem, p).loss == loss(problem, p).loss == objective(V, problem.system.gaps(X), problem.system)
    )


@pytest.mark.parametrize(
    "fields, field",
    [
        ({"energy_weight": -1.0}, "scenario.energy_weight"),
        ({"energy_weight": float("inf")}, "scenario.energy_weight"),
        ({"energy_weight": "1"}, "scenario.energy_weight"),
        ({"emission_class": "HBEFA3/PC_G_EU4"}, "scenario.emission_class"),
        ({"emission_class": 4}, "scenario.emission_class"),
        ({"brake_weight": -1.0}, "scenario.brake_weight"),
        ({"brake_decel": 0.0}, "scenario.brake_decel"),
        ({"brake_decel": 30.0}, "scenario.brake_decel"),
    ],
)
def test_bad_energy_fields_name_the_field(fields, field):
    from ringsumo.errors import ConfigError
    from ringsumo.scenario import scenario_from_dict

    with pytest.raises(ConfigError) as e:
        scenario_from_dict(fields)
    assert field in str(e.value) and "\n" not in str(e.value)


def test_bad_energy_input_is_one_line_exit_2(cli, tmp_path):
    out = tmp_path / "run"
    p = cli("simulate", "--scenario", "paper", "--controller", "fs", "--set", "energy_weight=-1", "--out", out)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "scenario.energy_weight" in lines[0] and "Traceback" not in p.stderr, p.stderr
    assert not out.exists()  # nothing partial left behind


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
def test_hard_braking_term_is_its_sum_and_its_gradient_complex_step(flavour):
    """The loss's hard-braking term: brake_weight x the sum of max(0, deceleration - brake_decel)^2 over steps and
    vehicles, added to F as simulated; its adjoint against complex step through the kernels."""
    import ringsumo

    base = ringsumo.load_scenario("sumo-twin", flavour=flavour, warmup_steps=2000, horizon_steps=160)
    sc = base.replace(brake_weight=50.0, brake_decel=0.3)  # low enough that the jam's braking reaches it
    r = ringsumo.simulate(sc, "fs")
    decel = -np.diff(r.v, axis=0) / sc.dt
    term = 50.0 * np.sum(np.maximum(decel - 0.3, 0.0) ** 2)
    assert term > 0.0
    with_term, without = ringsumo.gradient(sc, "fs", check="cs"), ringsumo.gradient(base, "fs")
    assert with_term.loss - without.loss == pytest.approx(term, rel=1e-9)
    assert with_term.check.relative_error_norm < 1e-9, with_term.check.relative_error
    assert not np.allclose(with_term.grad, without.grad)


def test_objective_without_a_system_is_the_papers_loss():
    """objective(V, G) with no system hands the kernels a terms field of every weight 0 and the full length
    (kernels.LOSS_TERMS: a shorter one was read past its end, giving the complex step garbage)."""
    import ringsumo
    from ringsumo.optimizer.loss import objective
    from ringsumo.ring import RingSystem

    sc = BUILTINS["sumo-twin"].replace(warmup_steps=400, horizon_steps=120)
    r = ringsumo.simulate(sc, "fs")
    plain = objective(r.v, r.gaps)
    assert plain == objective(r.v, r.gaps, RingSystem.from_scenario(sc, "fs", r.av_idx))  # its weights are 0
    z = objective(r.v.astype(complex), r.gaps.astype(complex))
    assert z.real == plain and z.imag == 0.0
