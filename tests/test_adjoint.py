"""The adjoint gradient against two independent methods: central finite differences and complex step."""

import numpy as np
import pytest

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad, segment_length
from ringsumo.optimizer.loss import objective
from ringsumo.optimizer.optimize import make_fun, make_loss, optimize
from ringsumo.ring import Horizon, RingSystem, rollout, warmup
from ringsumo.scenario import BUILTINS

STEPS = 240


def _setup(flavour, controller):
    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    sc = base.replace(
        flavour=flavour,
        warmup_steps=9000,
        horizon_steps=STEPS,
        stale_initial_headway=base.stale_initial_headway and flavour == "forward-euler",
    )
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, controller, w.av_idx)
    p = np.array(CONTROLLERS[controller].x0) * 1.013  # off the round start values, away from kinks
    if controller == "pi":
        # PI's start tracks its command in one step (k = 1/dt) and so rides its acceleration clamp, whose kinks
        # a finite difference straddles; a gentler gain keeps the states on one side of them
        p[-1] = 1.013
    return Horizon(system, w.x, w.v, STEPS), w, p


def _complex_step(problem, w, p, h=1e-30):
    g = np.zeros(len(p))
    for j in range(len(p)):
        pc = p.astype(complex)
        pc[j] += 1j * h
        X, V = rollout(problem, pc)
        g[j] = objective(V, problem.system.gaps(X)).imag / h
    return g


def _central_fd(problem, w, p, rel=1e-5):
    g = np.zeros(len(p))
    for j in range(len(p)):
        h = rel * max(1.0, abs(p[j]))
        e = np.zeros(len(p))
        e[j] = h
        g[j] = (loss_and_grad(problem, p + e).loss - loss_and_grad(problem, p - e).loss) / (2 * h)
    return g


FLAVOURS = ["forward-euler", "sumo", "sumo-ballistic"]
CONTROLLERS_OPT = ["fs", "linear", "idm", "pi"]


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("controller", CONTROLLERS_OPT)
def test_adjoint_matches_complex_step_and_finite_differences(flavour, controller):
    system, w, p = _setup(flavour, controller)
    r = loss_and_grad(system, p)
    cs = _complex_step(system, w, p)
    np.testing.assert_allclose(r.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())
    fd = _central_fd(system, w, p)
    assert np.linalg.norm(fd - r.grad) / np.linalg.norm(r.grad) <= 1e-6


def test_checkpointed_gradient_equals_stored():
    system, w, p = _setup("sumo", "fs")
    full = loss_and_grad(system, p)
    small = loss_and_grad(system, p, memory_budget_mb=0.02)
    assert small.segment_steps < STEPS and full.segment_steps == STEPS
    np.testing.assert_allclose(small.grad, full.grad, rtol=1e-12)
    assert small.loss == pytest.approx(full.loss, rel=1e-12)
    assert small.stored_mb < full.stored_mb


def test_segment_length_respects_budget():
    system, w, p = _setup("forward-euler", "fs")
    assert segment_length(system, 100_000, 1.0) < 100_000
    assert segment_length(system, 5000, 512.0) == 5000


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
def test_batched_parameter_sets_equal_unbatched(flavour):
    system, w, p = _setup(flavour, "fs")
    P = np.stack([p, p * 0.97, p * 1.02])
    rb = loss_and_grad(system, P)
    for b in range(3):
        r = loss_and_grad(system, P[b])
        assert rb.loss[b] == r.loss
        np.testing.assert_array_equal(rb.grad[b], r.grad)


def test_scipy_fun_interface():
    system, w, p = _setup("forward-euler", "idm")
    fun = make_fun(system)
    f, g = fun(p)
    assert isinstance(f, float) and g.shape == p.shape and fun.n_evals == 1


def test_finite_difference_baseline_runs_forward_only():
    """The benchmark's jac=None run: each evaluation is one rollout giving the adjoint's very loss, scipy takes
    P + 1 of them per gradient, and it ends where the adjoint run ends on a smooth controller."""
    system, w, p = _setup("forward-euler", "idm")
    loss = make_loss(system)
    assert loss(p) == loss_and_grad(system, p).loss and loss.n_evals == 1
    fd = optimize(system, x0=p, jac=False, maxiter=3)
    ad = optimize(system, x0=p, jac=True, maxiter=3)
    assert fd.n_evals % (len(p) + 1) == 0 and fd.n_evals >= 2 * (len(p) + 1)
    assert fd.objective < loss(p) and ad.objective < loss(p)
    np.testing.assert_allclose(fd.params, ad.params, rtol=1e-4)
    # time to a target objective, from the per-iteration history
    walls = [h[3] for h in ad.history]
    assert walls == sorted(walls) and ad.time_to(np.inf) == walls[0] and ad.time_to(-np.inf) is None
    assert ad.time_to(ad.history[-1][1]) <= walls[-1]


def _per_av_setup(flavour, controller, k=3):
    p = np.array(CONTROLLERS[controller].x0) * 1.013
    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    sc = base.replace(
        flavour=flavour,
        warmup_steps=9000,
        horizon_steps=STEPS,
        n_av=k,
        av_placement="even",
        stale_initial_headway=base.stale_initial_headway and flavour == "forward-euler",
    )
    w = warmup(sc)
    shared = Horizon(RingSystem.from_scenario(sc, controller, w.av_idx), w.x, w.v, STEPS)
    per_av = Horizon(RingSystem.from_scenario(sc.replace(av_policy="per-av"), controller, w.av_idx), w.x, w.v, STEPS)
    return shared, per_av, w, p


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
@pytest.mark.parametrize("controller", CONTROLLERS_OPT)
def test_per_av_parameters(flavour, controller):
    """Each AV its own parameters: the same run as shared ones when the rows agree, and an exact gradient
    per AV (complex step) when they differ."""
    shared, per_av, w, p = _per_av_setup(flavour, controller)
    k = len(per_av.system.av_idx)
    assert per_av.spec.n_params == k * len(p)
    assert per_av.spec.param_names[0] == f"{shared.spec.param_names[0]}@{per_av.system.av_idx[0]}"
    rs = loss_and_grad(shared, p)
    rp = loss_and_grad(per_av, np.tile(p, k))
    assert rp.loss == rs.loss
    np.testing.assert_allclose(
        rp.grad.reshape(k, -1).sum(axis=0), rs.grad, rtol=1e-12, atol=1e-12 * np.abs(rs.grad).max()
    )
    rng = np.random.default_rng(3)
    q = np.tile(p, k) * (1.0 + 0.01 * rng.normal(size=k * len(p)))
    g = loss_and_grad(per_av, q).grad
    cs = np.zeros_like(q)
    for j in range(len(q)):
        qc = q.astype(complex)
        qc[j] += 1e-30j
        X, V = rollout(per_av, qc)
        cs[j] = objective(V, per_av.system.gaps(X)).imag / 1e-30
    np.testing.assert_allclose(g, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())
    # the AVs' parameters really are their own: moving one AV's changes the loss
    assert np.count_nonzero(g.reshape(k, -1)) > len(p)
    Q = np.stack([q, np.tile(p, k)])
    rb = loss_and_grad(per_av, Q)
    assert rb.loss[1] == rs.loss
    np.testing.assert_array_equal(rb.grad[0], g)


def test_global_search_never_loses_to_local_and_is_deterministic():
    """CMA-ES then adjoint L-BFGS-B from the best points and from x0: at most the local result, the same for
    the same seed, one progress call per generation."""
    from ringsumo.optimizer.global_search import global_optimize

    for controller in ("fs", "idm"):
        problem, w, p = _setup("forward-euler", controller)
        local = optimize(problem)
        calls = []
        g1 = global_optimize(problem, budget=240, popsize=24, progress=lambda *a, calls=calls: calls.append(a))
        g2 = global_optimize(problem, budget=240, popsize=24)
        assert g1.objective <= local.objective
        np.testing.assert_array_equal(g1.params, g2.params)
        assert g1.objective == g2.objective and g1.method == "global"
        assert len(calls) == 10 and [c[3] for c in calls] == list(range(24, 241, 24))
        assert all(calls[i][1] >= calls[i + 1][1] for i in range(9))  # best so far never rises
        lo, hi = np.array(problem.spec.bounds).T
        assert np.all(g1.params >= lo) and np.all(g1.params <= hi)
        assert g1.n_rollouts == 240 and g1.n_evals == 240 + g1.n_gradients


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
def test_adjoint_with_heterogeneous_drivers(flavour):
    """Per-vehicle IDM parameters: the gradient still matches complex step."""
    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    sc = base.replace(
        flavour=flavour,
        warmup_steps=6000,
        horizon_steps=STEPS,
        human_seed=2,
        human_variation=(("T", 0.1), ("a", 0.1), ("v0", 0.05)),
        stale_initial_headway=base.stale_initial_headway and flavour == "forward-euler",
    )
    w = warmup(sc)
    problem = Horizon(RingSystem.from_scenario(sc, "fs", w.av_idx), w.x, w.v, STEPS)
    assert len(np.unique(problem.system.humans[0, :, 1])) == sc.n_vehicles
    p = np.array(CONTROLLERS["fs"].x0) * 1.013
    r = loss_and_grad(problem, p)
    cs = _complex_step(problem, w, p)
    np.testing.assert_allclose(r.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())
