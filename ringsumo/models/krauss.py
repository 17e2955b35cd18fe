"""SUMO's Krauss model (MSCFModel_Krauss, SUMO's default driver) under SUMO's default step
(semi-implicit Euler): a human's next speed from its gaps to the leaders SUMO sees, operation for operation as
SUMO 1.28 computes it, with the partial derivatives of each piece beside it. Compiled scalar functions (numba).

Unlike the IDM, Krauss plans a speed, not an acceleration: the next speed is the safe speed that lets the
follower stop behind its leader braking at its own deceleration (MSCFModel::maximumSafeFollowSpeed), capped by
what the vehicle can reach in one step and bounded by MSCFModel::finalizeSpeed, less the dawdling: sigma x
min(speed, accel) x r x dt for a random number r in [0, 1). With sigma = 0 SUMO still draws r and subtracts
0 x it, so the speed is exactly the bound, and the two simulators agree to the bit. With sigma > 0 the
internal drivers dawdle by numbers of their own (:func:`uniform`), drawn as SUMO draws them (one uniform per
human and step) but not the same numbers: the two then agree in distribution.

Parameters are the human table's: a = accel, b = decel (also the leader's apparentDecel, which ringsumo's
vTypes set to the leader's decel), T = tau, s0 = minGap (SUMO hands Krauss the gap with minGap taken off:
``gap2pred``), v0 = maxSpeed = the lane's speed for the vehicle (speedFactor 1); delta is not used. The
emergency deceleration is EMERGENCY_DECEL, the vTypes'.

Every function returns the value and its partials by (gap, v, vl): each piece's derivative on its active
branch, piecewise constants (SUMO's floor and integer truncation) at zero. The branch conditions read the real
part (ringsumo.models._piecewise.re), so the complex step runs through this very code.
"""

import numpy as np

from .._jit import njit
from ._piecewise import re

NUMERICAL_EPS = 0.001  # SUMO's NUMERICAL_EPS [m] (config.h)
EMERGENCY_DECEL_AMPLIFIER = 1.2  # MSCFModel.h
# [m/s^2] the humans' emergencyDecel in SUMO (ringsumo.sumo.vtypes): v - EMERGENCY_DECEL dt < 0 for every speed
# a ring vehicle reaches, so that finalizeSpeed's emergency bound never clamps
EMERGENCY_DECEL = 1.0e4


@njit
def brake_gap(vl, d, dt):
    """MSCFModel::brakeGapEuler(vl, d, 0): the distance a leader at speed vl covers braking by d a step until
    it stops (the step count truncated as C++ does); and its derivative by vl."""
    r = d * dt
    n = float(int(re(vl) / r))  # int(): toward zero
    return ((n * vl) - (((r * n) * (n + 1.0)) / 2.0)) * dt + vl * 0.0, n * dt


@njit
def max_safe_stop(gap, d, tau, dt):
    """MSCFModel::maximumSafeStopSpeedEuler(gap, d, tau): the speed from which braking by d each step, after
    the reaction time tau, stops within gap; and its derivative by gap."""
    g = gap - NUMERICAL_EPS
    if re(g) < 0.0:
        return 0.0 * g, 0.0
    b = d * dt
    t, s = tau, dt
    gr = re(g)
    n = np.floor(0.5 - ((t + (np.sqrt((s * s) + (4.0 * ((s * (((2.0 * gr) / b) - t)) + (t * t)))) * -0.5)) / s))
    h = ((((0.5 * n) * (n - 1.0)) * b) * s) + ((n * b) * t)
    q = (n * s) + t
    return (n * b) + ((g - h) / q), 1.0 / q


@njit
def emergency_decel(gap, v, vl, bl, e):
    """MSCFModel::calculateEmergencyDeceleration: the deceleration that still avoids the leader braking at bl
    (at most bl when that suffices); and its partials (gap, v, vl)."""
    if re(gap) <= 0.0:
        return e + 0.0 * v, 0.0 * v, 0.0 * v, 0.0 * v
    pb = ((0.5 * vl) * vl) / bl
    d = gap + pb
    b1 = ((0.5 * v) * v) / d
    if re(b1) <= bl:
        return b1, -b1 / d, v / d, -(b1 / d) * (vl / bl)
    b2 = (0.5 * ((v * v) - (vl * vl))) / gap
    return b2, -b2 / gap, v / gap, -vl / gap


@njit
def follow_speed(gap, v, vl, bl, a, b, tau, vmax, e, dt):
    """MSCFModel_Krauss::followSpeed under the Euler step, for gap2pred ``gap`` [m] to a leader at speed vl
    [m/s] that brakes at bl [m/s^2]: (speed, d/dgap, d/dv, d/dvl).

    maximumSafeFollowSpeed: the safe stop speed over the gap plus the leader's braking distance (at the
    larger of the two decelerations); where keeping it needs more than b (plus NUMERICAL_EPS), the emergency
    deceleration (amplified, at least b, at most what the safe speed asked); then at most maxNextSpeed."""
    if re(gap) >= 0.0:
        bg, dbg = brake_gap(vl, b if b > bl else bl, dt)
        x, dxg = max_safe_stop(gap + bg, b, tau, dt)
        xg, xv, xl = dxg, 0.0 * dxg, dxg * dbg
    else:
        x = v - e * dt
        xg, xv, xl = 0.0, 1.0, 0.0
        if not re(x) > 0.0:
            x, xv = 0.0 * x, 0.0
    if b != e:
        orig = (v - x) / dt
        if re(orig) > b + NUMERICAL_EPS:
            sd, sg, sv, sl = emergency_decel(gap, v, vl, bl, e)
            k = EMERGENCY_DECEL_AMPLIFIER
            sd, sg, sv, sl = k * sd, k * sg, k * sv, k * sl
            if not re(sd) > b:
                sd, sg, sv, sl = b + 0.0 * sd, 0.0 * sg, 0.0 * sv, 0.0 * sl
            if not re(sd) < re(orig):  # MIN2(sd, orig): orig = (v - x) / dt
                sd, sg, sv, sl = orig, -xg / dt, (1.0 - xv) / dt, -xl / dt
            x = v - sd * dt
            xg, xv, xl = -sg * dt, 1.0 - sv * dt, -sl * dt
            if not re(x) > 0.0:
                x, xg, xv, xl = 0.0 * x, 0.0 * xg, 0.0 * xv, 0.0 * xl
    # maxNextSpeed: MIN2(v + accel dt, maxSpeed)
    m = v + a * dt
    mv = 1.0
    if not re(m) < vmax:
        m, mv = vmax + 0.0 * m, 0.0
    if re(x) < re(m):
        return x, xg, xv, xl
    return m, 0.0 * xg, mv + 0.0 * xv, 0.0 * xl


@njit
def finalize(vp, vpg, vpv, vpl, v, a, b, vmax, e, dt, sigma=0.0, r=0.0):
    """MSCFModel::finalizeSpeed for the planned speed vp (its partials vpg, vpv, vpl) and the own speed v,
    then MSVehicle::executeMove's zeroing of tiny speeds and the Euler step's clamp at 0: the next speed
    and its partials. The lane's speed for the vehicle is vmax (speedFactor 1), the action step one step, no
    stops, no friction; the dawdle by sigma with the random number r (:func:`dawdle`)."""
    # vMin = MIN2(minNextSpeed(v), MAX2(vp, minNextSpeedEmergency(v)))
    lo, lov = v - b * dt, 1.0
    if not re(lo) > 0.0:
        lo, lov = 0.0 * lo, 0.0
    em, emv = v - e * dt, 1.0
    if not re(em) > 0.0:
        em, emv = 0.0 * em, 0.0
    if re(vp) > re(em):
        hi, hig, hiv, hil = vp, vpg, vpv, vpl
    else:
        hi, hig, hiv, hil = em, 0.0 * vpg, emv + 0.0 * vpv, 0.0 * vpl
    if re(lo) < re(hi):
        mn, mng, mnv, mnl = lo, 0.0 * hig, lov + 0.0 * hiv, 0.0 * hil
    else:
        mn, mng, mnv, mnl = hi, hig, hiv, hil
    # aMax = (MAX2(lane speed, vp) x 1 - v) / actionStepLength; v + aMax dt is the lane speed or vp, to rounding
    if vmax > re(vp):
        top, topg, topv, topl = vmax + 0.0 * vp, 0.0 * vpg, 0.0 * vpv, 0.0 * vpl
    else:
        top, topg, topv, topl = vp, vpg, vpv, vpl
    amax = ((top * 1.0) - v) / dt
    c1, c1g, c1v, c1l = v + amax * dt, topg, topv, topl
    # maxNextSpeed(v) = MIN2(v + accel dt, maxSpeed)
    c2, c2v = v + a * dt, 1.0
    if not re(c2) < vmax:
        c2, c2v = vmax + 0.0 * c2, 0.0
    # vMax = MIN3(c1, c2, vp) = MIN2(vp, MIN2(c1, c2))
    if re(c1) < re(c2):
        mx, mxg, mxv, mxl = c1, c1g, c1v, c1l
    else:
        mx, mxg, mxv, mxl = c2, 0.0 * c1g, c2v + 0.0 * c1v, 0.0 * c1l
    if re(vp) < re(mx):
        mx, mxg, mxv, mxl = vp, vpg, vpv, vpl
    # vMax = MAX2(vMin, vMax); patchSpeedBeforeLC: MAX2(vMin, dawdle2(vMax))
    if re(mn) > re(mx):
        mx, mxg, mxv, mxl = mn, mng, mnv, mnl
    mx, mxg, mxv, mxl = dawdle(mx, mxg, mxv, mxl, sigma, a, r, dt)
    if re(mn) > re(mx):
        mx, mxg, mxv, mxl = mn, mng, mnv, mnl
    # executeMove: |v'| < NUMERICAL_EPS_SPEED becomes 0; the Euler step clamps at 0
    if abs(re(mx)) < 0.1 * NUMERICAL_EPS * dt or not re(mx) > 0.0:
        return 0.0 * mx, 0.0 * mxg, 0.0 * mxv, 0.0 * mxl
    return mx, mxg, mxv, mxl


@njit
def dawdle(s, sg, sv, sl, sigma, a, r, dt):
    """MSCFModel_Krauss::dawdle2: the planned speed s (its partials) less sigma x min(s, accel) x r x dt for the
    random number r in [0, 1), at least 0. With sigma 0 it subtracts 0: the speed to the bit."""
    if re(s) < a:
        k = 1.0 - (sigma * r) * dt
        s = s - ((sigma * s) * r) * dt
        sg, sv, sl = k * sg, k * sv, k * sl
    else:
        s = s - ((sigma * a) * r) * dt
    if 0.0 > re(s):
        return 0.0 * s, 0.0 * sg, 0.0 * sv, 0.0 * sl
    return s, sg, sv, sl


_M1, _M2, _M3 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xD1B54A32D192ED03), np.uint64(0xAEF17502108EF2D9)
_F1, _F2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S11, _S27, _S30, _S31 = np.uint64(11), np.uint64(27), np.uint64(30), np.uint64(31)


@njit
def uniform(seed, t, i):
    """The random number in [0, 1) of vehicle i at step t of a run seeded by ``seed``: a counter-based draw
    (splitmix64's finaliser of the three counters), so that every evaluation of a run under other controller
    parameters sees the same numbers (common random numbers: the adjoint of a noisy run is the adjoint of
    that run), and a run can start at any step without drawing the ones before. Not SUMO's stream: SUMO draws
    from its own generators in its own order, so the two agree in distribution, not draw by draw."""
    z = np.uint64(seed) * _M1 + np.uint64(t) * _M2 + np.uint64(i) * _M3
    z = (z ^ (z >> _S30)) * _F1
    z = (z ^ (z >> _S27)) * _F2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * (1.0 / 9007199254740992.0)
