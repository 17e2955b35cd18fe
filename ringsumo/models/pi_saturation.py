"""PI with saturation (Stern et al. 2018, "Dissipation of stop-and-go waves via control of autonomous vehicles:
field experiments", Sec. 3.2): the controller FollowerStopper is usually compared with.

Parameters, in this order:
    U        [m/s]  target speed (Stern et al. use the AV's own average speed over the last 38 s; here a
                    parameter, like FollowerStopper's U, so that the controller is a function of the state)
    v_catch  [m/s]  extra speed to close a large gap
    g_l, g_u [m]    gaps where the catch-up speed starts and reaches v_catch
    gamma    [m]    width of the gap band over which the command blends from the leader's speed to the target
    dxs_min  [m]    smallest safety distance
    t_s      [s]    safety distance per m/s of approach speed v - v_l
    k        [1/s]  gain of the speed-tracking loop (1/dt tracks the command in one step)

    dxs = max(t_s (v - v_l), dxs_min)                  safety distance (Stern et al.: max(2 dv, 4))
    alpha = clip((gap - dxs) / gamma, 0, 1),  beta = 1 - alpha / 2
    v_target = U + v_catch clip((gap - g_l) / (g_u - g_l), 0, 1)
    v_cmd = beta (alpha v_target + (1 - alpha) v_l) + (1 - beta) v
    a = clip(k (v_cmd - v), A_MIN, A_MAX)

The safety distance grows with the approach speed v - v_l. Flow's copy of the controller takes dv = v_l - v,
with which the distance never widens while the AV closes in: with a fixed target speed U that drives an AV
into a slowing leader (tested on the road scenario); the approach speed is what a safety distance is for.

Stern et al.'s recursion filters the previous command, v_cmd(t+1) = beta (...) + (1 - beta) v_cmd(t). An AV
that tracks its command (setSpeed in SUMO, k = 1/dt here) drives at its previous command, v = v_cmd(t), so the
own speed stands in for it and the controller keeps no state of its own: the adjoint and the SUMO coupling
need nothing beyond (gap, v, v_l).

Compiled scalar functions ``accel(gap, v, vl, p)`` and ``partials(gap, v, vl, p, dp)`` (dp receives da/dp;
returns (a, da/dgap, da/dv, da/dvl)), each the derivative of the active branch of every clip.
"""

import math

from .._jit import njit
from ._piecewise import maximum, minimum, re
from .equilibrium import FASTER, SLOWER, Equilibria

PARAM_NAMES = ("U", "v_catch", "g_l", "g_u", "gamma", "dxs_min", "t_s", "k")
PARAM_UNITS = ("m/s", "m/s", "m", "m", "m", "m", "s", "1/s")
A_MIN, A_MAX = -5.0, 2.0  # acceleration clamp [m/s^2], FollowerStopper's, so the two compare on equal terms
_MIN_WIDTH = 1e-12  # g_u > g_l is required (ControllerSpec.ordered); the floor keeps the arithmetic finite


@njit
def accel(gap, v, vl, p):
    U, v_catch, g_l, g_u, gamma, dxs_min, t_s, k = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    dxs = maximum(t_s * (v - vl), dxs_min)
    alpha = minimum(maximum((gap - dxs) / gamma, 0.0), 1.0)
    beta = 1.0 - 0.5 * alpha
    s = minimum(maximum((gap - g_l) / maximum(g_u - g_l, _MIN_WIDTH), 0.0), 1.0)
    v_target = U + v_catch * s
    v_cmd = beta * (alpha * v_target + (1.0 - alpha) * vl) + (1.0 - beta) * v
    return minimum(maximum(k * (v_cmd - v), A_MIN), A_MAX)


@njit
def partials(gap, v, vl, p, dp):
    U, v_catch, g_l, g_u, gamma, dxs_min, t_s, k = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    z = 0.0 * (gap + v + vl + U)  # a zero of the common type
    # safety distance: which side of the max is active
    dv = v - vl  # approach speed
    by_speed = re(t_s * dv) > re(dxs_min)
    dxs = t_s * dv if by_speed else dxs_min + z
    # alpha, and where its clip is inactive
    ra = (gap - dxs) / gamma
    ca = 1.0 if (re(ra) > 0.0 and 1.0 > re(ra)) else 0.0
    alpha = minimum(maximum(ra, 0.0), 1.0)
    beta = 1.0 - 0.5 * alpha
    W = maximum(g_u - g_l, _MIN_WIDTH)
    r = (gap - g_l) / W
    cs = 1.0 if (re(r) > 0.0 and 1.0 > re(r)) else 0.0
    s = minimum(maximum(r, 0.0), 1.0)
    v_target = U + v_catch * s
    M = alpha * v_target + (1.0 - alpha) * vl
    v_cmd = beta * M + (1.0 - beta) * v
    # v_cmd's partials: through alpha (beta = 1 - alpha/2 moves with it), through v_target, and direct ones
    c_alpha = -0.5 * (M - v) + beta * (v_target - vl)
    c_vt = beta * alpha
    da_gap = ca / gamma  # d alpha / d gap; d alpha / d dxs = -da_gap
    ds_gap = cs / W  # d s / d gap
    raw = k * (v_cmd - v)
    m = 1.0 if (re(raw) > A_MIN and A_MAX > re(raw)) else 0.0  # 1 where the acceleration clamp is inactive
    km = k * m
    a = minimum(maximum(raw, A_MIN), A_MAX)
    ddxs_dv = t_s if by_speed else 0.0 * t_s  # and d dxs / d vl = -ddxs_dv
    d_gap = c_alpha * da_gap + c_vt * v_catch * ds_gap
    d_v = c_alpha * (-da_gap) * ddxs_dv + (1.0 - beta) - 1.0
    d_vl = c_alpha * (-da_gap) * (-ddxs_dv) + beta * (1.0 - alpha)
    dp[0] = km * c_vt
    dp[1] = km * c_vt * s
    dp[2] = km * c_vt * v_catch * (cs * (r - 1.0) / W)
    dp[3] = km * c_vt * v_catch * (-cs * r / W)
    dp[4] = km * c_alpha * (-ca * ra / gamma)
    dp[5] = km * c_alpha * (-da_gap) * (0.0 if by_speed else 1.0)
    dp[6] = km * c_alpha * (-da_gap) * (dv if by_speed else 0.0 * dv)
    dp[7] = m * (v_cmd - v)
    return a, km * d_gap, km * d_v, km * d_vl


# -- its uniform flow (ringsumo.linear_stability) --------------------------------------------------------
def equilibrium_gaps(p, delta: float, v: float) -> tuple[float, float]:
    """Its target speed U + v_catch clip((gap - g_l)/(g_u - g_l), 0, 1) equals v: at v = U any gap in
    [dxs_min, g_l], between U and U + v_catch the one gap where the ramp gives v, at U + v_catch every gap >=
    g_u. Below U the only equilibria are gaps <= dxs_min at any speed, where it copies its leader's speed: no
    isolated equilibrium."""
    U, v_catch, g_l, g_u, dxs_min = p[0], p[1], p[2], p[3], p[5]
    if v < U:
        return FASTER
    if v == U:
        return dxs_min, g_l
    if v < U + v_catch:
        s = g_l + (g_u - g_l) * (v - U) / v_catch
        return s, s
    return (g_u, math.inf) if v == U + v_catch else SLOWER


def _breakpoints(p) -> tuple[float, ...]:
    return (float(p[0]), float(p[0] + p[1]))


def _why_not(p, v: float) -> str | None:
    if v <= p[0]:
        return f"and below U = {p[0]:g} m/s PI has no isolated equilibrium (it copies its leader at any gap <= dxs_min)"
    return None


EQUILIBRIA = Equilibria(
    equilibrium_gaps,
    "PI with saturation where its target speed equals v: at U any gap in [dxs_min, g_l], above U on its catch-up ramp",
    breakpoints=_breakpoints,
    why_not=_why_not,
)
