"""The batches laid out for SIMD (ringsumo.soa) against the per-ring kernels they stand in for: the same losses,
mean speeds, minimum gaps and recorded states, to the bit, for every built-in controller, drivers that differ,
blocks shared among the cores, and states whose headway penalty is active."""

import numpy as np
import pytest

from ringsumo import kernels, soa
from ringsumo._jit import over_rings
from ringsumo.errors import ConfigError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer import loss as L
from ringsumo.ring import Horizon, RingSystem, warmup
from ringsumo.scenario import BUILTINS

SPREAD = (("T", 0.2), ("a", 0.2), ("b", 0.2), ("s0", 0.2), ("v0", 0.1))  # delta stays 4: the SIMD path
B = 19  # not a multiple of any vector width, and more than one block of rings a core


def problem(controller: str, steps: int = 400):
    sc = BUILTINS["paper"].replace(warmup_steps=3000, horizon_steps=steps, human_variation=SPREAD)
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, controller, w.av_idx)
    rng = np.random.default_rng(7)
    x0 = np.tile(w.x, (B, 1))
    v0 = np.clip(w.v + rng.uniform(-0.5, 0.5, (B, w.v.size)), 0.0, None)
    x0[3, 5] = x0[3, 4] - sc.vehicle_length - 0.05  # ring 3 starts with a gap of 5 cm: the penalty's branch
    return Horizon(system, x0, v0, steps)


def params(controller: str) -> np.ndarray:
    spec = CONTROLLERS[controller]
    if not spec.x0:
        return None
    rng = np.random.default_rng(3)
    return np.array(spec.x0) * (1.0 + 0.2 * rng.uniform(-1, 1, (B, len(spec.x0))))


def per_ring_loss(h, p, parallel):
    rings, x0, v0 = h.kernel_input(p)
    F, ms, mg = np.empty(B), np.empty(B), np.empty(B)
    over_rings(L.horizon_loss[h.system.choice], B, rings, x0, v0, h.steps, F, ms, mg, parallel=parallel)
    return F, ms, mg


@pytest.mark.parametrize("controller", ["none", "fs", "pi", "linear", "idm", "mlp"])
def test_simd_loss_and_rollout_equal_the_per_ring_kernels_to_the_bit(controller):
    h = problem(controller)
    p = params(controller)
    rings, x0, v0 = h.kernel_input(p)
    assert soa.applies(h.system.choice, rings, B) and L.soa_applies(h.system, rings, B)
    r = L.loss(h, p)
    assert (soa.CHOICE in L.soa_loss.made) and np.isfinite(r.loss).all()
    for parallel in (False, True):  # the per-ring kernels serial, and in blocks on the cores
        F, ms, mg = per_ring_loss(h, p, parallel)
        assert np.array_equal(r.loss, F) and np.array_equal(r.mean_speed, ms) and np.array_equal(r.min_gap, mg)
    for parallel in (False, True):  # the SIMD kernel in blocks too
        F, ms, mg = np.empty(B), np.empty(B), np.empty(B)
        over_rings(L.soa_loss[soa.CHOICE], B, rings, x0, v0, h.steps, F, ms, mg, parallel=parallel)
        assert np.array_equal(r.loss, F) and np.array_equal(r.min_gap, mg)
    assert r.min_gap.min() < L.PENALTY_GAP  # the penalty's ring-by-ring branch ran
    for record in (True, False):
        X, V = h.rollout(p, record=record)
        T = h.steps + 1 if record else 1
        XR, VR = np.empty((T, B, h.system.n)), np.empty((T, B, h.system.n))
        kernels.rollout[h.system.choice](rings, x0, v0, h.steps, XR, VR)
        assert np.array_equal(X, XR if record else XR[0]) and np.array_equal(V, VR if record else VR[0])


def test_what_is_not_laid_out_for_simd_runs_per_ring():
    h = problem("fs", steps=50)
    p = params("fs")
    rings, _, _ = h.kernel_input(p)
    choice = h.system.choice
    assert not soa.applies(choice, rings, soa.SOA_MIN_RINGS - 1)  # too few rings
    assert not soa.applies(choice, h.kernel_input(p + 0j)[0], B)  # a complex step
    odd = rings._replace(hp=rings.hp.copy())
    odd.hp[0, 2, 5] = 3.5  # one driver's delta is not 4: C's pow, per ring
    assert not soa.applies(choice, odd, B)
    twin = RingSystem.from_scenario(BUILTINS["sumo-twin"], "fs", (0,))
    assert not soa.applies(twin.choice, twin.rings(np.zeros((B, 1, 3))), B)
    with pytest.raises(ConfigError, match="choice: SIMD batches are laid out for forward-euler, paper IDM, ring"):
        soa.rollout[twin.choice]
    # a loss term beyond the paper's: the per-ring loss, which sums it
    sc = BUILTINS["paper"].replace(warmup_steps=3000, horizon_steps=50, brake_weight=1.0)
    hb = Horizon(RingSystem.from_scenario(sc, "fs", h.system.av_idx), h.x0, h.v0, 50)
    assert not L.soa_applies(hb.system, hb.kernel_input(p)[0], B)
