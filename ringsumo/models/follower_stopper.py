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
"""

import numpy as np

from ._piecewise import columns, maximum, minimum, where

PARAM_NAMES = ("d1", "d2", "d3", "dx1", "dx2", "dx3", "U", "k")
PARAM_UNITS = ("m/s^2", "m/s^2", "m/s^2", "m", "m", "m", "m/s", "1/s")
A_MIN, A_MAX = -5.0, 2.0  # acceleration clamp [m/s^2]
# A region is only entered with its lower threshold below the gap and the gap below its upper threshold, so
# its width is positive where used; the floor only keeps the unused branches finite.
_MIN_WIDTH = 1e-12


def _regions(gap, v, vl, p):
    d1, d2, d3, x1, x2, x3, U, k = columns(p)
    dvm = minimum(vl - v, 0.0)
    w = 0.5 * (dvm * dvm)
    dx = (x1 + w / d1, x2 + w / d2, x3 + w / d3)
    vbar = minimum(maximum(vl, 0.0), U)
    return (d1, d2, d3), (x1, x2, x3), U, k, dvm, dx, vbar


def accel(gap, v, vl, p):
    # written for few NumPy calls: with one AV every call is pure overhead, and this is the hot path
    _, _, U, k, _, (dx1, dx2, dx3), vbar = _regions(gap, v, vl, p)
    q = (gap - dx1) / maximum(dx2 - dx1, _MIN_WIDTH)
    r = (gap - dx2) / maximum(dx3 - dx2, _MIN_WIDTH)
    v_cmd = where(gap < dx1, 0.0,
                     where(gap < dx2, vbar * q, where(gap < dx3, vbar + (U - vbar) * r, U)))
    return minimum(maximum(k * (v_cmd - v), A_MIN), A_MAX)


def partials(gap, v, vl, p):
    """(a, da_dgap, da_dv, da_dvl, da_dp[..., 8]) taking the derivative of the active branch."""
    d, dx0, U, k, dvm, dx, vbar = _regions(gap, v, vl, p)
    z = 0.0 * (gap + v + vl + U)  # broadcast template
    D, E = np.maximum(dx[1] - dx[0], _MIN_WIDTH), np.maximum(dx[2] - dx[1], _MIN_WIDTH)
    q = (gap - dx[0]) / D
    r = (gap - dx[1]) / E
    b0 = gap < dx[0]
    b1 = ~b0 & (gap < dx[1])
    b2 = ~b0 & ~b1 & (gap < dx[2])
    b3 = ~b0 & ~b1 & ~b2
    v_cmd = np.where(b3, U + z, np.where(b2, vbar + (U - vbar) * r, np.where(b1, vbar * q, z)))
    # partials of v_cmd with respect to gap, dx1, dx2, dx3, vbar and U (U's direct appearance)
    c_gap = np.where(b2, (U - vbar) / E, np.where(b1, vbar / D, z))
    c_dx1 = np.where(b1, vbar * (q - 1.0) / D, z)
    c_dx2 = np.where(b2, (U - vbar) * (r - 1.0) / E, np.where(b1, -vbar * q / D, z))
    c_dx3 = np.where(b2, -(U - vbar) * r / E, z)
    c_vbar = np.where(b2, 1.0 - r, np.where(b1, q, z))
    c_U = np.where(b3, 1.0 + z, np.where(b2, r, z))
    c_dx = (c_dx1, c_dx2, c_dx3)
    # dx_j = dx_j^0 + dvm^2/(2 d_j), dvm = min(vl - v, 0): d dx_j/d vl = dvm/d_j = - d dx_j/d v
    ddx_dvl = [dvm / d[j] for j in range(3)]  # d(dx_j)/d(vl) = dvm / d_j
    vbar_vl = ((vl > 0.0) & (U > vl)) + z
    vbar_U = (vl > U) + z
    dvcmd_dvl = c_vbar * vbar_vl + sum(c_dx[j] * ddx_dvl[j] for j in range(3))
    dvcmd_dv = -sum(c_dx[j] * ddx_dvl[j] for j in range(3))
    raw = k * (v_cmd - v)
    m = ((raw > A_MIN) & (A_MAX > raw)) + z  # 1 where the clamp is inactive
    a = np.minimum(np.maximum(raw, A_MIN), A_MAX)
    km = k * m
    dp = np.stack(np.broadcast_arrays(
        *[km * c_dx[j] * (-dvm * dvm / (2.0 * d[j] * d[j])) for j in range(3)],
        km * c_dx1, km * c_dx2, km * c_dx3,
        km * (c_U + c_vbar * vbar_U),
        m * (v_cmd - v),
    ), axis=-1)
    return a, km * c_gap, km * (dvcmd_dv - 1.0), km * dvcmd_dvl, dp
