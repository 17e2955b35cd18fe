"""The environments' compiled step: the core's commanded step (ringsumo.kernels) and, in the same call, each
ring's reward, verdicts and observation (ringsumo.envs._rings documents them). One call for all B rings: the
per-step work of an environment stays out of Python, which costs more than the ring itself (a NumPy form of
the reward and observation was measured far slower than the 41-car ring's step).

The steps are compiled per choice of flavour, IDM form and geometry (ringsumo.kernels.Choice), like the core's
kernels. The SUMO backend calls :func:`account` on SUMO's states, the very code the internal step runs after it moves
the ring, so the two backends' rewards and observations agree to the bit wherever their states do."""

from __future__ import annotations

import numpy as np

from ringsumo.optimizer.loss import PENALTY_GAP, penalty

from .. import kernels, soa
from .._jit import check_cache, njit, specialise
from ..kernels import commanded_ring, cut_in_ahead, cut_in_at, leader_gap
from ..models.idm import ACTION
from ..models.safety import cap

LOSS, DESIRED_VELOCITY = 0, 1  # reward kinds
LOCAL, GLOBAL = 0, 1  # observation kinds


@njit(inline="always")
def _account(b, v, G, av, t, S, Q, F, spec, obs, r, term, trunc, info):
    """State t[b] of ring b (speeds v[b], gaps G[b]) into the running sums; the reward of the step that reached
    it into r[b] (the loss kind: F_{t-1} - F_t), the verdicts, the observation obs[b] and info[b] = (mean speed
    [m/s], minimum gap [m], the paper's loss of states 0 .. t). ``spec`` = (reward kind, observation kind,
    horizon steps, target speed [m/s], v_scale [m/s], gap_scale [m], headway_min [s], headway_weight [-],
    collision_penalty [-], then the safety layer's on/off, b, s, tau, which :func:`_safe_commands` reads, then
    the action's bounds low, high [m/s^2], which :func:`env_step` checks)."""
    target = spec[3]
    n = v.shape[1]
    q, s2, dev, vsum, gmin = 0.0, 0.0, 0.0, 0.0, np.inf
    for i in range(n):
        vi, gi = v[b, i], G[b, i]
        S[b, i] += vi
        q += vi * vi - vi + penalty(gi)
        s2 += S[b, i] * S[b, i]
        dev += (vi - target) * (vi - target)
        vsum += vi
        gmin = min(gmin, gi)
    _verdicts(b, q, s2, dev, vsum, gmin, v[b], G[b], av, t, Q, F, spec, obs, r, term, trunc, info)


@njit(inline="always")
def _verdicts(b, q, s2, dev, vsum, gmin, vb, Gb, av, t, Q, F, spec, obs, r, term, trunc, info):
    """What :func:`_account` (and :func:`_account_soa`) make of ring b's sums of its state (q, s2, dev, vsum,
    gmin; vb, Gb its speeds and gaps, a row or a column): the running loss, the verdicts, the reward, the info
    and the observation."""
    reward_kind, obs_kind, horizon, target, v_scale, gap_scale = spec[0], spec[1], spec[2], spec[3], spec[4], spec[5]
    headway_min, headway_weight, collision_penalty = spec[6], spec[7], spec[8]
    n = vb.shape[0]
    Q[b] += q
    f = Q[b] - s2 / (t[b] + 1)
    crash = gmin <= 0.0
    term[b] = crash
    trunc[b] = (t[b] >= horizon) and not crash
    if reward_kind == LOSS:
        r[b] = F[b] - f
    elif crash:
        r[b] = -collision_penalty
    else:
        top = target * np.sqrt(n)
        short = 0.0  # the AVs' mean shortfall of time headway below headway_min, as a share of it
        k = av.shape[1]
        if headway_min > 0.0:
            for q_ in range(k):
                i = av[b, q_]
                if vb[i] > 0.0:  # (at a standstill no headway is short)
                    short += max(1.0 - Gb[i] / (vb[i] * headway_min), 0.0)
        r[b] = max(top - np.sqrt(dev), 0.0) / top - headway_weight * short / max(k, 1)
    F[b] = f
    info[b, 0], info[b, 1], info[b, 2] = vsum / n, gmin, f
    if obs_kind == GLOBAL:
        for i in range(n):
            obs[b, i] = vb[i] / v_scale
            obs[b, n + i] = Gb[i] / gap_scale
    else:
        for q_ in range(av.shape[1]):
            i = av[b, q_]
            j = i - 1 if i > 0 else n - 1
            obs[b, 3 * q_] = vb[i] / v_scale
            obs[b, 3 * q_ + 1] = Gb[i] / gap_scale
            obs[b, 3 * q_ + 2] = vb[j] / v_scale


@njit
def account(rows, v, G, av, t, S, Q, F, spec, obs, r, term, trunc, info):
    """:func:`_account` of the rings ``rows`` (int64 array), whose states are set from outside (a reset, the
    SUMO backend)."""
    for k in range(rows.shape[0]):
        _account(rows[k], v, G, av, t, S, Q, F, spec, obs, r, term, trunc, info)


@njit(inline="always")
def _safe_commands(b, v, G, av, u, spec):
    """With the safety layer on (spec[9]), the commands u[b] capped as the layer caps a controller's output
    (ringsumo.models.safety: min(command, cap)), on the state's gaps G[b], the AVs' and their leaders' speeds."""
    if spec[9]:
        n = v.shape[1]
        for q in range(av.shape[1]):
            i = av[b, q]
            j = i - 1 if i > 0 else n - 1
            c = cap(G[b, i], v[b, i], v[b, j], spec[10], spec[11], spec[12])
            if not u[b, q] <= c:
                u[b, q] = c


@njit
def safe_commands(rows, v, G, av, u, spec):
    """:func:`_safe_commands` of the rings ``rows`` (the SUMO backend's commands, before they go to SUMO)."""
    for k in range(rows.shape[0]):
        _safe_commands(rows[k], v, G, av, u, spec)


@njit(inline="always")
def _refused(u, spec, b0, b1):
    """Whether a command of rings b0 .. b1 - 1 is outside the action's bounds (spec[13], spec[14]) or not a
    number (NaN fails both comparisons)."""
    lo, hi = spec[13], spec[14]
    for b in range(b0, b1):
        for q in range(u.shape[1]):
            if not (u[b, q] >= lo and u[b, q] <= hi):
                return True
    return False


@njit(inline="always")
def _cut_in(geo, rings, b, x, v, av, t, G):
    """The episode's cut-in at ring b's step t[b], if it has one, on the state just stepped to, as the horizon's
    rollout makes it (ringsumo.kernels.cut_in): the AV's leader jumps back into its gap; the two gaps that
    change are taken again into G[b]. The events are the record's cut_ins[b], in episode steps (drawn at each
    reset: ringsumo.envs._rings); none: nothing read."""
    if rings.cut_ins.shape[1] == 0:  # (before taking ring b's row: a view a step costs its reference counts)
        return
    ev = rings.cut_ins[b]
    e = cut_in_at(ev, t[b])
    if e < 0:
        return
    i = av[b, int(ev[e, 1])]
    j = cut_in_ahead(geo, rings, b, x[b], v[b], i, ev[e, 2], ev[e, 3])
    if j >= 0:
        G[b, i] = leader_gap(geo, rings, b, x[b], i)
        G[b, j] = leader_gap(geo, rings, b, x[b], j)


@specialise(kernels.check_choice, calls={"commanded_ring": kernels.commanded_ring}, what="the environment step")
def env_step(flavour, form, geo):
    def env_step(rings, x, v, av, u, t, G, S, Q, F, spec, obs, r, term, trunc, info, b0, b1):
        """Rings b0 .. b1 - 1 one step under the AVs' commands u (B, k) [m/s^2] (capped in place by the safety
        layer when it is on, then ringsumo.kernels.commanded_ring),
        each ring's step counter t[b] on, then :func:`_account`. Many rings share the cores in blocks of rings
        (ringsumo._jit.over_rings), each block by this kernel: the results equal the serial ones to the bit.

        Returns 0, or, where a command of the block is outside the action's bounds (spec[13], spec[14]) or not a
        number, 1 without stepping any ring (the environment then says what is wrong in Python)."""
        n = x.shape[1]
        if _refused(u, spec, b0, b1):
            return 1
        a, g = np.empty(n, x.dtype), np.empty(n, x.dtype)
        far = np.empty(n, np.int64)
        for b in range(b0, b1):
            _safe_commands(b, v, G, av, u, spec)
            # humans with an action step hold their accelerations from step to step: in the record's held[b]
            ab = rings.held[b] if form == ACTION else a
            commanded_ring(rings, b, x, v, av, u, t, ab, g, far, G)  # (bound to the choice's: Specialised calls)
            _cut_in(geo, rings, b, x, v, av, t, G)
            t[b] += 1
            _account(b, v, G, av, t, S, Q, F, spec, obs, r, term, trunc, info)
        return 0

    return env_step


@njit(inline="always")
def _account_soa(b0, b1, v, G, av, t, S, Q, F, spec, obs, r, term, trunc, info):
    """:func:`_account` of rings b0 .. b1 - 1 whose states are laid out across rings (v, G, S: (n, B);
    ringsumo.soa): the per-vehicle sums vehicle by vehicle, each a loop over the rings, in _account's order for
    every ring, so that everything it writes is the same to the bit. The penalty's
    exponential is not vectorisable: the loop adds 0 x gap (the penalty wherever the gap is at or above the
    penalty's threshold), and a ring with a gap below it has its sum again, ring by ring, in _account's order."""
    target = spec[3]
    n, w = v.shape[0], b1 - b0
    # the sums in arrays of the kernel's own (ringsumo.soa.humans says why)
    qs, s2s, devs, vsums, gmins = np.zeros(w), np.zeros(w), np.zeros(w), np.zeros(w), np.full(w, np.inf)
    Sb = np.empty(w)
    for i in range(n):
        for c in range(w):
            Sb[c] = S[i, b0 + c] + v[i, b0 + c]
        for c in range(w):
            S[i, b0 + c] = Sb[c]
        for c in range(w):
            vi, gi = v[i, b0 + c], G[i, b0 + c]
            qs[c] += vi * vi - vi + 0.0 * gi
            s2s[c] += Sb[c] * Sb[c]
            devs[c] += (vi - target) * (vi - target)
            vsums[c] += vi
            gmins[c] = min(gmins[c], gi)
    for b in range(b0, b1):
        c = b - b0
        q, s2, dev, vsum, gmin = qs[c], s2s[c], devs[c], vsums[c], gmins[c]
        if gmin < PENALTY_GAP:  # (rare: a gap below it) the sum again with the penalty's exponentials
            q = 0.0
            for i in range(n):
                q += v[i, b] * v[i, b] - v[i, b] + penalty(G[i, b])
        _verdicts(b, q, s2, dev, vsum, gmin, v[:, b], G[:, b], av, t, Q, F, spec, obs, r, term, trunc, info)


@specialise(soa.check_soa, what="the SIMD environment step")
def soa_env_step(flavour, form, geo):
    def soa_env_step(rings, HP, L, x, v, av, u, t, G, S, Q, F, spec, obs, r, term, trunc, info, b0, b1):
        """:func:`env_step` of the paper's rings laid out across rings (x, v, G, S: (n, B); HP (K, 5, n, CHUNK), L
        (K, CHUNK): the humans' parameters and ring lengths as ringsumo.soa.load lays them out, chunk by chunk of
        ringsumo.soa.CHUNK rings; b0 a multiple of CHUNK), the same numbers to the bit: the
        safety layer's cap ring by ring, the humans vehicle by vehicle across the rings (ringsumo.soa.humans),
        the AVs' commands, the forward-Euler step, the new gaps, then :func:`_account_soa`."""
        n = x.shape[0]
        if _refused(u, spec, b0, b1):
            return 1
        if spec[9]:  # the safety layer (:func:`_safe_commands`), on the state's gaps
            for b in range(b0, b1):
                for q in range(av.shape[1]):
                    i = av[b, q]
                    j = i - 1 if i > 0 else n - 1
                    c = cap(G[i, b], v[i, b], v[j, b], spec[10], spec[11], spec[12])
                    if not u[b, q] <= c:
                        u[b, q] = c
        # chunk by chunk of rings (ringsumo.soa.CHUNK; the batch's first ring starts a chunk), each in arrays of
        # its own, indexed from 0 (ringsumo.soa.humans says why), and back
        X, V, A, Gb = soa.block(n, soa.CHUNK)[:4]
        C = soa.CHUNK
        for e0 in range(b0, b1, C):
            w, k = min(C, b1 - e0), e0 // C
            HPk, Lk = HP[k], L[k]
            for i in range(n):
                for c in range(w):
                    X[i, c], V[i, c] = x[i, e0 + c], v[i, e0 + c]
            soa.humans(rings, X, V, A, Gb, HPk, Lk, w)
            for c in range(w):
                for q in range(av.shape[1]):
                    A[av[e0 + c, q], c] = u[e0 + c, q]
            soa.advance(rings, X, V, A, Lk, w)
            soa.gaps(rings, X, Gb, Lk, w)
            for i in range(n):
                for c in range(w):
                    x[i, e0 + c], v[i, e0 + c], G[i, e0 + c] = X[i, c], V[i, c], Gb[i, c]
        for b in range(b0, b1):
            t[b] += 1
        _account_soa(b0, b1, v, G, av, t, S, Q, F, spec, obs, r, term, trunc, info)
        return 0

    return soa_env_step


check_cache()  # (see ringsumo._jit)
