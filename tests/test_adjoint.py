"""The adjoint gradient against two independent methods: central finite differences and complex step."""

import numpy as np
import pytest

from optimizer.adjoint import loss_and_grad, segment_length
from optimizer.loss import objective
from optimizer.optimize import make_fun, make_loss, optimize
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.scenario import BUILTINS
from ringsumo.simulate import RingSystem, rollout, warmup

STEPS = 240


def _setup(flavour, controller):
    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    sc = base.replace(flavour=flavour, warmup_steps=9000, horizon_steps=STEPS,
                      stale_initial_headway=base.stale_initial_headway and flavour == "forward-euler")
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, controller, w.av_idx)
    p = np.array(CONTROLLERS[controller].x0) * 1.013  # off the round start values, away from kinks
    return system, w, p


def _complex_step(system, w, p, h=1e-30):
    g = np.zeros(len(p))
    for j in range(len(p)):
        pc = p.astype(complex)
        pc[j] += 1j * h
        X, V = rollout(system, w.x, w.v, STEPS, pc)
        g[j] = objective(V, system.gaps(X)).imag / h
    return g


def _central_fd(system, w, p, rel=1e-5):
    g = np.zeros(len(p))
    for j in range(len(p)):
        h = rel * max(1.0, abs(p[j]))
        e = np.zeros(len(p))
        e[j] = h
        g[j] = (loss_and_grad(system, w.x, w.v, p + e, STEPS).loss - loss_and_grad(system, w.x, w.v, p - e, STEPS).loss) / (2 * h)
    return g


FLAVOURS = ["forward-euler", "sumo", "sumo-ballistic"]
CONTROLLERS_OPT = ["fs", "linear", "idm"]


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("controller", CONTROLLERS_OPT)
def test_adjoint_matches_complex_step_and_finite_differences(flavour, controller):
    system, w, p = _setup(flavour, controller)
    r = loss_and_grad(system, w.x, w.v, p, STEPS)
    cs = _complex_step(system, w, p)
    np.testing.assert_allclose(r.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())
    fd = _central_fd(system, w, p)
    assert np.linalg.norm(fd - r.grad) / np.linalg.norm(r.grad) <= 1e-6


def test_checkpointed_gradient_equals_stored():
    system, w, p = _setup("sumo", "fs")
    full = loss_and_grad(system, w.x, w.v, p, STEPS)
    small = loss_and_grad(system, w.x, w.v, p, STEPS, memory_budget_mb=0.02)
    assert small.segment_steps < STEPS and full.segment_steps == STEPS
    np.testing.assert_allclose(small.grad, full.grad, rtol=1e-12)
    assert small.loss == pytest.approx(full.loss, rel=1e-12)
    assert small.stored_mb < full.stored_mb


def test_segment_length_respects_budget():
    system, w, p = _setup("forward-euler", "fs")
    assert segment_length(system, (41,), 8, 100_000, 1.0) < 100_000
    assert segment_length(system, (41,), 8, 5000, 512.0) == 5000


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
def test_batched_parameter_sets_equal_unbatched(flavour):
    system, w, p = _setup(flavour, "fs")
    P = np.stack([p, p * 0.97, p * 1.02])
    rb = loss_and_grad(system, w.x, w.v, P, STEPS)
    for b in range(3):
        r = loss_and_grad(system, w.x, w.v, P[b], STEPS)
        assert rb.loss[b] == r.loss
        np.testing.assert_array_equal(rb.grad[b], r.grad)


def test_scipy_fun_interface():
    system, w, p = _setup("forward-euler", "idm")
    fun = make_fun(system, w.x, w.v, STEPS)
    f, g = fun(p)
    assert isinstance(f, float) and g.shape == p.shape and fun.n_evals == 1


def test_finite_difference_baseline_runs_forward_only():
    """The benchmark's jac=None run: each evaluation is one rollout giving the adjoint's very loss, scipy takes
    P + 1 of them per gradient, and it ends where the adjoint run ends on a smooth controller."""
    system, w, p = _setup("forward-euler", "idm")
    loss = make_loss(system, w.x, w.v, STEPS)
    assert loss(p) == loss_and_grad(system, w.x, w.v, p, STEPS).loss and loss.n_evals == 1
    fd = optimize(system, w.x, w.v, STEPS, x0=p, jac=False, maxiter=3)
    ad = optimize(system, w.x, w.v, STEPS, x0=p, jac=True, maxiter=3)
    assert fd.n_evals % (len(p) + 1) == 0 and fd.n_evals >= 2 * (len(p) + 1)
    assert fd.objective < loss(p) and ad.objective < loss(p)
    np.testing.assert_allclose(fd.params, ad.params, rtol=1e-4)
