"""Linear connected-AV controller of the Ge & Orosz family (Ge et al. 2018, "Experimental validation of
connected automated vehicle design among human-driven vehicles"), in the single-leader form the paper uses.

Parameters, in this order:
    s_jam   [m]    jam gap: the range policy commands zero speed below it
    kappa   [1/s]  slope of the range policy V(gap)
    v_max   [m/s]  speed cap of the range policy and of the leader-speed term
    alpha   [1/s]  gain on the range-policy speed error
    beta0   [1/s]  gain on the leader-speed error at short gaps
    s_short [m]    below it the leader-speed gain is beta0
    s_long  [m]    beyond it the vehicle just tracks V (alpha = 1, beta = 0); between, beta ramps to 0

    V = min(kappa (gap - s_jam), v_max);  W = min(v_l, v_max)
    a = A (V - v) + B (W - v),  (A, B) = (alpha, beta0)                               gap <= s_short
                                       (alpha, beta0 (s_long - gap)/(s_long - s_short))  s_short < gap < s_long
                                       (1, 0)                                          gap >= s_long
No acceleration clamp beyond the integrator's speed floor: the paper's controller has none.
"""

import numpy as np

from ._piecewise import col, maximum, minimum, where

# s_short >= s_long (the paper's bounds overlap) leaves no ramp region; the floor keeps the unused branch finite
_MIN_WIDTH = 1e-12

PARAM_NAMES = ("s_jam", "kappa", "v_max", "alpha", "beta0", "s_short", "s_long")
PARAM_UNITS = ("m", "1/s", "m/s", "1/s", "1/s", "m", "m")


def _gains(gap, p):
    alpha, beta0, s_short, s_long = col(p, 3), col(p, 4), col(p, 5), col(p, 6)
    far = ~(s_long > gap)
    mid = ~far & (gap > s_short)
    ramp = (s_long - gap) / maximum(s_long - s_short, _MIN_WIDTH)
    A = where(far, 1.0 + 0.0 * alpha, alpha + 0.0 * gap)
    B = where(far, 0.0 * beta0, where(mid, beta0 * ramp, beta0 + 0.0 * gap))
    return far, mid, ramp, A, B


def accel(gap, v, vl, p):
    s_jam, kappa, v_max = col(p, 0), col(p, 1), col(p, 2)
    V = minimum(kappa * (gap - s_jam), v_max)
    W = minimum(vl, v_max)
    _, _, _, A, B = _gains(gap, p)
    return A * (V - v) + B * (W - v)


def partials(gap, v, vl, p):
    s_jam, kappa, v_max, beta0, s_short, s_long = (col(p, j) for j in (0, 1, 2, 4, 5, 6))
    z = 0.0 * (gap + v + vl + kappa)
    u = kappa * (gap - s_jam)
    v_on = (v_max > u) + z  # range policy below its cap
    V = np.where(v_on > 0, u, v_max + z)
    w_on = (v_max > vl) + z
    W = np.where(w_on > 0, vl + z, v_max + z)
    far, mid, ramp, A, B = _gains(gap, p)
    a = A * (V - v) + B * (W - v)
    near = ~far + z
    midf = mid + z
    width = np.maximum(s_long - s_short, _MIN_WIDTH)
    dB_dgap = -midf * beta0 / width
    d_gap = A * v_on * kappa + (W - v) * dB_dgap
    d_v = -(A + B)
    d_vl = B * w_on
    dp = np.stack(np.broadcast_arrays(
        -A * v_on * kappa,  # s_jam
        A * v_on * (gap - s_jam),  # kappa
        A * (1.0 - v_on) + B * (1.0 - w_on),  # v_max
        near * (V - v),  # alpha
        (W - v) * np.where(mid, ramp, near),  # beta0
        (W - v) * midf * beta0 * (s_long - gap) / width ** 2,  # s_short
        (W - v) * midf * beta0 * (gap - s_short) / width ** 2,  # s_long
    ), axis=-1)
    return a, d_gap, d_v, d_vl, dp
