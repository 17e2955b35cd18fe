"""ringsumo.linear_stability against theory (the classical string-stability criterion of the IDM) and against the
simulator (a small perturbation's growth; a road's amplification of a small sinusoidal leader)."""

import math
from pathlib import Path

import numpy as np
import pytest

from ringsumo import linear_stability as S
from ringsumo.errors import ConfigError
from ringsumo.ring import Horizon, RingSystem
from ringsumo.scenario import load_scenario


def _sorted(z):
    z = np.asarray(z)
    return z[np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)))]


def test_circulant_eigenvalues_are_the_dense_ones():
    """The homogeneous ring's Fourier blocks give the eigenvalues of the full Jacobian, translation removed."""
    sc = load_scenario("paper")
    r = S.analyse(sc, "none")
    assert r.method == "circulant"
    eq = S.equilibrium(sc, "none", np.zeros(0), np.zeros(0, np.int64))
    sp = S.step_partials(sc, "none", np.zeros(0), np.zeros(0, np.int64), eq)
    J, A = S.jacobian(sp)
    dense = np.linalg.eigvals(S.without_translation(J))
    assert dense.size == r.eigenvalues.size == 2 * sc.n_vehicles - 1
    np.testing.assert_allclose(_sorted(r.eigenvalues), _sorted(dense), atol=1e-9)
    np.testing.assert_allclose(
        _sorted(r.continuous_eigenvalues), _sorted(np.linalg.eigvals(S.without_translation(A))), atol=1e-9
    )
    full = np.linalg.eigvals(J)  # the translation is the one eigenvalue 1 taken out
    assert np.sum(np.abs(full - 1.0) < 1e-9) == 1 and np.sum(np.abs(dense - 1.0) < 1e-9) == 0


def _idm_partials(v0, T, s0, a, b, delta, v):
    """The IDM's partials at equilibrium by hand (independent of the compiled ones): F_s = da/ds,
    F_dv = da/d(v_l - v), F_v = da/dv at fixed relative speed."""
    s_star = s0 + v * T
    s = s_star / math.sqrt(1.0 - (v / v0) ** delta)
    F_s = 2.0 * a * s_star**2 / s**3
    F_dv = a * s_star * v / (s**2 * math.sqrt(a * b))
    F_v = -a * (delta * v ** (delta - 1.0) / v0**delta + 2.0 * s_star * T / s**2)
    return F_s, F_dv, F_v


def test_classical_criterion_gives_the_eigenvalues_verdict_in_the_small_dt_limit():
    """Over a grid of v_eq and IDM parameters: the long-wave criterion F_v^2/2 - F_dv F_v - F_s >= 0 (from the
    IDM's partials by hand) agrees with the verdict of the eigenvalues of a long ring (n = 2000, so the
    longest wave is close to the long-wave limit) at dt = 0.01 s (sumo flavour); points within 2 % of the
    threshold are skipped (there the ring's finite longest wave and the step decide)."""
    compared, verdicts = 0, set()
    for v_eq in (3.0, 8.0, 15.0, 22.0, 28.0):
        for a in (0.5, 1.1, 2.5):
            for T in (0.8, 1.5):
                for b in (1.0, 3.0):
                    h = {"v0": 33.33, "T": T, "s0": 2.0, "a": a, "b": b, "delta": 4.0}
                    sc = load_scenario(
                        "paper",
                        {"human": h, "v_eq": v_eq, "n_vehicles": 2000, "dt": 0.01, "flavour": "sumo",
                         "stale_initial_headway": False},
                    )  # fmt: skip
                    F_s, F_dv, F_v = _idm_partials(33.33, T, 2.0, a, b, 4.0, v_eq)
                    margin = 0.5 * F_v**2 - F_dv * F_v - F_s
                    scale = 0.5 * F_v**2 + abs(F_dv * F_v) + F_s
                    r = S.analyse(sc, "none")
                    sp = S.step_partials(sc, "none", np.zeros(0), np.zeros(0, np.int64), r.equilibrium)
                    # the compiled partials are the IDM's: the same criterion from them
                    compiled = S.string_stability_margin(sp.f_gap[0], sp.f_v[0], sp.f_vref[0])
                    assert compiled == pytest.approx(margin, rel=1e-7, abs=1e-12)
                    if abs(margin) < 0.02 * scale:
                        continue
                    compared += 1
                    verdicts.add(margin >= 0)
                    assert r.stable == (margin >= 0), (v_eq, a, T, b, margin, r.growth_rate_per_s)
                    # and the continuous-time eigenvalues say the same
                    assert (r.continuous_growth_rate_per_s <= S.STABLE_TOL) == (margin >= 0)
    assert compared >= 45 and verdicts == {True, False}


def _deviation(system, sc, X, V, eq_x, v_e):
    """States minus the equilibrium moving at v_e, positions on the ring folded to (-L/2, L/2]."""
    T = X.shape[0]
    t = np.arange(T)[:, None] * sc.dt
    L = sc.length
    dx = system.ring_positions(X) - (eq_x[None, :] + v_e * t)
    dx = (dx + 0.5 * L) % L - 0.5 * L
    return np.concatenate([dx, V - v_e], axis=1)


GROWTH_SECONDS = 20.0  # [s] of simulation the growth is measured over ("its first seconds")
PERTURBATION = 1e-5  # [m], [m/s]: the scenario's perturbation scaled to this size


@pytest.mark.parametrize("name,controller", [("paper", "none"), ("paper", "fs"), ("sumo-twin", "none")])
def test_growth_rate_matches_a_small_perturbation_in_the_simulator(name, controller):
    """The scenario's own perturbation (one vehicle moved and sped up), scaled to 1e-5 m and m/s, from the
    equilibrium, run by the scenario's simulator (its flavour, its geometry: SUMO's lanes for sumo-twin) for
    20 s: the amplitude of the least stable mode, the projection onto its left eigenvector, grows by |mu| a
    step. A second, model-free figure: started on the mode itself (its real part), the norm of the deviation
    grows at the same rate (on a homogeneous ring a travelling mode's norm is exactly |mu|^t its start).

    Tolerance 5e-4 of the rate, relative. In the linear regime the projection grows by exactly |mu|^t; the
    simulator's nonlinearity feeds the other modes' energy into it at second order, which is a relative
    error proportional to the perturbation: measured 6e-4 at 1e-4 m, 6e-5 at 1e-5 m; at 1e-6 m rounding of
    the positions (1e-13 m over an amplitude of 1e-8 m per mode) takes over (2e-5). The norm figure agrees to
    1e-6. The tolerance is far below what separates the flavour's map from its continuous limit (forward
    Euler at 0.25 s grows twice as fast as the ODE on `paper`), so the test sees the step's Jacobian."""
    sc = load_scenario(name)
    r = S.analyse(sc, controller)
    av = r.av_indices
    eq = r.equilibrium
    sp = S.step_partials(sc, controller, r.params, av, eq)
    J, _ = S.jacobian(sp)
    w, vl, vr = _eig_lr(J)
    k = int(np.argmax(np.where(np.abs(w - 1.0) < 1e-9, -1.0, np.abs(w))))
    assert abs(w[k]) == pytest.approx(abs(r.least_stable_eigenvalue), rel=1e-9)
    system = RingSystem.from_scenario(sc, controller, av)  # the simulator's own geometry
    x_eq, v_eq = S.state_at(sc, eq)
    n = sc.n_vehicles
    steps = int(round(GROWTH_SECONDS / sc.dt))
    j = sc.perturb_vehicle % n
    d0 = np.zeros(2 * n)
    d0[j], d0[n + j] = PERTURBATION, PERTURBATION
    for start, measure in ((d0, "projection"), (PERTURBATION * np.real(vr[:, k]) / np.abs(vr[:, k]).max(), "norm")):
        if measure == "norm" and not r.method == "circulant":
            continue
        x0, v0 = _to_flavour(sc, x_eq + start[:n]), v_eq + start[n:]
        X, V = Horizon(system, x0, v0, steps).rollout(r.params if controller != "none" else None)
        D = _deviation(system, sc, X, V, x_eq, eq.speed_mps)
        if measure == "projection":
            amp = np.abs(D @ vl[:, k].conj())
        else:
            amp = np.linalg.norm(D, axis=1)
        measured = math.log(amp[-1] / amp[0]) / (steps * sc.dt)
        assert measured == pytest.approx(r.growth_rate_per_s, rel=5e-4), measure
        if sc.flavour == "forward-euler":  # the ODE's rate is far outside the tolerance: the map is measured
            assert abs(measured - r.continuous_growth_rate_per_s) > 100 * 5e-4 * abs(measured)


def _eig_lr(J):
    """Eigenvalues with left and right eigenvectors (left ones normalised so that vl^H vr = 1)."""
    import scipy.linalg

    w, vl, vr = scipy.linalg.eig(J, left=True, right=True)
    vl = vl / np.conj(np.sum(vl.conj() * vr, axis=0))
    return w, vl, vr


def _to_flavour(sc, x_ring):
    """Ring coordinates to the flavour's (lane positions for the sumo flavours), as the simulator starts."""
    from ringsumo import lanes
    from ringsumo.dynamics import get_flavour

    if get_flavour(sc.flavour).LANES:
        return lanes.ring_to_lanes(np.mod(x_ring, sc.length), sc.length, sc.sumo_edges)[1]
    return x_ring


@pytest.mark.parametrize("controller", ["none", "idm", "fs", "linear", "pi"])
def test_equilibrium_holds_in_the_compiled_model(controller):
    """Every vehicle's compiled acceleration vanishes at the equilibrium (checked inside the analysis), the
    gaps fill the ring, and each AV sits where its definition says."""
    sc = load_scenario("paper")
    r = S.analyse(sc, controller)
    eq = r.equilibrium
    assert np.sum(eq.gaps_m) == pytest.approx(sc.length - sc.n_vehicles * sc.vehicle_length, rel=1e-12)
    p = r.params
    if controller == "fs":
        assert eq.av_gap_m == [p[4]] and eq.speed_mps < p[6]  # dx2, below U
    if controller == "linear":
        assert eq.av_gap_m[0] == pytest.approx(p[0] + eq.speed_mps / p[1], rel=1e-12)
    if controller == "none":
        assert eq.speed_mps == pytest.approx(15.0, rel=1e-12)


def test_no_equilibrium_is_refused_in_one_line(monkeypatch):
    sc = load_scenario("paper")
    # FollowerStopper with dx1 > dx2: below U its command jumps from 0 to above the leader's speed
    fs = [1.5, 1.0, 0.5, 6.0, 5.0, 7.0, 16.4, 1.0]
    with pytest.raises(ConfigError, match="no uniform flow") as e:
        S.analyse(sc, "fs", fs)
    assert "\n" not in str(e.value)
    # PI with its target speed U above what the ring allows: below U it has no isolated equilibrium
    with pytest.raises(ConfigError, match="no uniform flow"):
        S.analyse(sc, "pi", [18.0, 1.0, 7.0, 30.0, 2.0, 4.0, 2.0, 4.0])
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "examples" / "my_controller" / "src"))
    with pytest.raises(ConfigError, match="external"):
        S.equilibrium(sc, "my_controller:CONTROLLER", np.zeros(0), np.zeros(0, np.int64))


def test_an_external_controller_that_gives_its_equilibrium_is_analysed(monkeypatch):
    """An ExternalController with ``equilibria`` (ringsumo.models.equilibrium) is analysed as a built-in is:
    the example's constant time-gap law holds its leader's speed at the gap s0 + h v."""
    from ringsumo.models.external import Equilibria, ExternalController

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "examples" / "my_controller" / "src"))
    import my_controller

    ctg = my_controller.CONTROLLER

    def gaps(p, delta, v):
        s = p[0] + p[1] * v
        return s, s

    law = Equilibria(gaps, "the constant time gap s0 + h v")
    with_law = ExternalController(
        "ctg-law", ctg.accel, ctg.partials, ctg.param_names, ctg.param_units, ctg.default_params, ctg.bounds,
        equilibria=law,
    )  # fmt: skip
    monkeypatch.setattr(my_controller, "WITH_EQUILIBRIA", with_law, raising=False)
    sc = load_scenario("paper")
    r = S.analyse(sc, "my_controller:WITH_EQUILIBRIA")
    p = np.asarray(ctg.default_params)
    assert r.equilibrium.definition == law.definition
    assert r.equilibrium.av_gap_m[0] == pytest.approx(p[0] + p[1] * r.equilibrium.speed_mps, rel=1e-12)
    assert np.isfinite(r.growth_rate_per_s)


def test_fs_at_U_has_a_marginal_gap_mode():
    """FollowerStopper with U below the humans' ring speed sits at U with whatever gap the humans leave: it
    ignores its leader there (third region), so the ring is a platoon behind it and no mode grows."""
    sc = load_scenario("paper")
    fs = [1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 14.0, 1.0]
    r = S.analyse(sc, "fs", fs)
    assert r.equilibrium.speed_mps == 14.0 and r.equilibrium.av_gap_m[0] > 6.0
    assert r.stable


def test_command_writes_results_and_refuses_bad_input_in_one_line(tmp_path, capsys):
    import json

    from ringsumo.cli import main

    out = tmp_path / "ring"
    assert main(["stability", "--scenario", "paper", "--controller", "none", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["stable"] is False and res["wave_number"] == 1 and res["growth_rate_per_s"] > 0
    assert len(res["eigenvalues"]) == 2 * 41 - 1 and (out / "eigenvalues.png").exists()
    assert "UNSTABLE" in capsys.readouterr().out
    bad = tmp_path / "bad"
    args = ["stability", "--scenario", "paper", "--controller", "fs", "--params", "1.5,1,0.5,6,5,7,16.4,1"]
    assert main([*args, "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dx1 <= dx2 < dx3" in err[0] and not bad.exists()
    assert main(["stability", "--scenario", "paper", "--set", "dt=3", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scenario.dt" in err[0] and not bad.exists()


def test_api_returns_the_typed_result():
    import ringsumo

    r = ringsumo.stability(ringsumo.load_scenario("sumo-twin"), "fs")
    assert isinstance(r, S.StabilityResult) and r.to_json()["controller"] == "fs"
    assert r.equilibrium.av_gap_m == [5.25]  # FollowerStopper's dx2


def _sinusoidal_leader(tmp_path, omega, amplitude, seconds, v_eq=15.0, dt=0.25):
    """A leader profile file with the speeds v_eq + amplitude sin(omega t) at every step (so the simulator's
    interpolation is exact). One file a frequency: scenarios with the same profile path share their speeds."""
    t = np.arange(int(seconds / dt) + 2) * dt
    path = tmp_path / f"leader_{omega:g}.csv"
    rows = "".join(f"{a!r},{v_eq + amplitude * math.sin(omega * a)!r}\n" for a in t.tolist())
    path.write_text("time_s,speed_mps\n" + rows)
    return str(path)


ROAD_SECONDS = 900.0  # [s]: the start-up transient (the leader's mean position offset) has left the platoon
FIT_PERIODS = 5  # periods at the end the amplitudes are fitted over


@pytest.mark.parametrize(
    "controller,omega,rtol",
    [("none", 0.119, 1e-3), ("none", 0.4, 1e-3), ("idm", 0.119, 1e-3), ("fs", 0.119, 1e-2)],
)
def test_road_transfer_matches_a_small_sinusoidal_leader(tmp_path, controller, omega, rtol):
    """The road's 41 vehicles (sumo-twin's drivers, one AV in the middle) behind a leader oscillating by
    0.01 m/s at omega (0.119 rad/s is near the largest amplification, 1.83; at 0.4 rad/s the platoon damps it
    to 0.004): the last vehicle's speed amplitude over the leader's, fitted over the last 5 periods of 900 s,
    is the predicted |G(omega)|, and its phase is G's.

    Tolerance 1e-3 relative for smooth controllers: the nonlinearity of a 0.01 m/s oscillation is of that
    order over the speeds' scale (measured 5e-6). FollowerStopper 1e-2: its equilibrium sits on its kink at
    gap dx2 (module docstring), which the oscillating gap crosses every period, so the one-sided
    linearisation is not the whole story (measured 0.34 % off)."""
    from ringsumo.ring import run

    lead = _sinusoidal_leader(tmp_path, omega, 0.01, ROAD_SECONDS)
    sc = load_scenario("road", {"leader_profile": lead, "horizon_steps": int(ROAD_SECONDS / 0.25)})
    r = S.analyse(sc, controller)
    sp = S.step_partials(sc, controller, r.params, r.av_indices, r.equilibrium)
    G = S.transfer_function(sp, sc.dt, np.array([omega]))[0]
    if omega == 0.119 and controller == "none":
        assert r.transfer.max_amplification == pytest.approx(abs(G), rel=2e-2)  # near the peak of the grid
    V = run(sc, controller).v
    t = np.arange(V.shape[0]) * sc.dt
    w = t >= t[-1] - FIT_PERIODS * 2 * math.pi / omega
    M = np.stack([np.sin(omega * t[w]), np.cos(omega * t[w]), np.ones(w.sum())], axis=1)
    last = np.linalg.lstsq(M, V[w, -1], rcond=None)[0]
    first = np.linalg.lstsq(M, V[w, 0], rcond=None)[0]
    ratio = complex(last[0], last[1]) / complex(
        first[0], first[1]
    )  # c sin + d cos = R sin(. + phi), R e^{i phi} = c + i d
    assert abs(ratio) == pytest.approx(abs(G), rel=rtol)
    assert abs(np.angle(ratio.conjugate() * G)) < 10 * rtol  # the phase lag too


def test_pipeline_section(tmp_path):
    """The pipeline's section from Table 1's parameters (here the defaults): every controller analysed or
    refused, the integrator table, the figure; forward Euler at 0.25 s grows faster than the ODE and SUMO's
    step slower (the integrator artefact the README reports)."""
    from ringsumo import pipeline
    from ringsumo.models.controllers import CONTROLLERS

    params = {c: list(CONTROLLERS[c].default_params) for c in pipeline.OPTIMISED}  # as Table 1's would be
    rec = pipeline.stage_stability(pipeline.PipelineConfig(), tmp_path, params).to_json()
    assert set(rec["controllers"]) == {"none", "fs", "linear", "idm"}
    assert "## 6. Linear stability" in rec["report_md"] and (tmp_path / "stability_eigenvalues.png").exists()
    g = {(i["flavour"], i["dt"]): i for i in rec["integrator"]}
    ode = g["forward-euler", 0.25]["continuous_growth_rate_per_s"]
    assert g["forward-euler", 0.25]["growth_rate_per_s"] > 2 * ode > 2 * g["sumo", 0.25]["growth_rate_per_s"]


def test_sweep_point_fields():
    """What a sweep records per point: the verdict and growth rate, or a note where there is no equilibrium."""
    from ringsumo.sweep.execute import stability_fields

    sc = load_scenario("paper")
    f = stability_fields(sc, "fs", np.array([1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 16.4, 1.0]), np.array([21]))
    assert f["stable"] is False and f["growth_rate_per_s"] > 0 and f["wave_number"] == 1
    f = stability_fields(sc, "fs", np.array([1.5, 1.0, 0.5, 6.0, 5.0, 7.0, 16.4, 1.0]), np.array([21]))
    assert f["stable"] is None and "dx1 <= dx2 < dx3" in f["stability_note"]


def test_fs_is_linearised_above_its_kink_wherever_it_sits():
    """FollowerStopper sits at the gap dx2, a boundary of its regions; the gap computed from positions must meet
    it from above wherever the AV is (vehicle 0 reads its gap across the seam; on a longer ring the positions'
    rounding is larger): on the region below, its gap gain is 20 times larger and the ring falsely explodes."""
    for n_av in (1, 3):
        sc = load_scenario(
            "paper", {"n_vehicles": 120, "n_av": n_av, "av_placement": "even", "stale_initial_headway": False}
        )
        r = S.analyse(sc, "fs")
        assert 0 in r.av_indices and 0 < r.growth_rate_per_s < 0.003


def _set_distance(a, b):
    """The largest distance from a point of either set to the other set."""
    return max(
        np.max(np.min(np.abs(a[:, None] - b[None, :]), axis=1)), np.max(np.min(np.abs(b[:, None] - a[None, :]), axis=1))
    )


@pytest.mark.parametrize(
    "controller,params",
    [("fs", None), ("linear", None), ("pi", None), ("idm", [20.0, 0.8, 2.0, 1.5, 2.0])],
)
def test_loop_solver_gives_the_dense_eigenvalues(controller, params):
    """The loop-transfer solver on the paper ring with one AV: every eigenvalue of the step and of the ODE is a
    dense one (to 1e-9) and the other way round; the AV's localised modes and the power sums included."""
    sc = load_scenario("paper")
    p = np.array(params if params is not None else S.get_controller(controller).default_params)
    av = np.array([21])
    eq = S.equilibrium(sc, controller, p, av)
    sp = S.step_partials(sc, controller, p, av, eq)
    J, A = S.jacobian(sp)
    for M, continuous in ((J, False), (A, True)):
        got = S.loop_eigenvalues(sp, continuous=continuous)
        assert got is not None
        assert _set_distance(got[0], np.linalg.eigvals(S.without_translation(M))) < 1e-9


def test_large_ring_with_an_av_uses_the_loop_solver():
    """210 vehicles, one FollowerStopper: the analysis goes through the loop transfer, and its least stable
    mode is the dense solver's; humans whose parameters all differ are too many kinds, and go dense."""
    sc = load_scenario("paper", {"n_vehicles": 210, "av_placement": "even", "stale_initial_headway": False})
    r = S.analyse(sc, "fs")
    assert r.method == "loop" and r.eigenvalues.size == 2 * 210 - 1
    sp = S.step_partials(sc, "fs", r.params, r.av_indices, r.equilibrium)
    dense = np.linalg.eigvals(S.without_translation(S.jacobian(sp)[0]))
    assert r.growth_rate_per_s == pytest.approx(math.log(np.abs(dense).max()) / sc.dt, rel=1e-9)
    varied = sc.replace(human_variation=(("T", 0.1),))
    none = np.zeros(0), np.zeros(0, np.int64)
    sp = S.step_partials(varied, "none", *none, S.equilibrium(varied, "none", *none))
    assert S.loop_eigenvalues(sp) is None
