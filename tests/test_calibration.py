"""Calibration of the humans' IDM (optimizer/calibration.py): the adjoint gradient against complex step through
the same compiled kernel, recovery of known heterogeneous drivers, and what a steady ring cannot identify."""

import numpy as np
import pytest

from ringsumo.optimizer.calibration import FIT_NAMES, CalibrationProblem, Observed, calibrate
from ringsumo.ring import run
from ringsumo.scenario import BUILTINS

SPREAD = tuple((f, 0.1) for f in FIT_NAMES)  # every fittable parameter 10 % apart from vehicle to vehicle


def _observed(sc, controller="none"):
    """The internal simulator's horizon of ``sc`` as observed trajectories, and the problem's ingredients."""
    r = run(sc, controller)
    L = None if sc.is_road else sc.length
    av = tuple(int(i) for i in r.av_idx) if controller != "none" else ()
    obs = Observed.from_positions(r.ring_x, r.v, sc.dt, sc.vehicle_length, L, av_index=av)
    return obs, r.system


def _problem(obs, system, humans, **kw):
    return CalibrationProblem(obs, system.flavour.CODE, system.form, humans, **kw)


def _complex_step(problem, p, h=1e-30):
    return np.array([problem.fit_loss(p + 1j * h * e).loss.imag / h for e in np.eye(len(p))])


CASES = [  # (base scenario, flavour, controller, geometry)
    ("paper", "forward-euler", "none", "ring"),
    ("sumo-twin", "sumo", "fs", "ring"),
    ("sumo-twin", "sumo-ballistic", "none", "ring"),
    ("paper", "forward-euler", "none", "road"),
]
# the road's calibration kernels are compiled for these tests alone (``warm --all`` calibrates the rings): the
# slow suite checks them
SLOW = {("paper", "forward-euler", "none", "road")}


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, marks=pytest.mark.slow) if c in SLOW else c for c in CASES],
    ids=["-".join(c) for c in CASES],
)
@pytest.mark.parametrize("mode", ["leader-replay", "platoon"])
@pytest.mark.parametrize("per_vehicle", [False, True])
def test_gradient_equals_complex_step(case, mode, per_vehicle):
    base, flavour, controller, geometry = case
    fields = dict(flavour=flavour, warmup_steps=6000, horizon_steps=160, human_variation=SPREAD)
    if geometry == "road":
        fields.update(geometry="road", n_vehicles=8, warmup_steps=200, stale_initial_headway=False)
    sc = BUILTINS[base].replace(**fields)
    obs, system = _observed(sc, controller)
    problem = _problem(obs, system, sc.human_table(), mode=mode, per_vehicle=per_vehicle, segment_steps=60)
    if per_vehicle:  # a handful of vehicles' parameters: every column would be 5 n complex rollouts
        problem = _problem(
            obs, system, sc.human_table(), mode=mode, per_vehicle=True, segment_steps=60, vehicles=[1, 2, 3]
        )
    p = problem.spec.x0 * 1.031  # off the data's parameters: a nonzero residual in every term
    g = problem.fit_loss_and_grad(p)
    cs = _complex_step(problem, p)
    assert g.loss == problem.fit_loss(p).loss  # the loss alone runs the bare IDM: the same number to the bit
    assert np.all(cs != 0.0)
    np.testing.assert_allclose(g.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())


def test_loss_is_zero_on_the_data_and_segments_restart_from_it():
    sc = BUILTINS["paper"].replace(warmup_steps=6000, horizon_steps=200, human_variation=SPREAD)
    obs, system = _observed(sc)
    for mode in ("leader-replay", "platoon"):
        truth = _problem(obs, system, sc.human_table(), mode=mode, per_vehicle=True)
        assert truth.fit_loss(truth.spec.x0).loss < 1e-18
    # a segment of one step is the data's state stepped once: shorter segments can only lower the platoon's loss
    wrong = sc.human_table() * np.array([1.05, 0.95, 1.05, 1.05, 1.05, 1.0])

    def loss(mode, k):
        q = _problem(obs, system, wrong, mode=mode, per_vehicle=True, segment_steps=k)
        return q.fit_loss(q.spec.x0)

    losses = [loss("platoon", k) for k in (200, 20, 1)]
    one_step = loss("leader-replay", 1)
    assert losses[0].loss > losses[1].loss > losses[2].loss
    assert losses[2].loss == pytest.approx(one_step.loss, rel=1e-12)  # one step: the leader is data in both


@pytest.mark.parametrize("mode", ["leader-replay", "platoon"])
def test_recovers_heterogeneous_drivers(mode):
    """From the simulator's own trajectories of drivers 10 % apart, per-vehicle fits from the scenario's base
    values find every vehicle's five parameters to 1e-6 (the wave excites them all). Three vehicles here (the
    rest replayed from the data in platoon mode); the whole ring in the slow test below."""
    sc = BUILTINS["paper"].replace(horizon_steps=800, human_variation=SPREAD)
    obs, system = _observed(sc)
    start = BUILTINS["paper"].human_table()
    problem = _problem(obs, system, start, mode=mode, per_vehicle=True, segment_steps=40, vehicles=[20, 21, 22])
    res = calibrate(problem, "local")
    truth = sc.human_table()[[20, 21, 22], :5]
    err = np.abs(res.humans[[20, 21, 22], :5] / truth - 1.0)
    assert err.max() <= 1e-6, err
    assert res.loss_after < 1e-9 * res.loss_before
    assert np.nanmax(res.rmse_speed_mps) < 1e-6 and res.overall_rmse_speed_before_mps > 0.01


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["leader-replay", "platoon"])
def test_recovers_the_whole_ring(mode):
    sc = BUILTINS["paper"].replace(horizon_steps=2000, human_variation=SPREAD)
    obs, system = _observed(sc)
    problem = _problem(obs, system, BUILTINS["paper"].human_table(), mode=mode, per_vehicle=True, segment_steps=40)
    res = calibrate(problem, "global", budget=48)
    err = np.abs(res.humans[:, :5] / sc.human_table()[:, :5] - 1.0)
    assert err.max() <= 1e-6, err.max(axis=0)


def test_a_steady_ring_identifies_one_combination():
    """On a ring at equilibrium every vehicle drives v_eq at the gap s_eq(v_eq) = (s0 + v T) / sqrt(1 -
    (v / v0)^delta), and a and b multiply terms that vanish there (the acceleration and v - v_leader): the
    trajectories depend on (v0, T, s0) through s_eq alone, and not on a or b at all. The Gauss-Newton matrix of
    the loss at the truth (its Hessian, the residuals being zero) has rank 1 on the five parameters."""
    sc = BUILTINS["paper"].replace(warmup_steps=0, horizon_steps=400, perturb_position=0.0, perturb_speed=0.0)
    obs, system = _observed(sc)
    problem = _problem(obs, system, sc.human_table(), mode="leader-replay")
    p = problem.spec.x0
    assert problem.fit_loss(p).loss < 1e-20
    # the Hessian by central differences of the exact gradient (which is linear in the offset here, to rounding)
    H = np.empty((5, 5))
    for j, e in enumerate(np.eye(5) * 1e-6 * p):
        H[j] = (problem.fit_loss_and_grad(p + e).grad - problem.fit_loss_and_grad(p - e).grad) / (2 * e[j])
    H = 0.5 * (H + H.T) * p[:, None] * p[None, :]  # in relative units: each parameter times its own size
    s = np.linalg.svd(H, compute_uv=False)
    assert s[1] < 1e-6 * s[0], s
    # the one direction it sees: the change of s_eq; along a and b nothing at all
    assert np.abs(H[3:, :]).max() < 1e-9 * s[0]


def test_a_vehicle_with_its_leader_alone_is_the_same_leader_replay_fit():
    """calibrate's per-vehicle leader-replay fits run on two columns (the leader and the vehicle): the same loss
    and gradient as the vehicle's part of the whole ring's, across the seam too (vehicle 0)."""
    sc = BUILTINS["paper"].replace(warmup_steps=6000, horizon_steps=200, human_variation=SPREAD)
    obs, system = _observed(sc)
    start = BUILTINS["paper"].human_table()
    for i in (0, 17):
        whole = _problem(obs, system, start, per_vehicle=True, segment_steps=50, vehicles=[i])
        two = _problem(obs, system, start, per_vehicle=True, segment_steps=50).pair(i)
        p = whole.spec.x0 * 1.02
        a, b = whole.fit_loss_and_grad(p), two.fit_loss_and_grad(p)
        assert a.loss > 0 and b.loss == pytest.approx(a.loss, rel=1e-12)
        np.testing.assert_allclose(b.grad, a.grad, rtol=1e-10)
