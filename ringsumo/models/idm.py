"""Intelligent Driver Model: the paper's form (eq. 1) and SUMO's form, with analytic partial derivatives.

Both return the acceleration [m/s^2] of a follower with bumper-to-bumper gap ``gap`` [m], own speed ``v`` and
leader speed ``vl`` [m/s]. Arrays broadcast; parameters may be floats or arrays.

Partial derivatives come back as ``(a, da_dgap, da_dv, da_dvl, da_dp)`` with ``da_dp`` stacked on a last axis
in the order (v0, T, s0, a, b) -- the order of the IDM controller's parameter vector.
"""

import math

import numpy as np

from ._piecewise import maximum


#: SUMO's NUMERICAL_EPS guard against a zero gap (MSCFModel_IDM::_v).
SUMO_NUMERICAL_EPS = 0.001


def libm_pow(x, y: float):
    """x ** y as C's pow() computes it, which SUMO calls. NumPy's vectorised power differs from it in the last bit
    for a few inputs in 10^4, enough to part the two simulators after thousands of steps."""
    if np.iscomplexobj(x):
        return x ** y  # complex-step check: derivative accuracy, not bits
    if type(x) is not np.ndarray:
        return math.pow(x, y)
    return np.array([math.pow(t, y) for t in x.ravel().tolist()]).reshape(x.shape)


def idm_paper(gap, v, vl, v0, T, s0, a, b, delta=4.0):
    """Keane & Gao eq. (1): s* = s0 + v T + v (v - vl) / (2 sqrt(a b)); a (1 - (v/v0)^delta - (s*/gap)^2)."""
    s_star = s0 + v * T + v * (v - vl) / (2.0 * np.sqrt(a * b))
    return a * (1.0 - (v / v0) ** delta - (s_star / gap) ** 2)


def idm_paper_partials(gap, v, vl, v0, T, s0, a, b, delta=4.0):
    sab = 2.0 * np.sqrt(a * b)
    inter = v * (v - vl) / sab
    s_star = s0 + v * T + inter
    r = s_star / gap
    free = (v / v0) ** delta
    acc = a * (1.0 - free - r * r)
    d_sstar = -2.0 * a * r / gap  # d acc / d s*
    d_gap = 2.0 * a * r * r / gap
    d_free_dv = delta * (v / v0) ** (delta - 1.0) / v0
    d_v = -a * d_free_dv + d_sstar * (T + (2.0 * v - vl) / sab)
    d_vl = d_sstar * (-v / sab)
    dp = np.stack(np.broadcast_arrays(
        a * delta * free / v0,  # v0
        d_sstar * v,  # T
        d_sstar,  # s0
        acc / a + d_sstar * (-0.5 * inter / a),  # a (also inside sqrt(a b))
        d_sstar * (-0.5 * inter / b),  # b
    ), axis=-1)
    return acc, d_gap, d_v, d_vl, dp


def idm_sumo(gap, v, vl, v0, T, s0, a, b, delta=4.0, free=None):
    """SUMO's MSCFModel_IDM::_v with one iteration (stepping = dt): s* = s0 + max(0, v T + v (v - vl)/(2 sqrt(a b))).

    The gap is guarded by max(NUMERICAL_EPS, gap) as SUMO does; ``v0`` is SUMO's desired speed
    min(vType maxSpeed, lane speed), which the scenario makes equal to v0. Same operations in the same order
    as SUMO, pow included (libm_pow), so the result agrees with SUMO to the bit.
    """
    dyn = v * T + v * (v - vl) / (2.0 * np.sqrt(a * b))
    s = maximum(dyn, 0.0) + s0
    g = maximum(gap, SUMO_NUMERICAL_EPS)
    if free is None:  # (v/v0)^delta, which callers with several leaders per vehicle compute once
        free = libm_pow(v / v0, delta)
    return a * (1.0 - free - (s * s) / (g * g))


def idm_sumo_partials(gap, v, vl, v0, T, s0, a, b, delta=4.0):
    sab = 2.0 * np.sqrt(a * b)
    inter = v * (v - vl) / sab
    dyn = v * T + inter
    on = (dyn > 0.0)  # the max(0, .) branch that is active
    s = np.where(on, dyn, 0.0) + s0
    gap_on = (gap > SUMO_NUMERICAL_EPS)
    g = np.where(gap_on, gap, SUMO_NUMERICAL_EPS)
    r = s / g
    free = libm_pow(v / v0, delta)
    acc = a * (1.0 - free - (s * s) / (g * g))
    d_s = -2.0 * a * r / g
    d_dyn = np.where(on, d_s, 0.0)
    d_gap = np.where(gap_on, 2.0 * a * r * r / g, 0.0)
    d_v = -a * delta * (v / v0) ** (delta - 1.0) / v0 + d_dyn * (T + (2.0 * v - vl) / sab)
    d_vl = d_dyn * (-v / sab)
    dp = np.stack(np.broadcast_arrays(
        a * delta * free / v0,
        d_dyn * v,
        d_s,
        acc / a + d_dyn * (-0.5 * inter / a),
        d_dyn * (-0.5 * inter / b),
    ), axis=-1)
    return acc, d_gap, d_v, d_vl, dp
