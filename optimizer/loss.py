"""The paper's loss, summed over the recorded states of the horizon (t = 0 .. N, the initial one included):

    F = sum_t l(s_t),   l(s_t) = sum_i (v_i,t - vbar_i)^2 - vbar_i + P(gap_i,t)

vbar_i is vehicle i's mean speed over the horizon. The first term punishes speed oscillation, the second
rewards speed. P is the headway penalty, exactly zero for normal gaps and growing exponentially below a
threshold:

    P(s) = w (2^(-5 (s - s_p)) - 1)   for s < s_p,   0 otherwise,   s_p = 0.2 m, w = 10^4

It is continuous at s_p (so the objective has no jump) and doubles every 0.2 m the gap shrinks further; its
job is to push the optimiser away from parameter sets that crash, not to shape normal driving, which is why it
is zero above 0.2 m: a controller that never comes that close pays nothing. The weight is set against the
size of the rest of the loss (about 10^6 on the paper's horizon): with w = 1 a crash was cheaper than the
speed it bought, and a sweep found FollowerStopper parameters that drove AVs through their leaders; with
10^4 one step at zero gap costs as much as a mean-speed loss of about 0.05 m/s over the horizon.

The sums run in one pass over the states: per vehicle s1 = sum_t v and s2 = sum_t v^2, so that
sum_t (v - vbar)^2 = s2 - s1 vbar (in float64 this loses about 3 of 16 digits to cancellation on the paper's
horizon, far below anything the optimiser resolves).

Gradient w.r.t. the speeds: dF/dv_i,t = 2 (v_i,t - vbar_i) - 1 (the vbar-dependence of the first term sums to
zero); w.r.t. the gaps: P'(gap).

The energy term (issue 23; the scenario's ``energy_weight`` w [1/g], kernels.Rings.energy): with w > 0,

    F_E = F + w sum_t sum_i E(v_i,t+1, (v_i,t+1 - v_i,t) / dt) dt / 1000,

the ring's fuel over the horizon in g (ringsumo.models.energy: SUMO's model, E in mg/s, at the speed a step
ends in and the step's acceleration, as SUMO's emission device and ringsumo.metrics.energy count it: the loss
weighs the fuel that is reported). It depends on the recorded speeds alone, two consecutive states a step, so
its gradient is two state partials a step (adjoint.py); the acceleration's own partials are not needed. With
w = 0 nothing is computed and F is the paper's loss to the bit.

The hard-braking term (issue 29; the scenario's ``brake_weight`` w_h [s^4/m^2] and ``brake_decel`` a_h [m/s^2],
after the fuel row in kernels.Rings.energy): with w_h > 0,

    F_H = F + w_h sum_t sum_i max(0, (v_i,t - v_i,t+1) / dt - a_h)^2,

every vehicle's braking beyond a_h in every step, squared: the stress matrix counts the brakings beyond 4.5
m/s^2 as hard. Like the energy it is a term of two consecutive states (``step_terms``), with a partial at each.

The time-to-collision term (issue 29; ``ttc_weight`` w_T [m^2/s^4] and ``ttc_min`` tau [s], last in
kernels.Rings.energy): with w_T > 0,

    F_T = F + w_T sum_t sum_i max(0, tau - gap_i,t / (v_i,t - v_l(i),t))^2   where v_i,t > v_l(i),t,

every vehicle closing in on its leader l(i) with less than tau seconds to collision, squared: a term of one
state (``state_terms``), with partials by the gap, the own and the leader's speed. A negative gap (a collision)
closing in counts as more than tau short.
"""

from __future__ import annotations

import math

import numpy as np

import ringsumo.soa as soa
from ringsumo._jit import PARALLEL_MIN_RINGS, check_cache, njit, over_rings, specialise
from ringsumo.kernels import (
    LOSS_TERMS,
    accelerations,
    advance,
    check_choice,
    cut_in,
    cut_in_at,
    lead_accel,
    leader_gap,
    put,
    start_held,
)
from ringsumo.models._piecewise import re
from ringsumo.models.energy import ROW, step_energy, step_energy_grad
from ringsumo.ring import Members

PENALTY_GAP = 0.2  # s_p [m]: below it the penalty starts
PENALTY_RATE = 5.0  # [1/m] in 2^(-rate (s - s_p))
PENALTY_WEIGHT = 1.0e4  # w
_LN2 = math.log(2.0)


@njit
def penalty(gap):
    if re(gap) < PENALTY_GAP:
        return PENALTY_WEIGHT * (np.exp(-PENALTY_RATE * _LN2 * (gap - PENALTY_GAP)) - 1.0)
    return 0.0 * gap


@njit
def penalty_grad(gap):
    if re(gap) < PENALTY_GAP:
        return -PENALTY_WEIGHT * PENALTY_RATE * _LN2 * np.exp(-PENALTY_RATE * _LN2 * (gap - PENALTY_GAP))
    return 0.0 * gap


@njit
def speed_grad(v, vbar):
    """dF/dv at one vehicle-state."""
    return 2.0 * (v - vbar) - 1.0


@njit
def accumulate(v, g, s1, s2):
    """Add one state's speeds to the per-vehicle sums s1 (of v) and s2 (of v^2); return its penalty.

    The one place the loss is summed: the rollout's running loss, the loss of recorded states and the adjoint's
    forward pass all add in the same order (time, then vehicles), so their losses agree to the bit."""
    pen = 0.0 * v[0]
    for i in range(v.shape[0]):
        s1[i] += v[i]
        s2[i] += v[i] * v[i]
        pen += penalty(g[i])
    return pen


TTC = ROW + 3  # the time-to-collision term's weight in Rings.energy; its threshold follows


@njit
def ttc_partials(w, tau, g, v, vl):
    """w max(0, tau - g / c)^2 of a vehicle closing in on its leader (c = v - vl > 0), and its partials by the
    gap g and the closing speed c (by v: that, by vl: minus that)."""
    c = v - vl
    if re(c) > 0.0:
        short = tau - g / c
        if re(short) > 0.0:
            return w * (short * short), (-2.0 * w) * short / c, (2.0 * w) * short * g / (c * c)
    z = 0.0 * (g + c)
    return z, z, z


@njit
def state_terms(E, v, g):
    """The loss's terms of one state beyond the paper's: the time-to-collision term, where its weight is set
    (vehicle i's leader is i - 1, vehicle 0's the last: a road's first vehicle has a gap nothing closes)."""
    tot = 0.0 * v[0]
    w = E[TTC]
    if w != 0.0:
        tau, n = E[TTC + 1], v.shape[0]
        for i in range(n):
            tot += ttc_partials(w, tau, g[i], v[i], v[i - 1 if i > 0 else n - 1])[0]
    return tot


@njit
def energy_term(w, c, dt, v_before, v, skip=-1):
    """w x the ring's fuel [g] of the step that took speeds v_before to v (c: the fuel row of Rings.energy), but
    vehicle ``skip``'s."""
    tot = 0.0 * v[0]
    for i in range(v.shape[0]):
        if i != skip:
            tot += step_energy(v_before[i], v[i], dt, c)
    return w * (tot / 1000.0)


@njit
def energy_term_grad(w, c, dt, v_before, v, i):
    """d energy_term / d v_before[i], d energy_term / d v[i]."""
    gb, gv = step_energy_grad(v_before[i], v[i], dt, c)
    return w * (gb / 1000.0), w * (gv / 1000.0)


@njit
def braking_term(w, a_hard, dt, v_before, v, skip=-1):
    """w x sum_i max(0, d_i - a_hard)^2, d_i = (v_before_i - v_i) / dt the step's deceleration [m/s^2], but
    vehicle ``skip``'s."""
    tot = 0.0 * v[0]
    for i in range(v.shape[0]):
        e = (v_before[i] - v[i]) / dt - a_hard
        if re(e) > 0.0 and i != skip:
            tot += e * e
    return w * tot


@njit
def braking_term_grad(w, a_hard, dt, v_before, v, i):
    """d braking_term / d v_before[i], d braking_term / d v[i]."""
    e = (v_before[i] - v[i]) / dt - a_hard
    if re(e) > 0.0:
        d = 2.0 * w * e / dt
        return d, -d
    z = 0.0 * e
    return z, z


@njit
def has_step_terms(E):
    """Whether the loss has a term of consecutive states (energy, hard braking): Rings.energy's weights."""
    return E[0] != 0.0 or E[ROW + 1] != 0.0


@njit
def step_terms(E, dt, v_before, v, skip=-1):
    """The loss's terms of the step v_before -> v: the fuel (weight E[0], the class's row E[1 : ROW + 1]) and the
    hard braking (weight E[ROW + 1] beyond E[ROW + 2] m/s^2), each only where its weight is set. Vehicle
    ``skip`` (the one a cut-in moved in this step: ringsumo.kernels.cut_in) has none: its step was a jump, not
    driving."""
    tot = 0.0 * v[0]
    if E[0] != 0.0:
        tot += energy_term(E[0], E[1 : ROW + 1], dt, v_before, v, skip)
    if E[ROW + 1] != 0.0:
        tot += braking_term(E[ROW + 1], E[ROW + 2], dt, v_before, v, skip)
    return tot


@njit
def step_terms_grad(E, dt, v_before, v, i):
    """d step_terms / d v_before[i], d step_terms / d v[i]."""
    gb = gv = 0.0 * v[i]
    if E[0] != 0.0:
        gb, gv = energy_term_grad(E[0], E[1 : ROW + 1], dt, v_before, v, i)
    if E[ROW + 1] != 0.0:
        hb, hv = braking_term_grad(E[ROW + 1], E[ROW + 2], dt, v_before, v, i)
        gb, gv = gb + hb, gv + hv
    return gb, gv


@njit
def finish(s1, s2, pen, n_states):
    """F from the sums: sum_i (s2_i - s1_i vbar_i) - N sum_i vbar_i + penalty, vbar_i = s1_i / N."""
    sq = 0.0 * s1[0]
    sv = 0.0 * s1[0]
    for i in range(s1.shape[0]):
        vb = s1[i] / n_states
        sq += s2[i] - s1[i] * vb
        sv += vb
    return sq - n_states * sv + pen


@njit
def objective_of(V, G, E, dt, moved, F):
    """F[b] of recorded speeds V and gaps G (N+1, B, n); E: the energy field of the record (Rings.energy), dt [s]
    the step; moved[t, b]: the vehicle a cut-in moved in step t (-1: none). Summed in the rollout's order (the
    energy of a step before the state it ends in)."""
    T, B, n = V.shape
    for b in range(B):
        s1 = np.zeros(n, V.dtype)
        s2 = np.zeros(n, V.dtype)
        pen = 0.0 * V[0, b, 0]
        for t in range(T):
            if t > 0 and has_step_terms(E):
                pen += step_terms(E, dt, V[t - 1, b], V[t, b], moved[t - 1, b])
            pen += accumulate(V[t, b], G[t, b], s1, s2)
            pen += state_terms(E, V[t, b], G[t, b])
        F[b] = finish(s1, s2, pen, T)


def objective(V, G, system=None, moved=None):
    """F for recorded speeds V and gaps G of shape (N+1, n) or (N+1, B, n); returns a float or shape (B,).
    ``system`` (ringsumo.ring.RingSystem): the run's, for the energy term of its scenario (none: the paper's
    loss). ``moved``: the vehicle a cut-in moved in each step, (N,) or (N, B), -1 for none
    (ringsumo.ring.Horizon.moved); None: no cut-in."""
    V, G = np.asarray(V), np.asarray(G)
    V3, G3 = (V[:, None], G[:, None]) if V.ndim == 2 else (V, G)
    dtype = np.result_type(V3, G3)
    F = np.empty(V3.shape[1], dtype)
    E = system.energy if system is not None else np.zeros(LOSS_TERMS)  # no term: every weight 0
    dt = system.dt if system is not None else 1.0
    M = np.full((max(V3.shape[0] - 1, 0), V3.shape[1]), -1, np.int64)
    if moved is not None:
        M[:] = np.asarray(moved, np.int64).reshape(M.shape[0], -1)
    objective_of(np.ascontiguousarray(V3, dtype), np.ascontiguousarray(G3, dtype), E, float(dt), M, F)
    return F[0] if V.ndim == 2 else F


@specialise(check_choice, calls={"accelerations": accelerations, "advance": advance}, what="the loss")
def horizon_loss(flavour, form, geo):
    def horizon_loss(rings, x0, v0, steps, F, mean_speed, min_gap, b0, b1):
        """F, mean speed and minimum gap of the horizons of rings b = b0 .. b1 - 1 of a batch from (x0[b], v0[b])
        (``rings``: ringsumo.kernels.Rings), one ring after the other, each by one forward pass that keeps
        nothing but the running sums: what a population method or finite differences call. A batch (a
        population, probes, several starts) shares its rings among the cores in blocks of rings
        (ringsumo._jit.over_rings), each block by this very kernel, so batched losses equal unbatched ones to
        the bit (benchmarks/bench_simulator.py measures what the cores gain)."""
        n = x0.shape[1]
        E, dt = rings.energy, rings.dt  # the terms of consecutive states: energy, braking (module docstring)
        terms = has_step_terms(E)
        for b in range(b0, b1):
            x, v = x0[b].copy(), v0[b].copy()
            a, g = np.empty_like(x), np.empty_like(x)
            start_held(form, rings, b, a)
            far = np.empty(n, np.int64)
            s1, s2 = np.zeros_like(x), np.zeros_like(x)
            pen = 0.0 * x[0]
            mg = np.inf
            v_before = np.empty_like(v)
            cuts = rings.cut_ins[b]
            for t in range(steps + 1):
                if t < steps:
                    accelerations(rings, b, x, v, a, g, far, lead_accel(geo, rings, t, v[0]), t)
                else:
                    for i in range(n):
                        g[i] = leader_gap(geo, rings, b, x, i)
                pen += accumulate(v, g, s1, s2)
                pen += state_terms(E, v, g)
                for i in range(n):
                    mg = min(mg, re(g[i]))
                if t < steps:
                    if terms:
                        put(v_before, v)
                    advance(rings, b, x, v, a)
                    e = cut_in_at(cuts, t)
                    moved = cut_in(geo, rings, b, x, v, e) if e >= 0 else -1
                    if terms:  # added to the penalty's sum: both enter F as they are
                        pen += step_terms(E, dt, v_before, v, moved)
            F[b] = finish(s1, s2, pen, steps + 1)
            mean_speed[b] = re(s1.sum()) / ((steps + 1) * n)
            min_gap[b] = mg

    return horizon_loss


@specialise(soa.check_soa, what="the SIMD loss")
def soa_loss(flavour, form, geo):
    def soa_loss(rings, x0, v0, steps, F, mean_speed, min_gap, b0, b1):
        """:func:`horizon_loss` of rings b0 .. b1 - 1 laid out across rings for SIMD (ringsumo.soa): each ring's
        sums in horizon_loss's order, so the losses are the same to the bit. For records whose loss is the paper's
        (no term beyond it: :func:`soa_applies`). The penalty's exponential is not vectorisable: the vector loop
        adds 0 x gap, which is the penalty wherever the gap is at or above PENALTY_GAP, and a ring with a gap
        below it in a state has that state's penalty summed again, ring by ring, in horizon_loss's order."""
        n, w = x0.shape[1], b1 - b0
        X, V, A, G, HP, L = soa.block(n, w)
        soa.load(rings, x0, v0, b0, b1, X, V, HP, L)
        s1, s2 = np.zeros((n, w)), np.zeros((n, w))
        pen, mg, pl = np.empty(w), np.full(w, np.inf), np.empty(w)
        low = np.empty(w, np.bool_)
        for c in range(w):
            pen[c] = 0.0 * x0[b0 + c, 0]
        for t in range(steps + 1):
            if t < steps:
                soa.accelerations(rings, b0, X, V, A, G, HP, L)
            else:
                soa.gaps(rings, X, G, L, w)
            for c in range(w):  # accumulate: the state's penalty, starting at 0 x v_0
                pl[c] = 0.0 * V[0, c]
                low[c] = False
            for i in range(n):
                for c in range(w):
                    vi, gi = V[i, c], G[i, c]
                    s1[i, c] += vi
                    s2[i, c] += vi * vi
                    pl[c] += 0.0 * gi
                    low[c] = low[c] | (gi < PENALTY_GAP)
                    mg[c] = min(mg[c], gi)
            for c in range(w):
                if low[c]:  # (rare) the state's penalty again, vehicle by vehicle, with its exponentials
                    q = 0.0 * V[0, c]
                    for i in range(n):
                        q += penalty(G[i, c])
                    pl[c] = q
                pen[c] += pl[c]
                pen[c] += 0.0 * V[0, c]  # state_terms, with no weight: 0 x v_0
            if t < steps:
                soa.advance(rings, X, V, A, L, w)
        c1, c2 = np.empty(n), np.empty(n)
        for c in range(w):
            for i in range(n):
                c1[i], c2[i] = s1[i, c], s2[i, c]
            F[b0 + c] = finish(c1, c2, pen[c], steps + 1)
            mean_speed[b0 + c] = c1.sum() / ((steps + 1) * n)
            min_gap[b0 + c] = mg[c]

    return soa_loss


def soa_applies(system, rings, B: int) -> bool:
    """Whether a batch's loss runs :func:`soa_loss`: a batch laid out for SIMD (ringsumo.soa.applies) whose loss
    is the paper's (no energy, braking or time-to-collision term)."""
    E = rings.energy
    return soa.applies(system.choice, rings, B) and not has_step_terms(E) and E[TTC] == 0.0


PARALLEL_MIN_BATCH = PARALLEL_MIN_RINGS  # below this the threads cost more than they save


class LossResult:
    """F, and what the same pass measures, for one parameter set or a batch (arrays (B,))."""

    def __init__(self, loss, mean_speed, min_gap):
        self.loss, self.mean_speed, self.min_gap = loss, mean_speed, min_gap


def loss(problem, p=None) -> LossResult:
    """F of the horizon ``problem`` (ringsumo.ring.Horizon) by one forward pass, nothing stored; of a
    ringsumo.ring.Members its members' losses joined as it says (mean speed averaged, minimum gap the least)."""
    if isinstance(problem, Members):
        rs = [loss(q, p) for q in problem.problems]
        F = np.stack([np.asarray(r.loss) for r in rs])
        joined = problem.join(problem.regrets(F), problem.weights(F))
        return LossResult(  # (floats or (B,) arrays alike)
            joined if np.ndim(joined) else joined[()],
            np.mean([r.mean_speed for r in rs], axis=0),
            np.min([r.min_gap for r in rs], axis=0),
        )
    _, p_batched = problem.system.layout.expand(p if problem.system.has_controller else None)
    rings, x0, v0 = problem.kernel_input(p)
    B = x0.shape[0]
    F, ms, mg = np.empty(B, x0.dtype), np.empty(B), np.empty(B)
    choice = problem.system.choice
    kernel = soa_loss[choice] if soa_applies(problem.system, rings, B) else horizon_loss[choice]
    over_rings(kernel, B, rings, x0, v0, problem.steps, F, ms, mg)
    if problem.batched or p_batched:
        return LossResult(F, ms, mg)
    return LossResult(F[0] if np.iscomplexobj(F) else float(F[0]), float(ms[0]), float(mg[0]))


check_cache()  # the loss kernels (see ringsumo._jit)
