"""SUMO 1.28's EIDM humans (MSCFModel_EIDM) on ringsumo's ring of two equal lanes, operation for operation as SUMO
computes them. Compiled (numba). With their random terms off (sigmaleader = sigmagap = sigmaerror = 0) they are
SUMO's to the bit; with them on, they draw their own numbers into the same three processes a driver (§14:
:func:`normal`, :func:`driving_error`) and agree with SUMO in distribution.

This is docs/notes/eidm.md (cited as §N) compiled: the same steps in the same order as its executable form, the
pure-Python reference tests/eidm_reference.py, which tests/test_eidm_reference.py pins to libsumo to the bit.
The same rules hold here: every floating-point expression keeps SUMO's operands in SUMO's order (no FMA, no
fastmath: ringsumo._jit); min and max are SUMO's MIN2 / MAX2 (:func:`min2`, :func:`max2`: b on ties); the
calls into :func:`_v` happen in SUMO's order and number, since each updates the step's bookkeeping the next
one reads.

Unlike the IDM, an EIDM driver remembers: the values at its last action point, the estimates it extrapolates
between action points, its drive-off clock, SUMO's waiting and startup timers (§3). They live in a state array
S of shape (n, WIDTH), one row a vehicle, columns named below, which the step reads and writes in place; a run
starts from :func:`inserted` (SUMO's values at insertion), and a state carried on is S itself (SUMO's saved
state rounds it to 6 digits: §12). The lane a vehicle's front is on (0 or 1) is a column too: the look-ahead
(§5) and the leader search of the constant-acceleration heuristic (§5.4) need it where a lane is empty.

One step is :func:`plan` for every vehicle (planMove: the safe speed from what every vehicle was after the
previous step, §4), then for every vehicle :func:`startup_clock` and :func:`finalize` (executeMove's
finalizeSpeed, §8), then :func:`moved` for every vehicle (the state update). A finalizeSpeed writes only its own
vehicle's memory and reads no other vehicle's moved state, so all of them may go before the first move. Like
Krauss's, the model plans speeds: the kernels hold the planned speed where the IDM's acceleration goes
(ringsumo.kernels). An AV (driven by setSpeed with speed mode 0 in SUMO) plans and finalizes nothing the humans
can see; the humans read its lane, position, speed and acceleration, which :func:`moved` updates.

Scope, as the reference's (§0, §1, §10): EIDM's own parameters at SUMO's defaults (the vType ringsumo writes
sets none: TREACTION etc. below), each vehicle's IDM parameters its row of the human table (v0 = maxSpeed, tau,
minGap, accel, decel, delta), stepping = dt, speedFactor 1 and a lane speed of at least v0, startupDelay 0,
actionStepLength = dt (ringsumo.scenario.Scenario.human_model). The branches SUMO has but the ring never reaches
raise instead of guessing. No partial derivatives: EIDM's action points, stop list and override rules are
discrete (§12), so the adjoint does not run EIDM humans.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from . import krauss

# -- SUMO's constants (§2) -----------------------------------------------------------------------------------
EPS = 0.001  # NUMERICAL_EPS [m, m/s, m/s^2 alike]
HALTING_SPEED = 0.1  # SUMO_const_haltingSpeed [m/s]
SPEED_EPS = 0.01  # [m/s] below it a leader counts as standing in the CAH
POSITION_EPS = 0.1  # [m]
EST_REAC_THRESHOLD = 3.0  # [m/s]: below it, braking is an action point; the small-gap fix applies
CLUTCH_ENGAGE_SPEED = 0.5  # [m/s]: the jerk bound starts above twice this speed
POS_ACC_EPS = 0.05  # [m] EIDM_POS_ACC_EPS, added to the desired gap
STARTUP_WAIT_MS = 2000.0  # --startup-wait-threshold [ms] (SUMO's default)
INITIAL_TIME_SINCE_STARTUP_MS = 86_400_000.0  # [ms] MSVehicle's myTimeSinceStartup at insertion (24 h)
STOP_LINE_GAP = 1.0  # [m] the stop-line offset before a link (§5.2 B_k)
LOOK_AHEAD_LENGTHS = 5.0  # CRLL_LOOK_AHEAD: planMove looks at least this many vehicle lengths past its lane
FREE_GAP = 500.0  # [m] the gap freeSpeed hands to _v (§6)
LANES = 2  # edges of the ring (on two, lane 3 of the look-ahead is the own lane again: §5.4)

# -- EIDM's own parameters at SUMO 1.28's defaults (§0, §1; ringsumo's vType sets none of them) ---------------
TREACTION = 0.5  # [s] reaction time: action points every treaction / dt steps (§9)
TPREVIEW = 4.0  # [s] look-ahead of freeSpeed's braking branch (never taken on the ring)
CCOOLNESS = 0.99  # [-] weight of the constant-acceleration heuristic (CAH, §6.4)
JERKMAX = 3.0  # [m/s^3] bound on acceleration increases (Euler only, §8.1)
EPSILONACC = 1.0  # [m/s^2] a wish that drops by more is an early action point (§8.1)
TACCMAX = 1.2  # [s] duration of the drive-off (slow-to-start) term (§8.2)
MFLATNESS = 2.0  # [-] steepness of the drive-off tanh
MBEGIN = 0.7  # [-] offset of the drive-off tanh
TPERS_ESTIMATE = 10.0  # [s] tPersEstimate: time constant of the gap and leader-speed errors' processes
TPERS_DRIVE = 3.0  # [s] tPersDrive: time constant of the driving error's process

# -- the state's columns (§3) ---------------------------------------------------------------------------------
LANE = 0  # the edge (0 or 1) the front is on
ACC = 1  # myAcceleration [m/s^2]: (max(v', 0) - v) / dt of the last step
WAITING = 2  # myWaitingTime [ms]
SINCE_STARTUP = 3  # myTimeSinceStartup [ms]
MINACCEL, REALACC, REALLEADERACC = 4, 5, 6  # the running minima of one step (reset by finalizeSpeed)
WOULDACC, LASTACC, LASTREALACC, LASTLEADERACC = 7, 8, 9, 10  # the wish since the action point, values at it
T_OFF = 11  # [s] the last drive-off's start
V_EST_L, V_EST, S_EST = 12, 13, 14  # the estimates made at the action point
RMG = 15  # 1: the estimates are a follow call's (respect minGap), 0: a stop line's
AP = 16  # steps since the last action point (myap_update)
W_GAP, W_SPEED, W_ERROR = 17, 18, 19  # the random terms' Ornstein-Uhlenbeck processes (0 at insertion)
N_STOP = 20  # entries of the step's stop list
STOPS = 21  # the stop list: (acc, gap) pairs of the binding stop-line calls of the step
MAX_STOPS = 8  # a step looks at 2 lanes, 3 on short ones: at most that many stop lines
WIDTH = STOPS + 2 * MAX_STOPS


def inserted(lanes) -> np.ndarray:
    """S for vehicles just inserted on the given edges (0 or 1): SUMO's values at insertion (§3)."""
    lanes = np.asarray(lanes)
    S = np.zeros((lanes.shape[0], WIDTH))
    S[:, LANE] = lanes
    S[:, SINCE_STARTUP] = INITIAL_TIME_SINCE_STARTUP_MS
    S[:, [MINACCEL, REALACC, REALLEADERACC, WOULDACC]] = 100.0
    S[:, T_OFF] = -10.0
    S[:, RMG] = 1.0
    return S


@njit
def min2(a, b):
    return a if a < b else b


@njit
def max2(a, b):
    return a if a > b else b


@njit
def max_next_speed(v, accel, vmax, ts):
    return min2(v + accel * ts, vmax)


@njit
def min_next_speed(v, decel, ts, ballistic):
    if ballistic:
        return v - decel * ts
    return max2(v - decel * ts, 0.0)


@njit
def brake_gap(speed, headway, decel, ts, ballistic):
    """MSCFModel_EIDM::brakeGap(speed, decel, headway): MSCFModel's with the deceleration MAX2(decel, decel + 1)
    (§2)."""
    d = max2(decel, decel + 1.0)
    if ballistic:
        return 0.0 if speed <= 0 else speed * (headway + 0.5 * speed / d)
    speed_reduction = d * ts
    steps = int(speed / speed_reduction)
    return (steps * speed - speed_reduction * steps * (steps + 1) / 2) * ts + speed * headway


# -- who is where (§5.4): the ring's order gives every neighbour; no vehicle overtakes ---------------------------
@njit
def rearmost(x, S):
    """(rear[0], rear[1]): the rearmost vehicle with its front on each lane (the lowest index on a tie), -1 for
    none. A tuple, not an array: each call below that takes an array counts a reference to it."""
    r0, r1 = -1, -1
    for i in range(x.shape[0]):
        if S[i, LANE] == 0.0:
            if r0 < 0 or x[i] < x[r0]:
                r0 = i
        elif r1 < 0 or x[i] < x[r1]:
            r1 = i
    return r0, r1


@njit
def ahead_on_lane(x, S, i):
    """The next vehicle with its front on i's lane ahead of i, -1 for none: i's leader where that is on i's lane
    and ahead of it (by position, then index, as SUMO's lane lists are ordered)."""
    n = x.shape[0]
    j = i - 1 if i > 0 else n - 1
    if j != i and S[j, LANE] == S[i, LANE] and (x[j] > x[i] or (x[j] == x[i] and j > i)):
        return j
    return -1


@njit
def last_vehicle(x, S, rear, lane, exclude, length, L):
    """MSLane::getLastVehicleInformation on ``lane``: (the rearmost vehicle with its front on it, else one whose
    back is still on it, its back's position on ``lane`` [m]); (-1, 0) for none. ``exclude``: a vehicle not to
    count (-1: none)."""
    k = rear[lane]
    if k >= 0 and k == exclude:
        k = ahead_on_lane(x, S, k)
    if k >= 0:
        return k, x[k] - length
    k = rear[(lane + 1) % LANES]
    if k >= 0 and k == exclude:
        k = ahead_on_lane(x, S, k)
    if k >= 0 and x[k] < length:
        return k, (x[k] - length) + L
    return -1, 0.0


@njit
def leader(x, S, rear, i, dist, length, L):
    """MSVehicle::getLeader(dist), which the CAH asks for: the next vehicle on the own lane whatever the
    distance; else lane by lane, the last vehicle of each, given up once more than ``dist`` lies between."""
    j = ahead_on_lane(x, S, i)
    if j >= 0:
        return j
    lane = int(S[i, LANE])
    seen = L - x[i]
    for _ in range(4):
        lane = (lane + 1) % LANES
        if seen > dist:
            return -1
        k = last_vehicle(x, S, rear, lane, i, length, L)[0]
        if k >= 0:
            return k
        seen += L
    return -1


@njit
def lane_leader(x, S, rear, i, k, seen, min_gap, length, L):
    """(gap2pred [m], leader) of lane k of i's look-ahead (k = 1: its own lane), the gap less minGap (EIDM adds
    it back): §5.2 A_k. (0, -1) for none."""
    p = x[i]
    if k == 1:
        j = ahead_on_lane(x, S, i)
        if j >= 0:
            return ((x[j] - length) - p) - min_gap, j
        j = rear[(int(S[i, LANE]) + 1) % LANES]
        if j >= 0 and x[j] < length:  # its back still on i's lane: a partial occupant
            return (((x[j] - length) + L) - p) - min_gap, j
        return 0.0, -1
    m, back = last_vehicle(x, S, rear, (int(S[i, LANE]) + k - 1) % LANES, -1, length, L)
    if m < 0 or m == i:
        return 0.0, -1
    return ((back + seen) - L) - min_gap, m


# -- MSCFModel_EIDM::_v (§6) -------------------------------------------------------------------------------------
@njit
def _desired_gap(speed, lead, gap, rmg, tau, min_gap, accel, two_sqrt_ab, ts):
    """The IIDM's desired gap s* with EIDM's additions and its small-gap fix (§6.2)."""
    s = max2(0.0, speed * tau + speed * (speed - lead) / two_sqrt_ab)
    if rmg:
        s += min_gap + POS_ACC_EPS
        small = min_gap + (ts * 10 + 1) * POS_ACC_EPS
        stretch = np.sqrt(1 + 2 * POS_ACC_EPS / accel)
        if gap < small and speed < EST_REAC_THRESHOLD and s < gap * stretch:
            s = gap * stretch
    else:
        mgs = 0.05 + 0.20 * max2(0.25, accel)  # minGapStop_EPS
        s += mgs + POS_ACC_EPS
        stretch = np.sqrt(1 + POS_ACC_EPS / accel)
        if gap < mgs + 2 * POS_ACC_EPS and s < gap * stretch:
            s = gap * stretch
    return s


@njit
def _iidm(speed, s, gap, v0, accel, decel, delta, ego, ego_pow):
    """The improved IDM's acceleration (§6.3) at desired gap s and gap ``gap``; v0 is _v's MAX2(EPS, v0). A
    zero in a divisor gives C's inf or nan (the kernels' error model), as SUMO's arithmetic does. ``ego_pow`` is
    (ego / v0)^delta, computed once a vehicle and step: most calls are at the own speed ego (C's pow is most
    of a step's cost, and a pure function: the same bits)."""
    if speed <= v0:
        free = accel * (1.0 - (ego_pow if speed == ego else (speed / v0) ** delta))
        if s >= gap:
            return accel * (1.0 - (s * s) / (gap * gap))
        return free * (1.0 - (s / gap) ** ((2 * accel) / free))  # free = +0 at v0: the exponent +inf
    free = -decel * (1.0 - (v0 / speed) ** (accel * delta / decel))
    if s >= gap:
        return free + accel * (1.0 - (s * s) / (gap * gap))
    return free


@njit
def _cah(x, v, S, rear, i, ego, speed, lead, gap, s, acc, rmg, accel, decel, length, L, now, executing):
    """The constant-acceleration heuristic (§6.4), entered by calls that bind: (the acceleration blended towards
    the CAH's where the IIDM's is lower, the leader's acceleration the CAH assumed). ``rmg``: whether the
    estimates are a follow call's; ``executing``: a call from finalizeSpeed (§8.1)."""
    leader_acc = EPS
    # (SUMO looks for the leader on every call; only estimates of a follow call read it: the others skip the search)
    j = leader(x, S, rear, i, gap + 25, length, L) if rmg else -1
    if j >= 0 and lead >= SPEED_EPS:
        if executing:  # SUMO reads the leader's acceleration while the vehicles move, in an order not reproduced
            raise ValueError(
                "EIDM: the CAH of a stop re-evaluated in finalizeSpeed between action points, not reproduced "
                "(docs/notes/eidm.md 8.1)"
            )
        leader_acc = min2(S[j, ACC], accel)
        if gap > s * 3 / 2:
            leader_acc = leader_acc * (s * 3 / 2) / gap
    if lead < SPEED_EPS:
        lead = SPEED_EPS
    if S[i, T_OFF] + TACCMAX + EPS < now and ego > HALTING_SPEED:
        if lead * (speed - lead) <= -2 * gap * leader_acc:
            cah = (speed * speed * leader_acc) / (lead * lead - 2 * gap * leader_acc)
        elif speed - lead >= 0:
            cah = leader_acc - ((speed - lead) * (speed - lead)) / (2 * gap)
        else:
            cah = leader_acc
        if not (acc >= cah):
            acc = (1 - CCOOLNESS) * acc + CCOOLNESS * (cah + decel * np.tanh((acc - cah) / decel))
    return acc, leader_acc


@njit(inline="always")
def _estimates(S, i, ts, ego, sig_leader, sig_gap):
    """Between action points (§6.2, §9): the own speed, the leader's speed and the gap as extrapolated from the
    estimates kept at the last action point, whatever the call's own gap and leader, erring by the processes
    (§14); and whether those were a follow call's. (Inlined: a small piece of :func:`_v`.)"""
    since = S[i, AP] * ts
    est_speed = max2(S[i, V_EST] + S[i, LASTREALACC] * since, 0.0)
    est_rmg = S[i, RMG] != 0.0
    kept_gap = S[i, S_EST]
    if est_rmg:
        est_lead = S[i, V_EST_L] + S[i, LASTLEADERACC] * since
        if sig_leader != 0.0:
            est_lead = est_lead - (S[i, S_EST] * sig_leader) * S[i, W_SPEED]
        est_lead = max2(est_lead, 0.0)
        if sig_gap != 0.0:
            kept_gap = S[i, S_EST] * np.exp(sig_gap * S[i, W_GAP])
    else:
        est_lead = S[i, V_EST_L]
        if sig_gap != 0.0:
            kept_gap = S[i, S_EST] * np.exp(sig_gap * S[i, W_GAP] * min2(ego / EST_REAC_THRESHOLD, 1.0))
    est_gap = kept_gap - ((S[i, V_EST] + est_speed) / 2.0 - (S[i, V_EST_L] + est_lead) / 2.0) * since  # no floor
    return est_speed, est_lead, est_gap, est_rmg


@njit
def _v(x, v, S, rear, i, hp, length, L, ts, now, gap2pred, ego, pred, rmg, current, ego_pow, sig, executing):
    """One call of EIDM's speed function, its one sub-iteration (stepping = dt: §6.1, §6.2): followSpeed (rmg:
    respect minGap, a leader at ``pred``) and stopSpeed (not rmg, pred 0) alike. A ``current`` call (usage
    CURRENT; else CURRENT_WAIT, the stop lines) updates the step's bookkeeping (§6.5) and reads it back: its
    result depends on the calls before it. ``ego_pow``: (ego / max(EPS, v0))^delta (:func:`_iidm`). hp: vehicle
    i's (v0, tau, minGap, accel, decel, delta), a tuple; rear: :func:`rearmost`. ``sig``: (sigmaleader,
    sigmagap, sigmaerror): the estimates err by the vehicle's processes W_SPEED and W_GAP (§14; none where the
    sigmas are 0, exactly), freeSpeed's call too (its update 2 is its braking branch's only, which the ring never
    takes); ``executing``: a call from finalizeSpeed (§8.1), not from planMove."""
    v0_, tau, min_gap, accel, decel, delta = hp[0], hp[1], hp[2], hp[3], hp[4], hp[5]
    two_sqrt_ab = 2 * np.sqrt(accel * decel)
    v0 = max2(EPS, v0_)
    sig_leader, sig_gap = sig[0], sig[1]
    if rmg:
        gap = max2(EPS, gap2pred + max2(EPS, min_gap - 0.25))
        # the leader's speed as estimated (exactly max(pred, 0) at sigmaleader 0: §1)
        lead_speed = max2(pred - (gap * sig_leader) * S[i, W_SPEED], 0.0) if sig_leader != 0.0 else max2(pred, 0.0)
    else:
        gap = max2(EPS, gap2pred + (0.05 + 0.20 * max2(0.25, accel)))
        lead_speed = pred
    seen_gap = gap  # the gap as estimated now (exactly gap at sigmagap 0)
    if sig_gap != 0.0:
        seen_gap = gap * np.exp(
            sig_gap * S[i, W_GAP] if rmg else sig_gap * S[i, W_GAP] * min2(ego / EST_REAC_THRESHOLD, 1.0)
        )
    if current and S[i, AP] > 0:  # between action points: extrapolated from the last one's estimates
        est_speed, est_lead, est_gap, est_rmg = _estimates(S, i, ts, ego, sig_leader, sig_gap)
    else:  # an action point (or a stop-line call): what the vehicle sees now
        est_speed, est_lead, est_gap, est_rmg = ego, lead_speed, seen_gap, rmg
    s = _desired_gap(est_speed, est_lead, est_gap, est_rmg, tau, min_gap, accel, two_sqrt_ab, ts)
    acc = _iidm(est_speed, s, est_gap, v0, accel, decel, delta, ego, ego_pow)
    wanted = (max2(0.0, est_speed + acc * ts) - est_speed) / ts
    would = 0.0
    if current:  # the wish without the reaction time (no small-gap fix)
        ws = max2(0.0, ego * tau + ego * (ego - lead_speed) / two_sqrt_ab)
        ws += (min_gap + POS_ACC_EPS) if rmg else ((0.05 + 0.20 * max2(0.25, accel)) + POS_ACC_EPS)
        would = _iidm(ego, ws, seen_gap, v0, accel, decel, delta, ego, ego_pow)
        would = (max2(0.0, ego + would * ts) - ego) / ts
    binding = S[i, MINACCEL] > wanted - EPS  # (the minaccel before this call's update)
    leader_acc = EPS
    if binding and current:
        acc, leader_acc = _cah(
            x,
            v,
            S,
            rear,
            i,
            ego,
            est_speed,
            est_lead,
            est_gap,
            s,
            acc,
            est_rmg,
            accel,
            decel,
            length,
            L,
            now,
            executing,
        )
    new_speed = max2(0.0, ego + acc * ts)
    acc = (min2(new_speed, max_next_speed(ego, accel, v0_, ts)) - v[i]) / ts
    return _kept(S, i, ts, ego, new_speed, acc, binding, current, rmg, pred, gap, gap2pred, would, wanted, leader_acc)


@njit(inline="always")
def _kept(S, i, ts, ego, new_speed, acc, binding, current, rmg, pred, gap, gap2pred, would, wanted, leader_acc):
    """:func:`_v`'s bookkeeping of the step (§6.5) after its one iteration, and its result: a current call keeps
    the estimates at an action point, the wish, and the binding call's acceleration (a non-binding call returns
    that speed); a binding stop line joins the stop list. (Inlined: a piece of :func:`_v`.)"""
    if current:
        if binding and S[i, AP] == 0:  # the estimates of the next steps until the next action point
            S[i, V_EST_L], S[i, V_EST], S[i, S_EST], S[i, RMG] = pred, ego, gap, 1.0 if rmg else 0.0
        if S[i, WOULDACC] > would:
            S[i, WOULDACC] = would
        if S[i, REALACC] > acc and not binding:  # a lower acceleration of a call that did not bind
            acc = S[i, REALACC]
            new_speed = max2(0.0, ego + acc * ts)
        if binding:
            S[i, MINACCEL] = wanted
            if S[i, REALACC] > acc:
                S[i, REALACC] = acc
            S[i, REALLEADERACC] = leader_acc
    elif binding and not rmg:  # a binding stop line: finalizeSpeed may evaluate it again (§8.1)
        k = int(S[i, N_STOP])
        if k == MAX_STOPS:
            raise ValueError("EIDM: more binding stop lines in a step than ringsumo.models.eidm.MAX_STOPS")
        S[i, STOPS + 2 * k] = acc
        S[i, STOPS + 2 * k + 1] = gap2pred
        S[i, N_STOP] = k + 1
    return max2(0.0, new_speed)


# -- planMove (§5) -----------------------------------------------------------------------------------------------
@njit
def plan(x, v, S, rear, i, hp, length, L, ts, now, ballistic, sig):
    """MSVehicle::planMove of vehicle i on the ring (§5.1, §5.2): lane by lane, the leader, the stop line before
    the link at the lane's end and the next lane's speed limit, each a call into :func:`_v` in this order; then
    processLinkApproaches' choice of the safe speed (§7), returned. ``rear``: :func:`rearmost` of the step's
    start; every vehicle's x, v and S[:, LANE], S[:, ACC] as the step began."""
    vi = v[i]
    v0, tau, min_gap, accel, decel = hp[0], hp[1], hp[2], hp[3], hp[4]
    eps_speed = 0.1 * EPS * ts  # NUMERICAL_EPS_SPEED
    look_ahead = max2(length * LOOK_AHEAD_LENGTHS, length)
    max_v = max_next_speed(vi, accel, v0, ts)
    v_min_comfortable = min_next_speed(vi, decel, ts, ballistic)
    vv = max_v  # maximumLaneSpeedCF: EIDM plans from maxNextSpeed, not the lane's limit
    dist = max_v * ts + brake_gap(max_v, tau, decel, ts, ballistic)
    ego_pow = (vi / max2(EPS, v0)) ** hp[5]
    brake_dist = brake_gap(vi, 0.0, decel, ts, ballistic)
    seen = L - x[i]
    seen_non_internal = 0.0
    v_safe, decided = 0.0, False
    k = 1
    while True:
        gap2pred, j = lane_leader(x, S, rear, i, k, seen, min_gap, length, L)
        if j >= 0:
            vv = min2(
                vv, _v(x, v, S, rear, i, hp, length, L, ts, now, gap2pred, vi, v[j], True, True, ego_pow, sig, False)
            )
        stop_line = STOP_LINE_GAP
        if seen >= brake_dist:
            stop_line = min2(stop_line, seen - brake_dist)
        stop_line = max2(POSITION_EPS, stop_line)
        stop_dist = max2(0.0, seen - stop_line)
        request = vv > eps_speed
        v_wait = min2(
            vv, _v(x, v, S, rear, i, hp, length, L, ts, now, stop_dist, vi, 0.0, False, False, ego_pow, sig, False)
        )
        if not decided:  # §7: the last link's pass speed, or the first link without a request's wait speed
            if request:
                v_safe = vv
            else:
                v_safe, decided = v_wait, True
        if (not request or vv <= 0 or seen > dist) and k >= 2 and seen_non_internal > look_ahead:
            break
        # MSCFModel_EIDM::freeSpeed to the next lane's limit v0 (§6): a follow call on a leader 500 m ahead at v0
        if v0 < vi and seen < vi * (TPREVIEW + TREACTION):
            raise ValueError(
                "EIDM: freeSpeed's braking branch (a vehicle faster than the lane's limit) is not reproduced"
            )
        free = _v(x, v, S, rear, i, hp, length, L, ts, now, FREE_GAP, vi, v0, True, True, ego_pow, sig, False)
        vv = min2(max2(free, v_min_comfortable - EPS), vv)
        seen_non_internal += L
        seen += L
        k += 1
    return v_safe


# -- the random terms (§14): SUMO's noisy EIDM in distribution ---------------------------------------------------
@njit
def normal(seed, step, i, k):
    """A standard normal number of vehicle i's process k (0: gap, 1: leader speed, 2: driving error) at the run's
    step ``step``: Box-Muller on two of ringsumo.models.krauss's counter-based uniforms, so that a seed names one
    run whatever the controller (common random numbers) and a run resumes at any step. Not SUMO's numbers: SUMO
    draws from its global generator in its own order; the two agree in distribution."""
    u1 = krauss.uniform(seed, step, 8 * i + 2 * k)
    u2 = krauss.uniform(seed, step, 8 * i + 2 * k + 1)
    return np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(2.0 * np.pi * u2)


@njit
def driving_error(S, i, hp, v_max, sig_error):
    """patchSpeedBeforeLCEIDM's driving error [m/s^2] (§14, in SUMO 1.28's form): the process W_ERROR times
    sigmaerror, an intensity min(accel, 1.5, max(vMax - accel/2, 0)) and a weight 2.75^2 c^2 + 1 of the
    criticality c = min(max(s*/s_est - 1/2, -0.4), 0) of the kept estimates. Exactly 0 at sigmaerror 0."""
    if sig_error == 0.0:
        return 0.0
    tau, min_gap, accel, decel = hp[1], hp[2], hp[3], hp[4]
    v_est, v_est_l = S[i, V_EST], S[i, V_EST_L]
    s = max2(0.0, v_est * tau + v_est * (v_est - v_est_l) / (2 * np.sqrt(decel * accel)))
    if S[i, RMG] != 0.0:
        s += min_gap + POS_ACC_EPS
    else:
        s += (0.05 + 0.20 * max2(0.25, accel)) + POS_ACC_EPS
    intensity = min2(max2(v_max - 0.5 * accel, 0.0), min2(accel, 1.5))
    criticality = min2(max2(s / S[i, S_EST] - 0.5, -0.4), 0.0)
    return ((sig_error * S[i, W_ERROR]) * intensity) * (7.5625 * criticality * criticality + 1.0)


# -- executeMove (§8) --------------------------------------------------------------------------------------------
@njit
def _startup_held(S, i, step_ms):
    """MSCFModel::applyStartupDelay with startupDelay 0 and EIDM's addTime (§8.1): a vehicle that waited longer
    than the threshold starts at its next action point."""
    add_ms = S[i, AP] * step_ms
    elapsed_ms = S[i, SINCE_STARTUP] - step_ms
    if add_ms - elapsed_ms < step_ms:
        add_ms = 0.0
    return S[i, SINCE_STARTUP] > 0 and elapsed_ms < add_ms


@njit
def _slow_to_start(S, i, new_speed, cur, now, prev_acc, accel):
    """MSCFModel_EIDM::slowToStartTerm (§8.2): a drive-off from below the clutch speed starts a tanh ramp of
    taccmax. It runs on every accelerating step, and cur + (new - cur) is not always new: as written."""
    if new_speed == 0 or new_speed <= cur:
        return new_speed
    if (
        cur < CLUTCH_ENGAGE_SPEED
        and S[i, T_OFF] + 4.0 - EPS < now
        and S[i, AP] == 0
        and prev_acc < min2(accel / 4, 0.2)
    ):
        S[i, T_OFF] = now
    if S[i, T_OFF] + TACCMAX + EPS > now:
        ramp = np.tanh(((now - S[i, T_OFF]) * 2.0 / TACCMAX - MBEGIN) * MFLATNESS)
        return cur + (new_speed - cur) * (ramp + 1.0) / 2.0
    return cur + (new_speed - cur)


@njit
def finalize(x, v, S, rear, i, hp, length, L, ts, now, ballistic, v_pos, emergency_decel, sig, seed, step):
    """MSCFModel_EIDM::finalizeSpeed (§8.1) of vehicle i's planned speed v_pos: the stop lines re-evaluated, the
    speed bounds, the jerk bound (Euler), the startup hold, the drive-off term; then the action point's
    bookkeeping. The next speed, before executeMove's floor."""
    v0, accel, decel = hp[0], hp[3], hp[4]
    step_ms = float(round(ts * 1000.0))
    old_v = v[i]
    v_pos_ = v_pos
    expected = old_v + S[i, REALACC] * ts
    if (v_pos <= HALTING_SPEED and v_pos <= old_v) or not (v_pos > expected - EPS and v_pos < expected + EPS):
        ego_pow = (old_v / max2(EPS, v0)) ** hp[5]
        for e in range(int(S[i, N_STOP])):  # the binding stop line whose speed was taken: a call with full effect
            acc, gap = S[i, STOPS + 2 * e], S[i, STOPS + 2 * e + 1]
            if v_pos > old_v + acc * ts - EPS and v_pos < old_v + acc * ts + EPS:
                v_pos_ = _v(x, v, S, rear, i, hp, length, L, ts, now, gap, old_v, 0.0, False, True, ego_pow, sig, True)
    if ballistic:
        lo, lo_e = old_v - decel * ts, old_v - emergency_decel * ts
    else:
        lo, lo_e = max2(old_v - decel * ts, 0.0), max2(old_v - emergency_decel * ts, 0.0)
    v_min = min2(lo, max2(v_pos_, lo_e))
    v_max = max2(v_min, min2(max_next_speed(old_v, accel, v0, ts), v_pos_))
    if sig[2] != 0.0:  # patchSpeedBeforeLCEIDM's driving error (§14)
        v_next = max2(v_min, v_max + driving_error(S, i, hp, v_max, sig[2]) * ts)
    else:
        v_next = max2(v_min, v_max)
    prev_acc = S[i, ACC]
    if ballistic:
        v_next = max2(v_max, v_min)
    elif v_next > old_v and old_v > CLUTCH_ENGAGE_SPEED * 2 and S[i, T_OFF] + TACCMAX + EPS < now:
        if JERKMAX * ts + prev_acc < 0.0:
            v_next = max2(old_v + min2(v_next - old_v, (JERKMAX * 2 * ts + prev_acc) * ts), 0.0)
        else:
            v_next = max2(old_v + min2(v_next - old_v, (JERKMAX * ts + prev_acc) * ts), 0.0)
    # (the lower jerk branch needs vNext < vMax - EPS, and vNext is vMax here: §8.1)
    v_delay = 0.0 if _startup_held(S, i, step_ms) else v_next
    v_next = _slow_to_start(S, i, v_delay, old_v, now, prev_acc, accel)
    # (internalspeedlimit changes nothing on this ring, §8.3)
    if v_next > EST_REAC_THRESHOLD and (sig[0] != 0.0 or sig[1] != 0.0 or sig[2] != 0.0):  # the processes (§14)
        ke, kd = np.exp(-ts / TPERS_ESTIMATE), np.exp(-ts / TPERS_DRIVE)
        S[i, W_GAP] = ke * S[i, W_GAP] + np.sqrt(2 * ts / TPERS_ESTIMATE) * (0.5 * normal(seed, step, i, 0))
        S[i, W_SPEED] = ke * S[i, W_SPEED] + np.sqrt(2 * ts / TPERS_ESTIMATE) * (0.5 * normal(seed, step, i, 1))
        S[i, W_ERROR] = kd * S[i, W_ERROR] + np.sqrt(2 * ts / TPERS_DRIVE) * normal(seed, step, i, 2)
    if S[i, AP] == 0:
        S[i, LASTACC] = S[i, MINACCEL]
        S[i, WOULDACC] = S[i, MINACCEL]
        S[i, LASTREALACC] = S[i, REALACC]
        S[i, LASTLEADERACC] = S[i, REALLEADERACC]
    S[i, AP] = 0.0 if S[i, AP] >= TREACTION / ts - 1 - EPS else S[i, AP] + 1
    if (
        (S[i, WOULDACC] - S[i, LASTACC]) < -EPSILONACC
        or S[i, WOULDACC] < -emergency_decel
        or (old_v < EST_REAC_THRESHOLD and v_next < old_v)
    ):
        S[i, AP] = 0.0  # an early action point
    S[i, MINACCEL] = 100.0
    S[i, REALACC] = 100.0
    S[i, REALLEADERACC] = 100.0
    S[i, N_STOP] = 0.0
    return v_next


@njit
def startup_clock(S, i, v_safe, v, ts, accel):
    """executeMove's startup clock before finalizeSpeed (§8.0): reset when a vehicle that waited longer than
    the threshold is held at a standstill, else advanced a step."""
    step_ms = float(round(ts * 1000.0))
    raw_accel = (max2(v_safe, 0.0) - v) / ts
    if v_safe <= HALTING_SPEED * ts and S[i, WAITING] > STARTUP_WAIT_MS and raw_accel <= 0.5 * accel:
        S[i, SINCE_STARTUP] = 0.0
    else:
        S[i, SINCE_STARTUP] += step_ms


@njit
def moved(x, v, S, i, v_next, ts, L, ballistic, accel):
    """updateState of vehicle i to the next speed v_next (floored already), the lane advance and
    updateWaitingTime (§8.4): x[i], v[i] and the state in place. Every vehicle's, an AV's included (its v_next the
    commanded speed): the humans read its lane and acceleration."""
    step_ms = float(round(ts * 1000.0))
    vi = v[i]
    if ballistic:
        accel_ = (v_next - vi) / ts
        if vi + accel_ * ts >= 0:
            dx = (vi + 0.5 * (accel_ * ts)) * ts
        else:  # getDeltaPos' stop within the step (§9: a rounding case at a stop)
            dx = -((0.5 * vi * vi / (accel_ * ts)) * ts)
    else:
        v_next = max2(v_next, 0.0)
        dx = v_next * ts
    S[i, ACC] = (max2(v_next, 0.0) - vi) / ts
    v[i] = max2(v_next, 0.0)
    x[i] = x[i] + dx
    if x[i] > L:
        x[i] = x[i] - L
        S[i, LANE] = (S[i, LANE] + 1) % LANES
    if v_next <= HALTING_SPEED and S[i, ACC] <= 0.5 * accel:
        S[i, WAITING] += step_ms
    else:
        S[i, WAITING] = 0.0


@njit
def speed_floor(v_next, ts):
    """executeMove: a next speed below NUMERICAL_EPS_SPEED in magnitude is 0 (§8.4)."""
    if abs(v_next) < 0.1 * EPS * ts:
        return 0.0
    return v_next
