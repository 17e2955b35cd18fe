"""FollowerStopper (Stern et al. 2018, "Dissipation of stop-and-go waves via control of autonomous vehicles").

Parameters, in this order (the paper's vector):
    d1, d2, d3    [m/s^2]  deceleration rates that widen the three gap thresholds when closing in
    dx1, dx2, dx3 [m]      gap thresholds at zero closing speed: stop / slow / follow regions
    U             [m/s]    desired (command) speed when the gap is large
    k             [1/s]    gain of the speed-tracking loop

    dv- = min(v_l - v, 0);  dx_j = dx_j^0 + (dv-)^2 / (2 d_j);  vbar = min(max(v_l, 0), U)
    v_cmd = 0                                        gap < dx1
          = vbar (gap - dx1)/(dx2 - dx1)              else if gap < dx2
          = vbar + (U - vbar)(gap - dx2)/(dx3 - dx2)   else if gap < dx3   (leader speed vbar, as in Stern et al.;
                                                                          Flow's copy uses the ego speed: a bug)
          = U                                         otherwise
The regions are tested in this order, as Keane & Gao's code does: the paper's bounds let the thresholds
cross (dx1 > dx2 is allowed), and then stopping below dx1 still comes first.
    a = clip(k (v_cmd - v), A_MIN, A_MAX)

Compiled scalar functions: ``accel(gap, v, vl, p)`` and ``partials(gap, v, vl, p, dp)``, which writes
da/dp into ``dp`` and returns (a, da/dgap, da/dv, da/dvl), each taking the derivative of the active branch.
"""

import math

from .._jit import njit
from ._piecewise import maximum, minimum, re
from .equilibrium import FASTER, SLOWER, Equilibria

PARAM_NAMES = ("d1", "d2", "d3", "dx1", "dx2", "dx3", "U", "k")
PARAM_UNITS = ("m/s^2", "m/s^2", "m/s^2", "m", "m", "m", "m/s", "1/s")
A_MIN, A_MAX = -5.0, 2.0  # acceleration clamp [m/s^2]
# A region is only entered with its lower threshold below the gap and the gap below its upper threshold, so
# its width is positive where used; the floor only keeps the unused branches finite.
_MIN_WIDTH = 1e-12


@njit
def accel(gap, v, vl, p):
    d1, d2, d3, x1, x2, x3, U, k = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    dvm = minimum(vl - v, 0.0)
    w = 0.5 * (dvm * dvm)
    dx1, dx2, dx3 = x1 + w / d1, x2 + w / d2, x3 + w / d3
    vbar = minimum(maximum(vl, 0.0), U)
    g = re(gap)
    if g < re(dx1):
        v_cmd = 0.0 * gap
    elif g < re(dx2):
        v_cmd = vbar * ((gap - dx1) / maximum(dx2 - dx1, _MIN_WIDTH))
    elif g < re(dx3):
        v_cmd = vbar + (U - vbar) * ((gap - dx2) / maximum(dx3 - dx2, _MIN_WIDTH))
    else:
        v_cmd = U + 0.0 * gap
    return minimum(maximum(k * (v_cmd - v), A_MIN), A_MAX)


@njit
def partials(gap, v, vl, p, dp):
    d1, d2, d3, x1, x2, x3, U, k = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    dvm = minimum(vl - v, 0.0)
    w = 0.5 * (dvm * dvm)
    dx1, dx2, dx3 = x1 + w / d1, x2 + w / d2, x3 + w / d3
    vbar = minimum(maximum(vl, 0.0), U)
    z = 0.0 * (gap + v + vl + U)  # a zero of the common type
    D, E = maximum(dx2 - dx1, _MIN_WIDTH), maximum(dx3 - dx2, _MIN_WIDTH)
    g = re(gap)
    # v_cmd and its partials with respect to gap, dx1, dx2, dx3, vbar and U (U's direct appearance)
    v_cmd = c_gap = c_dx1 = c_dx2 = c_dx3 = c_vbar = c_U = z
    if g < re(dx1):
        pass
    elif g < re(dx2):
        q = (gap - dx1) / D
        v_cmd = vbar * q
        c_gap, c_dx1, c_dx2, c_vbar = vbar / D, vbar * (q - 1.0) / D, -vbar * q / D, q
    elif g < re(dx3):
        r = (gap - dx2) / E
        v_cmd = vbar + (U - vbar) * r
        c_gap, c_dx2, c_dx3 = (U - vbar) / E, (U - vbar) * (r - 1.0) / E, -(U - vbar) * r / E
        c_vbar, c_U = 1.0 - r, r
    else:
        v_cmd, c_U = U + z, 1.0 + z
    # dx_j = dx_j^0 + dvm^2/(2 d_j), dvm = min(vl - v, 0): d dx_j / d vl = dvm / d_j = - d dx_j / d v
    sum_dx = c_dx1 * (dvm / d1) + c_dx2 * (dvm / d2) + c_dx3 * (dvm / d3)
    vbar_vl = 1.0 if (re(vl) > 0.0 and re(U) > re(vl)) else 0.0
    vbar_U = 1.0 if re(vl) > re(U) else 0.0
    raw = k * (v_cmd - v)
    m = 1.0 if (re(raw) > A_MIN and A_MAX > re(raw)) else 0.0  # 1 where the clamp is inactive
    a = minimum(maximum(raw, A_MIN), A_MAX)
    km = k * m
    h = -dvm * dvm
    dp[0] = km * c_dx1 * (h / (2.0 * d1 * d1))
    dp[1] = km * c_dx2 * (h / (2.0 * d2 * d2))
    dp[2] = km * c_dx3 * (h / (2.0 * d3 * d3))
    dp[3] = km * c_dx1
    dp[4] = km * c_dx2
    dp[5] = km * c_dx3
    dp[6] = km * (c_U + c_vbar * vbar_U)
    dp[7] = m * (v_cmd - v)
    return a, km * c_gap, km * (-sum_dx - 1.0), km * (c_vbar * vbar_vl + sum_dx)


# -- its uniform flow (ringsumo.linear_stability) --------------------------------------------------------
def equilibrium_gaps(p, delta: float, v: float) -> tuple[float, float]:
    """Below U its command equals the leader's speed at the one gap dx2 (the start of its third region, where
    v_cmd = min(v_l, U)), which needs dx1 <= dx2 < dx3; at v = U every gap >= max(dx1, dx2) commands U; above
    U none."""
    dx1, dx2, dx3, U = p[3], p[4], p[5], p[6]
    if v < U:
        return (dx2, dx2) if dx1 <= dx2 < dx3 else FASTER
    return (max(dx1, dx2), math.inf) if v == U else SLOWER


def _breakpoints(p) -> tuple[float, ...]:
    return (float(p[6]),)


def _why_not(p, v: float) -> str | None:
    if not p[3] <= p[4] < p[5]:
        return f"and below U FollowerStopper holds no gap (it needs dx1 <= dx2 < dx3; got {p[3]:g}, {p[4]:g}, {p[5]:g})"
    return None


EQUILIBRIA = Equilibria(
    equilibrium_gaps,
    "FollowerStopper below U at the gap dx2, where its command equals the leader's speed (one-sided: the "
    "region above dx2); at v = U at any gap >= max(dx1, dx2)",
    breakpoints=_breakpoints,
    why_not=_why_not,
    from_above=True,  # dx2 starts its third region, whose partials are the ones taken there
)
