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

Compiled scalar functions with the same contract as ``follower_stopper``.
"""

import math

from .._jit import njit
from ..errors import ConfigError
from ._piecewise import maximum, minimum, re
from .equilibrium import SLOWER, Equilibria

# s_short >= s_long (the paper's bounds overlap) leaves no ramp region; the floor keeps the unused branch finite
_MIN_WIDTH = 1e-12

PARAM_NAMES = ("s_jam", "kappa", "v_max", "alpha", "beta0", "s_short", "s_long")
PARAM_UNITS = ("m", "1/s", "m/s", "1/s", "1/s", "m", "m")


@njit
def accel(gap, v, vl, p):
    s_jam, kappa, v_max, alpha, beta0, s_short, s_long = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    V = minimum(kappa * (gap - s_jam), v_max)
    W = minimum(vl, v_max)
    g = re(gap)
    if not re(s_long) > g:  # far: track the range policy
        A, B = 1.0 + 0.0 * alpha, 0.0 * beta0
    elif g > re(s_short):  # the ramp
        A, B = alpha + 0.0 * gap, beta0 * ((s_long - gap) / maximum(s_long - s_short, _MIN_WIDTH))
    else:
        A, B = alpha + 0.0 * gap, beta0 + 0.0 * gap
    return A * (V - v) + B * (W - v)


@njit
def partials(gap, v, vl, p, dp):
    s_jam, kappa, v_max, alpha, beta0, s_short, s_long = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    z = 0.0 * (gap + v + vl + kappa)
    u = kappa * (gap - s_jam)
    v_on = 1.0 if re(v_max) > re(u) else 0.0  # range policy below its cap
    V = u + z if v_on else v_max + z
    w_on = 1.0 if re(v_max) > re(vl) else 0.0
    W = vl + z if w_on else v_max + z
    width = maximum(s_long - s_short, _MIN_WIDTH)
    g = re(gap)
    far = not re(s_long) > g
    mid = (not far) and g > re(s_short)
    ramp = (s_long - gap) / width
    if far:
        A, B = 1.0 + z, z
    elif mid:
        A, B = alpha + z, beta0 * ramp
    else:
        A, B = alpha + z, beta0 + z
    a = A * (V - v) + B * (W - v)
    near = 0.0 if far else 1.0
    midf = 1.0 if mid else 0.0
    dB_dgap = -midf * beta0 / width
    dp[0] = -A * v_on * kappa  # s_jam
    dp[1] = A * v_on * (gap - s_jam)  # kappa
    dp[2] = A * (1.0 - v_on) + B * (1.0 - w_on)  # v_max
    dp[3] = near * (V - v)  # alpha
    dp[4] = (W - v) * (ramp if mid else near + z)  # beta0
    dp[5] = (W - v) * midf * beta0 * (s_long - gap) / (width * width)  # s_short
    dp[6] = (W - v) * midf * beta0 * (gap - s_short) / (width * width)  # s_long
    return a, A * v_on * kappa + (W - v) * dB_dgap, -(A + B), B * w_on


# -- its uniform flow (ringsumo.linear_stability) --------------------------------------------------------
def equilibrium_gaps(p, delta: float, v: float) -> tuple[float, float]:
    """Below v_max its range policy gives v at s = s_jam + v / kappa (kappa > 0); at v = v_max every gap beyond
    that; above v_max none."""
    s_jam, kappa, v_max = p[0], p[1], p[2]
    if not kappa > 0:
        raise ConfigError("params.kappa", f"linear: the range policy needs kappa > 0 for an equilibrium (got {kappa})")
    s = s_jam + v / kappa
    if v < v_max:
        return s, s
    return (s, math.inf) if v == v_max else SLOWER


def _breakpoints(p) -> tuple[float, ...]:
    return (float(p[2]),)


EQUILIBRIA = Equilibria(
    equilibrium_gaps,
    "the linear controller below v_max at s_jam + v / kappa, where its range policy gives v; at v_max beyond it",
    breakpoints=_breakpoints,
)
