"""Exact discrete adjoint of the ring simulator's horizon (Keane & Gao, section 3.2).

The forward map is s_{t+1} = u(s_t, a_t), a_t = f(p, s_t) with s = (x, v). Going backwards from the last
recorded state, with lambda_t = dF/ds_t (the total derivative through all later states),

    lambda_N = dl/ds_N
    lambda_t = dl/ds_t + (du/ds_t + du/da_t df/ds_t)^T lambda_{t+1}
    dF/dp    = sum_t (du/da_t df/dp)^T lambda_{t+1}

Every partial is analytic (ringsumo.models, ringsumo.dynamics), taking the derivative of the active branch of
each piecewise part. Because the partials at step t depend only on the stored state s_t, they are evaluated
for a whole segment of steps in one vectorised call; only the cheap linear recursion runs step by step.

Memory: the stored states of a segment and their partials. When a full horizon would exceed
``memory_budget_mb`` the horizon is cut into segments: the forward pass keeps only each segment's first state
(a checkpoint) and the backward pass recomputes a segment's states before pulling the adjoint through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ringsumo.simulate import RingSystem, batch_state

from .loss import objective, penalty, penalty_grad, speed_grad

DEFAULT_MEMORY_BUDGET_MB = 512.0


@dataclass(frozen=True)
class GradientResult:
    loss: float | np.ndarray  # F (shape (B,) for a batch)
    grad: np.ndarray  # dF/dp, shape (P,) or (B, P)
    mean_speed: float | np.ndarray  # over all vehicles and recorded states [m/s]
    min_gap: float | np.ndarray  # [m]
    segment_steps: int  # steps per checkpoint segment (= steps when nothing was recomputed)
    stored_mb: float  # peak memory of stored states and partials [MB]
    grad_finite: bool = True  # False: the adjoint overflowed (see loss_and_grad)


def _bytes_per_step(system: RingSystem, state_shape) -> int:
    size = int(np.prod(state_shape))
    k = len(system.av_idx)
    # stored per vehicle and step: x, v, gaps; a, dg, dv, dvl and the reference index; the four step
    # coefficients, gx, gv; the two loss gradients; la. Per AV: da/dp, one value per controller parameter
    per_vehicle = 3 + 5 + 6 + 2 + 1
    return 8 * (size * per_vehicle + (size // system.n) * k * system.controller_n_params)


def segment_length(system: RingSystem, state_shape, steps: int, memory_budget_mb: float) -> int:
    per_step = _bytes_per_step(system, state_shape)
    return int(max(1, min(steps, (memory_budget_mb * 2**20) // per_step)))


def loss_and_grad(system: RingSystem, x0, v0, p, steps: int,
                  memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB) -> GradientResult:
    """F and dF/dp for the horizon of ``steps`` steps from (x0, v0) under controller parameters p."""
    p = np.asarray(p, dtype=float)
    x, v = batch_state(x0, v0, p)
    K = segment_length(system, x.shape, steps, memory_budget_mb)
    n_states = steps + 1
    starts = list(range(0, steps, K))
    # -- forward: keep segment start states; all states when one segment holds the horizon -------------
    if K >= steps:
        X = np.empty((n_states,) + x.shape)
        V = np.empty_like(X)
        X[0], V[0] = x, v
        for t in range(steps):
            x, v = system.step(x, v, p)
            X[t + 1], V[t + 1] = x, v
        G = system.gaps(X)
        vbar = V.mean(axis=0)
        F = objective(V, G)
        min_gap = G.min(axis=(0, -1))
        cache = {0: (X, V)}
    else:
        checkpoints = {}
        s1 = v.copy()
        s2 = v * v
        pen = penalty(system.gaps(x)).sum(axis=-1)
        min_gap = system.gaps(x).min(axis=-1)
        starts_set = set(starts)
        for t in range(steps):
            if t in starts_set:
                checkpoints[t] = (x, v)
            x, v = system.step(x, v, p)
            g = system.gaps(x)
            s1 = s1 + v
            s2 = s2 + v * v
            pen = pen + penalty(g).sum(axis=-1)
            min_gap = np.minimum(min_gap, g.min(axis=-1))
        vbar = s1 / n_states
        F = (s2 - n_states * vbar * vbar).sum(axis=-1) - n_states * vbar.sum(axis=-1) + pen
        cache = {}
    # -- backward ------------------------------------------------------------------------------------
    grad = np.zeros(p.shape)
    lam_x = lam_v = None
    # Where the linearised dynamics grow fast (a stop-and-go wave, steep controller gains) the exact adjoint
    # can outgrow float range over a long horizon; the result then says so (grad_finite) instead of warning.
    with np.errstate(over="ignore", invalid="ignore"):
        for t0 in reversed(starts):
            t1 = min(t0 + K, steps)
            if t0 in cache:
                Xs, Vs = cache[t0]
            else:
                xs, vs = checkpoints[t0]
                Xs = np.empty((t1 - t0 + 1,) + xs.shape)
                Vs = np.empty_like(Xs)
                Xs[0], Vs[0] = xs, vs
                for j in range(t1 - t0):
                    xs, vs = system.step(xs, vs, p)
                    Xs[j + 1], Vs[j + 1] = xs, vs
            # loss partials at the states t0 .. t1 (index j = t - t0)
            lx_loss = system.gaps_vjp(penalty_grad(system.gaps(Xs)))
            lv_loss = speed_grad(Vs, vbar)
            if lam_x is None:  # the last state of the horizon
                lam_x, lam_v = lx_loss[-1], lv_loss[-1]
            a, dg, dv, dvl, dp, ref = system.accel_partials(Xs[:-1], Vs[:-1], p)
            alpha, beta, gamma, eps = system.flavour.vjp_coeffs(Vs[:-1], a, system.dt)
            # one step, transposed:  la = gamma lx' + eps lv';  lg = la dg  (gap_i = x_ref(i) - x_i - length)
            #   lx = lx' + scatter_ref(lg) - lg;   lv = alpha lx' + beta lv' + la dv + scatter_ref(la dvl)
            # where scatter_ref(w)[j] = sum of w_i over the vehicles i whose reference vehicle is j.
            gx, gv = gamma * dg, eps * dg
            if ref is None:  # the reference vehicle is always the leader: a fixed cyclic shift
                fol = system.follower

                def scatter(w, j):
                    return w[..., fol]
            else:
                shape = lam_x.shape
                size = lam_x.size
                flat_ref = (ref + (np.arange(size // system.n) * system.n).reshape(shape[:-1] + (1,))).reshape(ref.shape[0], -1)

                def scatter(w, j):
                    return np.bincount(flat_ref[j], weights=w.ravel(), minlength=size).reshape(shape)
            LA = np.empty_like(a)
            for j in range(t1 - t0 - 1, -1, -1):
                la = gamma[j] * lam_x + eps[j] * lam_v
                lg = gx[j] * lam_x + gv[j] * lam_v
                lam_v = alpha[j] * lam_x + beta[j] * lam_v + la * dv[j] + scatter(la * dvl[j], j) + lv_loss[j]
                lam_x = lam_x + scatter(lg, j) - lg + lx_loss[j]
                LA[j] = la
            if dp is not None:
                grad = grad + system.param_grad((LA[..., system.av_idx, None] * dp).sum(axis=0))
            cache.pop(t0, None)
    mb = segment_bytes = _bytes_per_step(system, x.shape) * K / 2**20
    if K < steps:
        mb = segment_bytes + len(starts) * 2 * 8 * x.size / 2**20
    return GradientResult(loss=F, grad=grad, mean_speed=vbar.mean(axis=-1), min_gap=min_gap,
                          segment_steps=K, stored_mb=float(mb), grad_finite=bool(np.all(np.isfinite(grad))))
