"""Batches of rings laid out for SIMD: the B rings of a batch as a structure of arrays across rings, vehicle i of
every ring side by side (x[i, b]), so that one step of vehicle i is one loop over the rings that the compiler
turns into vector instructions, several rings an instruction. The per-ring kernels (ringsumo.kernels) loop
over the vehicles of one ring, whose leader chain allows no such loop.

Bit-equal to the per-ring kernels: each ring's arithmetic is the same operations in the same order (IEEE, no
fastmath, no fused multiply-add), only the order in which the rings are visited differs. What makes the loop
vectorisable is that nothing in it calls a function: the paper's free term u^4 is ringsumo.models.idm.pow4
(the per-ring kernels' own path for delta = 4), and the rare branches (the headway penalty's exponential, the
ring's shift after a lap) run outside the vectorised loops, ring by ring.

For the choice they pay for and can be exact on: the paper's scenario (forward Euler, the paper's IDM, a ring)
with every human's delta = 4, real numbers (a complex step runs the per-ring kernels), from SOA_MIN_RINGS rings
on (:func:`applies`). The SUMO flavours' humans (C's pow, lanes, the next lane's rearmost vehicle) stay per
ring. The AVs' controllers are called ring by ring after the humans' loop, as the per-ring kernels call them
after the humans; a batch shares its rings among the cores in blocks (ringsumo._jit.over_rings), each block
laid out on its own.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from ._jit import check_cache, njit, specialise
from .dynamics import forward_euler
from .errors import ConfigError
from .models._piecewise import re
from .models.idm import PAPER, idm_paper_given, pow4

SOA_MIN_RINGS = 8  # below this a vector of rings is mostly empty: the per-ring kernels are as fast
# rings laid out together at a time by the environments' step (ringsumo.envs._kernels.soa_env_step): a chunk's
# arrays (n, CHUNK) stay in the core's cache
CHUNK = 64
CHOICE = kernels.Choice(forward_euler.CODE, PAPER, kernels.RING)  # the one choice laid out for SIMD


def check_soa(choice) -> str:
    """The choice in words (ringsumo.kernels.check_choice), or a ConfigError: only :data:`CHOICE` is laid out
    for SIMD."""
    words = kernels.check_choice(choice)
    if tuple(choice) != tuple(CHOICE):
        raise ConfigError("choice", f"SIMD batches are laid out for forward-euler, paper IDM, ring only (got {words})")
    return words


def applies(choice, rings: kernels.Rings, B: int) -> bool:
    """Whether a batch of B rings of this record runs the SIMD kernels: the paper's choice, real numbers, every
    human's delta = 4 (the vectorisable free term), at least SOA_MIN_RINGS rings, no cut-ins (the SIMD kernels
    run none: ringsumo.cut_ins)."""
    return (
        tuple(choice) == tuple(CHOICE)
        and B >= SOA_MIN_RINGS
        and rings.cut_ins.shape[1] == 0
        and rings.P.dtype == np.float64
        and rings.hp.dtype == np.float64
        and bool(np.all(rings.hp[..., 5] == 4.0))
    )


# -- the step of a block of rings (columns b0 .. b1 - 1 of the batch, laid out as (n, w)) --------------------------
@njit(inline="always")
def load(rings, x0, v0, b0, b1, X, V, HP, L):
    """The block's start states x0, v0 (B, n), the humans' parameters (v0, T, s0, a and 2 sqrt(a b), computed
    once here as ringsumo.models.idm.idm_paper computes it every step; (5, n, w)) and ring lengths, laid out
    across rings."""
    n = X.shape[0]
    hp, Ls = rings.hp, rings.L
    for c in range(b1 - b0):
        b = b0 + c
        L[c] = Ls[b]
        for i in range(n):
            X[i, c], V[i, c] = x0[b, i], v0[b, i]
            for m in range(4):
                HP[m, i, c] = hp[b, i, m]
            HP[4, i, c] = 2.0 * np.sqrt(hp[b, i, 3] * hp[b, i, 4])


@njit(inline="always")
def humans(rings, X, V, A, G, HP, L, w):
    """Every vehicle's acceleration as a human A and its leader gap G (n, w) of a block of w rings: the paper's
    IDM, vehicle by vehicle, each a loop over the rings (ringsumo.kernels.accelerations, for the ring geometry,
    before its AVs); ring c's parameters in column c of HP (5, n, >= w) and L.

    Every index is a loop's counter from 0: numba adds a negative index's wrap-around to any index it cannot
    prove non-negative (an offset added to the counter), and that select on every load kept the loops from
    vectorising (measured: scalar code, a third of the speed)."""
    n = X.shape[0]
    length = rings.length
    for i in range(n):
        j = i - 1 if i > 0 else n - 1
        if i == 0:  # the ring's seam: vehicle 0's leader is the last vehicle, a lap ahead (kernels.ring_gap)
            for c in range(w):
                g = ((X[j, c] - X[i, c]) - length) + L[c]
                G[i, c] = g
                vi, T, s0, a, sab = V[i, c], HP[1, i, c], HP[2, i, c], HP[3, i, c], HP[4, i, c]
                A[i, c] = idm_paper_given(g, vi, V[j, c], T, s0, a, sab, pow4(vi / HP[0, i, c]))
        else:
            for c in range(w):
                g = (X[j, c] - X[i, c]) - length
                G[i, c] = g
                vi, T, s0, a, sab = V[i, c], HP[1, i, c], HP[2, i, c], HP[3, i, c], HP[4, i, c]
                A[i, c] = idm_paper_given(g, vi, V[j, c], T, s0, a, sab, pow4(vi / HP[0, i, c]))


@njit(inline="always")
def accelerations(rings, b0, X, V, A, G, HP, L):
    """Every vehicle's acceleration A and leader gap G (n, w) of a block: :func:`humans`, then the AVs'
    controllers, ring by ring (ringsumo.kernels.accelerations, for the ring geometry)."""
    n, w = X.shape
    humans(rings, X, V, A, G, HP, L, w)
    av, P, ctrl_a = rings.av, rings.P, rings.ctrl_a
    for q in range(av.shape[0]):
        i = av[q]
        j = i - 1 if i > 0 else n - 1
        for c in range(w):
            A[i, c] = ctrl_a(G[i, c], V[i, c], V[j, c], P[b0 + c, q])


@njit(inline="always")
def gaps(rings, X, G, L, w):
    """G (n, w): every vehicle's leader gap (kernels.ring_gap) of a block (ring c's length L[c])."""
    n = X.shape[0]
    length = rings.length
    for c in range(w):
        G[0, c] = ((X[n - 1, c] - X[0, c]) - length) + L[c]
    for i in range(1, n):
        for c in range(w):
            G[i, c] = (X[i - 1, c] - X[i, c]) - length


@njit(inline="always")
def advance(rings, X, V, A, L, w):
    """One forward-Euler step of every vehicle of a block, then each ring's shift by a lap once its last vehicle
    has passed the seam (kernels.advance; ring c's length L[c])."""
    n = X.shape[0]
    dt = rings.dt
    for i in range(n):
        for c in range(w):
            X[i, c], V[i, c] = forward_euler.step(X[i, c], V[i, c], A[i, c], dt)
    for c in range(w):
        if re(X[n - 1, c]) >= L[c]:
            for i in range(n):
                X[i, c] = X[i, c] - L[c]


@njit(inline="always")
def put_state(X, V, XR, VR, t, b0):
    """State (n, w) into the records XR, VR (T, B, n) at row t."""
    n, w = X.shape
    for c in range(w):
        for i in range(n):
            XR[t, b0 + c, i], VR[t, b0 + c, i] = X[i, c], V[i, c]


@njit
def block(n, w):
    """A block's arrays: X, V, A, G (n, w), the humans' parameters (5, n, w: :func:`load`), the ring lengths
    (w,)."""
    return np.empty((n, w)), np.empty((n, w)), np.empty((n, w)), np.empty((n, w)), np.empty((5, n, w)), np.empty(w)


@specialise(check_soa, what="the SIMD rollout")
def rollout(flavour, form, geo):
    def rollout(rings, x0, v0, steps, XR, VR, b0, b1):
        """kernels.rollout of rings b0 .. b1 - 1 (the same records XR, VR (T, B, n): every state, or with T = 1
        the final one), laid out across rings."""
        n = x0.shape[1]
        X, V, A, G, HP, L = block(n, b1 - b0)
        load(rings, x0, v0, b0, b1, X, V, HP, L)
        record = XR.shape[0] > 1
        if record:
            put_state(X, V, XR, VR, 0, b0)
        for t in range(steps):
            accelerations(rings, b0, X, V, A, G, HP, L)
            advance(rings, X, V, A, L, b1 - b0)
            if record:
                put_state(X, V, XR, VR, t + 1, b0)
        if not record:
            put_state(X, V, XR, VR, 0, b0)

    return rollout


check_cache()  # (see ringsumo._jit)
