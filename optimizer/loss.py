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

Gradient w.r.t. the speeds: dF/dv_i,t = 2 (v_i,t - vbar_i) - 1 (the vbar-dependence of the first term sums to
zero); w.r.t. the gaps: P'(gap).
"""

from __future__ import annotations

import math

import numpy as np

PENALTY_GAP = 0.2  # s_p [m]: below it the penalty starts
PENALTY_RATE = 5.0  # [1/m] in 2^(-rate (s - s_p))
PENALTY_WEIGHT = 1.0e4  # w


def penalty(gap):
    return np.where(np.real(gap) < PENALTY_GAP, PENALTY_WEIGHT * (np.exp2(-PENALTY_RATE * (gap - PENALTY_GAP)) - 1.0), 0.0)


def penalty_grad(gap):
    return np.where(np.real(gap) < PENALTY_GAP,
                    -PENALTY_WEIGHT * PENALTY_RATE * math.log(2.0) * np.exp2(-PENALTY_RATE * (gap - PENALTY_GAP)), 0.0)


def objective(V, G):
    """F for recorded speeds V and gaps G of shape (N+1, ..., n); returns shape (...)."""
    vbar = V.mean(axis=0)
    n_states = V.shape[0]
    # time first, then vehicles: the same summation order for a batch as for a single run, so batched
    # losses equal unbatched ones to the bit
    return (((V - vbar) ** 2).sum(axis=0).sum(axis=-1) - n_states * vbar.sum(axis=-1)
            + penalty(G).sum(axis=0).sum(axis=-1))


def speed_grad(v, vbar):
    """dF/dv at one state (or a stack of states)."""
    return 2.0 * (v - vbar) - 1.0
