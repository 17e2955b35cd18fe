"""A pure-Python reference of SUMO 1.28's EIDM car-following model (MSCFModel_EIDM) with its random terms off
(sigmaleader = sigmagap = sigmaerror = 0), on ringsumo's single-lane ring of two equal edges: every vehicle's
lane, lane position and speed at every step, equal to libsumo's to the last bit (tests/test_eidm_reference.py).

It is the executable form of docs/notes/eidm.md (cited below as §N), which says what SUMO computes and why; this
module says it once more in code, in the order SUMO computes it:

- Every floating-point expression is written with SUMO's operands in SUMO's order. Python floats are IEEE
  doubles and SUMO's EIDM code is plain SSE2 arithmetic without FMA (§0), so each expression rounds as SUMO's
  does. Do not reorder, factor or "simplify" one: an ulp off at one step and the trajectories part a few steps
  later (the test shows it). What was left out of SUMO's expressions is exact: the terms multiplied by a sigma
  (x - 0 = x, g * exp(0) = g: §1) and the sub-step arithmetic of N = 1 (x - 0.0, x / 1: §1, §6.2, §8.2).
- Min and max are SUMO's MIN2 / MAX2 (b on ties, which decides -0 and NaN cases: §2), never min() / max().
- The calls into ``_v`` happen in SUMO's order and number (§5.3): a call's result depends on the calls before it
  in the same step (minaccel, realacc), and the stop-line calls, whose speed is seldom used, fill the stop list.

Scope (§0, §1, §10): one vehicle type; stepping = dt (one sub-iteration); speedFactor 1 and a lane speed of at
least maxSpeed, so the desired speed v0 is maxSpeed (§2); startupDelay 0; actionStepLength = dt; insertion at
time 0 with ``insertionChecks="none"``; no AV (nothing commands a speed). Branches SUMO has but that the ring
never reaches raise instead of guessing (§10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

# -- SUMO's constants (§2) -----------------------------------------------------------------------------------
EPS = 0.001  # NUMERICAL_EPS [m, m/s, m/s^2 alike]
HALTING_SPEED = 0.1  # SUMO_const_haltingSpeed [m/s]
SPEED_EPS = 0.01  # [m/s] below it a leader counts as standing in the CAH
POSITION_EPS = 0.1  # [m]
EST_REAC_THRESHOLD = 3.0  # [m/s] EIDM: below it, braking is an action point; the small-gap fix applies
CLUTCH_ENGAGE_SPEED = 0.5  # [m/s] EIDM: the jerk bound starts above twice this speed
POS_ACC_EPS = 0.05  # [m] EIDM_POS_ACC_EPS, added to the desired gap
STARTUP_WAIT_MS = 2000  # --startup-wait-threshold [ms] (SUMO's default): a longer wait resets the startup clock
INITIAL_TIME_SINCE_STARTUP_MS = 86_400_000  # [ms] MSVehicle's myTimeSinceStartup at insertion (24 h)
# the stop-line offset before a link: jmStoplineGap 1.0 m, capped by the link's foe visibility (4.5 m) less
# POSITION_EPS: MIN2(4.5 - 0.1, MAX2(1.0, 0.0)) = 1.0 [m] (§5.2 B_k)
STOP_LINE_GAP = 1.0
LOOK_AHEAD_LENGTHS = 5  # CRLL_LOOK_AHEAD: planMove looks at least this many vehicle lengths past the own lane
FREE_GAP = 500.0  # [m] the gap freeSpeed passes to _v (§6)
LANES = 2  # edges (lanes) of the ring: e0, e1; on two, lane 3 is the own lane again (§5.4)

CURRENT, CURRENT_WAIT = "current", "current-wait"  # SUMO's CalcReason of a _v call (§6.6)


def MIN2(a: float, b: float) -> float:
    return a if a < b else b


def MAX2(a: float, b: float) -> float:
    return a if a > b else b


def ieee_div(a: float, b: float) -> float:
    """a / b as C divides doubles: +-inf or NaN where Python raises. SUMO divides by a zero in the IIDM at v = v0
    (the exponent 2a / 0 = +inf: free driving meets it every step, §6.3), and may in the CAH."""
    if b != 0.0:
        return a / b
    if a != a or a == 0.0:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


@dataclass(frozen=True)
class VType:
    """The vType attributes EIDM reads (§2); the EIDM ones default to SUMO 1.28's defaults (§0, §1)."""

    accel: float  # accel [m/s^2]: maximum acceleration (no accel profile: getCurrentAccel = accel)
    decel: float  # decel [m/s^2]: comfortable deceleration
    emergency_decel: float  # emergencyDecel [m/s^2]
    tau: float  # tau [s]: desired time headway
    min_gap: float  # minGap [m]: the gap kept at a standstill
    delta: float  # delta [-]: the IDM's acceleration exponent
    length: float  # length [m]
    max_speed: float  # maxSpeed [m/s]: also the desired speed v0 (speedFactor 1, lane speed >= maxSpeed: §2)
    treaction: float = 0.5  # treaction [s]: reaction time, action points every treaction / dt steps (§9)
    tpreview: float = 4.0  # tpreview [s]: look-ahead of freeSpeed's braking branch (never taken here)
    ccoolness: float = 0.99  # ccoolness [-]: weight of the constant-acceleration heuristic (CAH, §6.4)
    jerkmax: float = 3.0  # jerkmax [m/s^3]: bound on acceleration increases (Euler only, §8.1)
    epsilonacc: float = 1.0  # epsilonacc [m/s^2]: a wish that drops by more is an early action point (§8.1)
    taccmax: float = 1.2  # taccmax [s]: duration of the drive-off (slow-to-start) term (§8.2)
    mflatness: float = 2.0  # Mflatness [-]: steepness of the drive-off tanh
    mbegin: float = 0.7  # Mbegin [-]: offset of the drive-off tanh


@dataclass(frozen=True)
class Ring:
    """The ring and SUMO's step: two edges e0, e1 of one length, linked straight, without internal lanes."""

    lane_length: float  # [m] each edge's (lane's) length, as SUMO has it (libsumo lane.getLength)
    dt: float  # [s] --step-length, whole milliseconds
    method: str = "euler"  # "euler", or "ballistic" (--step-method.ballistic true)

    def __post_init__(self):
        if self.method not in ("euler", "ballistic"):
            raise ValueError(f"method: 'euler' or 'ballistic', not {self.method!r}")
        if abs(self.dt * 1000 - round(self.dt * 1000)) > 1e-9 or self.dt <= 0:
            raise ValueError(f"dt must be a positive whole number of milliseconds, not {self.dt!r}")

    @property
    def step_ms(self) -> int:
        """DELTA_T [ms], the integer SUMO steps by."""
        return round(self.dt * 1000)


class Trajectory(NamedTuple):
    """(steps + 1, n) arrays, row 0 the state after insertion, vehicle order as given."""

    lanes: np.ndarray  # edge index 0 (e0) or 1 (e1)
    positions: np.ndarray  # lane position of the front [m]
    speeds: np.ndarray  # [m/s]


def run(vtype: VType, ring: Ring, lanes, positions, speeds, steps: int) -> Trajectory:
    """EIDM's ``steps`` steps from SUMO's state right after inserting every vehicle at time 0 (the first
    simulationStep: edge index, lane position and speed of each vehicle; nothing else is carried yet, §3)."""
    sim = _Simulation(vtype, ring, lanes, positions, speeds)
    n = len(sim.vehicles)
    L = np.zeros((steps + 1, n), dtype=np.int64)
    P = np.zeros((steps + 1, n))
    V = np.zeros((steps + 1, n))
    for t in range(steps + 1):
        if t:
            sim.step()
        L[t] = [veh.lane for veh in sim.vehicles]
        P[t] = [veh.pos for veh in sim.vehicles]
        V[t] = [veh.v for veh in sim.vehicles]
    return Trajectory(L, P, V)


class _Vehicle:
    """One vehicle's state: MSVehicle's fields that EIDM reads, and EIDM's VehicleVariables (§3), at their values
    after insertion."""

    __slots__ = (
        "index",  # the vehicle's place in the order given
        "lane",  # edge index
        "pos",  # lane position of the front [m]
        "v",  # mySpeed [m/s]
        "acc",  # myAcceleration [m/s^2]: (max(vNext, 0) - v) / dt of the last step
        "waiting_ms",  # myWaitingTime [ms]
        "since_startup_ms",  # myTimeSinceStartup [ms]
        "v_safe",  # planMove's result, executeMove's input [m/s]
        # EIDM's VehicleVariables: the running minima of one step (reset in finalizeSpeed) ...
        "minaccel",
        "realacc",
        "realleaderacc",
        "stop",  # [(acc, gap)] of the binding stop-line calls of the step
        # ... and what spans steps: the wish since the action point, the values at it, the estimates made at it
        "wouldacc",
        "lastacc",
        "lastrealacc",
        "lastleaderacc",
        "t_off",  # [s] the last drive-off's start
        "v_est_l",
        "v_est",
        "s_est",
        "rmg",  # myrespectMinGap of the estimates (a follow call, not a stop call)
        "ap",  # steps since the last action point (myap_update)
    )

    def __init__(self, index: int, lane: int, pos: float, v: float):
        self.index, self.lane, self.pos, self.v = index, lane, pos, v
        self.acc = 0.0
        self.waiting_ms = 0
        self.since_startup_ms = INITIAL_TIME_SINCE_STARTUP_MS
        self.v_safe = 0.0
        self.minaccel = self.realacc = self.realleaderacc = 100.0
        self.stop: list[tuple[float, float]] = []
        self.wouldacc = 100.0
        self.lastacc = self.lastrealacc = self.lastleaderacc = 0.0
        self.t_off = -10.0
        self.v_est_l = self.v_est = self.s_est = 0.0
        self.rmg = True
        self.ap = 0


class _Simulation:
    """SUMO's ring with EIDM vehicles: one ``step`` is MSNet's planMove of every vehicle, then executeMove of
    every vehicle (§4), so that every plan sees the state after the previous step."""

    def __init__(self, vtype: VType, ring: Ring, lanes, positions, speeds):
        self.t = vtype
        self.ballistic = ring.method == "ballistic"
        self.L = float(ring.lane_length)
        self.step_ms = ring.step_ms
        self.now_ms = 0
        self.now = 0.0  # SIMTIME [s] of the step being computed
        ts = self.ts = self.step_ms / 1000.0  # TS, computed as SUMO computes it (§2)
        state = zip(lanes, positions, speeds, strict=True)
        self.vehicles = [_Vehicle(i, int(ln), float(p), float(v)) for i, (ln, p, v) in enumerate(state)]
        # constant sub-expressions of SUMO's formulas, each computed exactly as SUMO writes it (§2, §6)
        t = vtype
        self.eps_speed = 0.1 * EPS * ts  # NUMERICAL_EPS_SPEED
        self.v0 = MAX2(EPS, t.max_speed)  # _v's v0 from v0_int (§6.1): constant on this ring (§8.3)
        self.two_sqrt_ab = 2 * math.sqrt(t.accel * t.decel)
        self.mgs = 0.05 + 0.20 * MAX2(0.25, t.accel)  # minGapStop_EPS
        self.follow_gap_add = MAX2(EPS, t.min_gap - 0.25)
        self.follow_gap_pae = t.min_gap + POS_ACC_EPS
        self.stop_gap_pae = self.mgs + POS_ACC_EPS
        self.small_gap_follow = t.min_gap + (ts * 10 + 1) * POS_ACC_EPS
        self.stretch_follow = math.sqrt(1 + 2 * POS_ACC_EPS / t.accel)
        self.small_gap_stop = self.mgs + 2 * POS_ACC_EPS
        self.stretch_stop = math.sqrt(1 + POS_ACC_EPS / t.accel)
        self.above_v0_exponent = t.accel * t.delta / t.decel
        self.brake_decel = MAX2(t.decel, t.decel + 1.0)  # EIDM's brakeGap override (§2)
        self.ap_reset = t.treaction / ts - 1 - EPS
        self.look_ahead = MAX2(t.length * LOOK_AHEAD_LENGTHS, t.length)
        # who is where, as the step began (§5.4): each lane's vehicles by position, and each one's rank
        self._by_lane: list[list[int]] = [[] for _ in range(LANES)]
        self._rank = [0] * len(self.vehicles)
        self._lane = [0] * len(self.vehicles)
        self._pos = [0.0] * len(self.vehicles)

    # -- MSCFModel's primitives (§2) ---------------------------------------------------------------------
    def max_next_speed(self, v: float) -> float:
        return MIN2(v + self.t.accel * self.ts, self.t.max_speed)

    def min_next_speed(self, v: float) -> float:
        if self.ballistic:
            return v - self.t.decel * self.ts
        return MAX2(v - self.t.decel * self.ts, 0.0)

    def min_next_speed_emergency(self, v: float) -> float:
        if self.ballistic:
            return v - self.t.emergency_decel * self.ts
        return MAX2(v - self.t.emergency_decel * self.ts, 0.0)

    def brake_gap(self, speed: float, headway: float) -> float:
        """MSCFModel_EIDM::brakeGap(speed, decel, headway): MSCFModel's with the deceleration MAX2(decel,
        decel + 1) (§2)."""
        d = self.brake_decel
        if self.ballistic:
            return 0.0 if speed <= 0 else speed * (headway + 0.5 * speed / d)
        speed_reduction = d * self.ts
        steps = int(speed / speed_reduction)
        return (steps * speed - speed_reduction * steps * (steps + 1) / 2) * self.ts + speed * headway

    # -- the step ----------------------------------------------------------------------------------------
    def step(self):
        self.now_ms += self.step_ms
        self.now = self.now_ms / 1000.0
        self._index_lanes()
        for i in range(len(self.vehicles)):
            self._plan(i)
        for veh in self.vehicles:
            self._execute(veh)

    def _index_lanes(self):
        for lane in self._by_lane:
            lane.clear()
        for i, veh in enumerate(self.vehicles):
            self._by_lane[veh.lane].append(i)
            self._lane[i], self._pos[i] = veh.lane, veh.pos
        for lane in self._by_lane:
            lane.sort(key=self._pos.__getitem__)  # stable: equal positions by vehicle index
            for r, i in enumerate(lane):
                self._rank[i] = r

    def _ahead_on_lane(self, i: int) -> int | None:
        """The next vehicle with its front on i's lane ahead of i, as the step began."""
        lane = self._by_lane[self._lane[i]]
        r = self._rank[i] + 1
        return lane[r] if r < len(lane) else None

    def _last_vehicle(self, lane: int, exclude: int | None = None) -> tuple[int, float] | None:
        """MSLane::getLastVehicleInformation on ``lane`` (§5.4): the rearmost vehicle with its front on it, or
        else one whose back is still on it (front on the lane after, pos < length); with its back's position on
        ``lane`` [m]. As the step began."""
        for k in self._by_lane[lane]:
            if k != exclude:
                return k, self._pos[k] - self.t.length
        for k in self._by_lane[(lane + 1) % LANES]:
            if k != exclude:
                p = self._pos[k]
                return (k, (p - self.t.length) + self.L) if p < self.t.length else None
        return None

    def _leader(self, i: int, dist: float) -> int | None:
        """MSVehicle::getLeader(dist) (§5.4), which the CAH asks for: the next vehicle on the own lane whatever
        the distance; else lane by lane, the last vehicle of each, given up once more than ``dist`` lies
        between."""
        ahead = self._ahead_on_lane(i)
        if ahead is not None:
            return ahead
        lane = self._lane[i]
        seen = self.L - self._pos[i]
        for _ in range(4):
            lane = (lane + 1) % LANES
            if seen > dist:
                return None
            last = self._last_vehicle(lane, exclude=i)
            if last is not None:
                return last[0]
            seen += self.L
        return None

    # -- planMove (§5) -----------------------------------------------------------------------------------
    def _plan(self, i: int):
        """MSVehicle::planMove on the ring (§5.1, §5.2): lane by lane, the leader (a, d), the stop line before
        the link at the lane's end (b, e) and the next lane's speed limit (c), each a call into ``_v`` in this
        order; then processLinkApproaches' choice of the safe speed (§7), kept for executeMove."""
        veh = self.vehicles[i]
        v, L = veh.v, self.L
        max_v = self.max_next_speed(v)
        v_min_comfortable = self.min_next_speed(v)
        vv = max_v  # maximumLaneSpeedCF: EIDM plans from maxNextSpeed, not the lane's limit
        dist = max_v * self.ts + self.brake_gap(max_v, self.t.tau)
        brake_dist = self.brake_gap(v, 0.0)
        seen = L - veh.pos
        seen_non_internal = 0.0
        v_safe, decided = 0.0, False
        k = 1
        while True:
            leader = self._lane_leader(i, k, seen)
            if leader is not None:
                gap2pred, lead = leader
                vv = MIN2(vv, self._v(veh, gap2pred, v, self.vehicles[lead].v, True, CURRENT))
            stop_line = STOP_LINE_GAP
            if seen >= brake_dist:
                stop_line = MIN2(stop_line, seen - brake_dist)
            stop_line = MAX2(POSITION_EPS, stop_line)
            stop_dist = MAX2(0.0, seen - stop_line)
            request = vv > self.eps_speed
            v_wait = MIN2(vv, self._v(veh, stop_dist, v, 0.0, False, CURRENT_WAIT))
            if not decided:  # §7: the last link's pass speed, or the first link without a request's wait speed
                v_safe, decided = (vv, False) if request else (v_wait, True)
            if (not request or vv <= 0 or seen > dist) and k >= 2 and seen_non_internal > self.look_ahead:
                break
            vv = MIN2(MAX2(self._free_speed(veh, v, seen), v_min_comfortable - EPS), vv)
            seen_non_internal += L
            seen += L
            k += 1
        veh.v_safe = v_safe

    def _lane_leader(self, i: int, k: int, seen: float) -> tuple[float, int] | None:
        """(gap2pred [m], leader) of lane k of i's look-ahead (k = 1: its own lane), the gap less minGap (EIDM
        adds it back): §5.2 A_k."""
        t, L, p = self.t, self.L, self._pos[i]
        if k == 1:
            j = self._ahead_on_lane(i)
            if j is not None:
                return ((self._pos[j] - t.length) - p) - t.min_gap, j
            nxt = self._by_lane[(self._lane[i] + 1) % LANES]
            if nxt and self._pos[nxt[0]] < t.length:  # its back still on i's lane: a partial occupant
                j = nxt[0]
                return (((self._pos[j] - t.length) + L) - p) - t.min_gap, j
            return None
        last = self._last_vehicle((self._lane[i] + k - 1) % LANES)
        if last is None or last[0] == i:
            return None
        m, back = last
        return ((back + seen) - L) - t.min_gap, m

    def _free_speed(self, veh: _Vehicle, v: float, seen: float) -> float:
        """MSCFModel_EIDM::freeSpeed to the next lane's limit v0 (§6): a follow call on a leader 500 m ahead
        at v0."""
        t, v0 = self.t, self.t.max_speed
        if v0 < v and seen < v * (t.tpreview + t.treaction):
            raise NotImplementedError(
                "EIDM's freeSpeed braking branch (update 2, internalsecuregap): a vehicle faster than the next "
                "lane's limit, which this ring's equal lanes never have (docs/notes/eidm.md §6, §10)"
            )
        return self._v(veh, FREE_GAP, v, v0, True, CURRENT)

    # -- MSCFModel_EIDM::_v (§6) -------------------------------------------------------------------------
    def _v(self, veh: _Vehicle, gap2pred: float, ego: float, pred: float, rmg: bool, usage: str, executing=False):
        """One call of EIDM's speed function, the one sub-iteration of stepping = dt (§6.1, §6.2): followSpeed
        (``rmg``: respect minGap, a leader at ``pred``) and stopSpeed (not ``rmg``, ``pred`` 0) alike. A CURRENT
        call updates the step's bookkeeping (§6.5) and reads it back: its result depends on the calls before
        it. ``executing``: called from finalizeSpeed (§8.1), not from planMove."""
        ts = self.ts
        if rmg:
            gap = MAX2(EPS, gap2pred + self.follow_gap_add)
            lead_speed = MAX2(pred, 0.0)  # the leader's speed, its estimation error 0 (§1)
        else:
            gap = MAX2(EPS, gap2pred + self.mgs)
            lead_speed = pred
        if usage == CURRENT and veh.ap > 0:
            est_speed, est_lead, est_gap, est_rmg = self._estimates(veh)
        else:  # an action point (or a stop-line call): what the vehicle sees now
            est_speed, est_lead, est_gap, est_rmg = ego, lead_speed, gap, rmg
        s = self._desired_gap(est_speed, est_lead, est_gap, est_rmg)
        acc = self._iidm(est_speed, s, est_gap)
        wanted = (MAX2(0.0, est_speed + acc * ts) - est_speed) / ts
        would = 0.0
        if usage == CURRENT:  # the wish without the reaction time (no small-gap fix)
            ws = MAX2(0.0, ego * self.t.tau + ego * (ego - lead_speed) / self.two_sqrt_ab)
            ws += self.follow_gap_pae if rmg else self.stop_gap_pae
            would = self._iidm(ego, ws, gap)
            would = (MAX2(0.0, ego + would * ts) - ego) / ts
        binding = veh.minaccel > wanted - EPS  # (the minaccel before this call's update)
        leader_acc = EPS
        if binding and usage == CURRENT:
            acc, leader_acc = self._cah(veh, ego, est_speed, est_lead, est_gap, s, acc, est_rmg, executing)
        new_speed = MAX2(0.0, ego + acc * ts)
        # the step's bookkeeping (§6.5)
        acc = (MIN2(new_speed, self.max_next_speed(ego)) - veh.v) / ts
        if usage == CURRENT:
            if binding and veh.ap == 0:  # the estimates of the next steps until the next action point
                veh.v_est_l, veh.v_est, veh.s_est, veh.rmg = pred, ego, gap, rmg
            if veh.wouldacc > would:
                veh.wouldacc = would
            if veh.realacc > acc and not binding:  # a lower acceleration of a call that did not bind
                acc = veh.realacc
                new_speed = MAX2(0.0, ego + acc * ts)
            if binding:
                veh.minaccel = wanted
                if veh.realacc > acc:
                    veh.realacc = acc
                veh.realleaderacc = leader_acc
        elif binding and not rmg:  # a binding stop line: finalizeSpeed may evaluate it again (§8.1)
            veh.stop.append((acc, gap2pred))
        return MAX2(0.0, new_speed)

    def _estimates(self, veh: _Vehicle) -> tuple[float, float, float, bool]:
        """Between action points (§6.2, §9): the own speed, the leader's speed and the gap as extrapolated from
        the estimates made at the last action point, whatever the call's own gap and leader; and whether those
        were a follow call's."""
        since = veh.ap * self.ts
        speed = MAX2(veh.v_est + veh.lastrealacc * since, 0.0)
        rmg = veh.rmg
        if rmg:
            lead = MAX2(veh.v_est_l + veh.lastleaderacc * since, 0.0)
        else:
            lead = veh.v_est_l
        gap = veh.s_est - ((veh.v_est + speed) / 2.0 - (veh.v_est_l + lead) / 2.0) * since  # no floor: may be <= 0
        return speed, lead, gap, rmg

    def _desired_gap(self, speed: float, lead: float, gap: float, rmg: bool) -> float:
        """The IIDM's desired gap s* with EIDM's additions and its small-gap fix (§6.2)."""
        s = MAX2(0.0, speed * self.t.tau + speed * (speed - lead) / self.two_sqrt_ab)
        if rmg:
            s += self.follow_gap_pae
            if gap < self.small_gap_follow and speed < EST_REAC_THRESHOLD and s < gap * self.stretch_follow:
                s = gap * self.stretch_follow
        else:
            s += self.stop_gap_pae
            if gap < self.small_gap_stop and s < gap * self.stretch_stop:
                s = gap * self.stretch_stop
        return s

    def _iidm(self, speed: float, s: float, gap: float) -> float:
        """The improved IDM's acceleration (§6.3) at desired gap ``s`` and gap ``gap``."""
        a, v0 = self.t.accel, self.v0
        if speed <= v0:
            free = a * (1.0 - math.pow(speed / v0, self.t.delta))
            if s >= gap:
                return a * (1.0 - ieee_div(s * s, gap * gap))
            return free * (1.0 - math.pow(s / gap, ieee_div(2 * a, free)))  # free = +0 at v0: exponent +inf
        free = -self.t.decel * (1.0 - math.pow(v0 / speed, self.above_v0_exponent))
        if s >= gap:
            return free + a * (1.0 - ieee_div(s * s, gap * gap))
        return free

    def _cah(self, veh, ego, speed, lead, gap, s, acc, rmg, executing) -> tuple[float, float]:
        """The constant-acceleration heuristic (§6.4), entered by calls that bind: the acceleration blended
        towards the CAH's where the IIDM's is lower, and the leader's acceleration the CAH assumed."""
        t = self.t
        leader_acc = EPS
        j = self._leader(veh.index, gap + 25)
        if j is not None and rmg and lead >= SPEED_EPS:
            if executing:
                raise NotImplementedError(
                    "the CAH of a stop re-evaluated in finalizeSpeed between action points reads the leader's "
                    "acceleration while the vehicles move, in an order not reproduced here (docs/notes/eidm.md "
                    "§8.1: never seen on the ring)"
                )
            leader_acc = MIN2(self.vehicles[j].acc, t.accel)
            if gap > s * 3 / 2:
                leader_acc = leader_acc * (s * 3 / 2) / gap
        if lead < SPEED_EPS:
            lead = SPEED_EPS
        if veh.t_off + t.taccmax + EPS < self.now and ego > HALTING_SPEED:
            if lead * (speed - lead) <= -2 * gap * leader_acc:
                cah = ieee_div(speed * speed * leader_acc, lead * lead - 2 * gap * leader_acc)
            elif speed - lead >= 0:
                cah = leader_acc - ieee_div((speed - lead) * (speed - lead), 2 * gap)
            else:
                cah = leader_acc
            if not (acc >= cah):
                acc = (1 - t.ccoolness) * acc + t.ccoolness * (cah + t.decel * math.tanh((acc - cah) / t.decel))
        return acc, leader_acc

    # -- executeMove (§8) --------------------------------------------------------------------------------
    def _execute(self, veh: _Vehicle):
        """MSVehicle::executeMove of a vehicle that plans no stop and changes no lane (§8.0, §8.4): the startup
        clock, finalizeSpeed, the speed floor, updateState (Euler or ballistic), the lane advance and
        updateWaitingTime."""
        ts, a = self.ts, self.t.accel
        v_safe = veh.v_safe
        raw_accel = (MAX2(v_safe, 0.0) - veh.v) / ts
        if v_safe <= HALTING_SPEED * ts and veh.waiting_ms > STARTUP_WAIT_MS and raw_accel <= 0.5 * a:
            veh.since_startup_ms = 0
        else:
            veh.since_startup_ms += self.step_ms
        v_next = self._finalize_speed(veh, v_safe)
        # (MAX2(vNext, vSafeMin) for vNext > 0 with vSafeMin = -DBL_MAX: the identity)
        if abs(v_next) < self.eps_speed:
            v_next = 0.0
        if self.ballistic:
            accel = (v_next - veh.v) / ts
            if veh.v + accel * ts >= 0:
                dx = (veh.v + 0.5 * (accel * ts)) * ts
            else:  # getDeltaPos' stop within the step (§9: a rounding case at a stop)
                dx = -((0.5 * veh.v * veh.v / (accel * ts)) * ts)
        else:
            v_next = MAX2(v_next, 0.0)
            dx = v_next * ts
        veh.acc = (MAX2(v_next, 0.0) - veh.v) / ts
        veh.v = MAX2(v_next, 0.0)
        veh.pos += dx
        if veh.pos > self.L:
            veh.pos -= self.L
            veh.lane = (veh.lane + 1) % LANES
        if v_next <= HALTING_SPEED and veh.acc <= 0.5 * a:
            veh.waiting_ms += self.step_ms
        else:
            veh.waiting_ms = 0

    def _finalize_speed(self, veh: _Vehicle, v_pos: float) -> float:
        """MSCFModel_EIDM::finalizeSpeed (§8.1): the stop lines re-evaluated, the speed bounds, the jerk bound
        (Euler), the startup hold, the drive-off term; then the action point's bookkeeping."""
        t, ts = self.t, self.ts
        old_v = veh.v
        v_pos_ = v_pos
        expected = old_v + veh.realacc * ts
        if (v_pos <= HALTING_SPEED and v_pos <= old_v) or not (v_pos > expected - EPS and v_pos < expected + EPS):
            for acc, gap in veh.stop:  # the binding stop line whose speed was taken: a call with full effect
                if v_pos > old_v + acc * ts - EPS and v_pos < old_v + acc * ts + EPS:
                    v_pos_ = self._v(veh, gap, old_v, 0.0, False, CURRENT, executing=True)
        v_min = MIN2(self.min_next_speed(old_v), MAX2(v_pos_, self.min_next_speed_emergency(old_v)))
        v_max = MAX2(v_min, MIN2(self.max_next_speed(old_v), v_pos_))
        v_next = MAX2(v_min, v_max)  # patchSpeedBeforeLCEIDM, its driving error 0 (§1)
        prev_acc = veh.acc
        now = self.now
        if self.ballistic:
            v_next = MAX2(v_max, v_min)
        elif v_next > old_v and old_v > CLUTCH_ENGAGE_SPEED * 2 and veh.t_off + t.taccmax + EPS < now:
            if t.jerkmax * ts + prev_acc < 0.0:
                v_next = MAX2(old_v + MIN2(v_next - old_v, (t.jerkmax * 2 * ts + prev_acc) * ts), 0.0)
            else:
                v_next = MAX2(old_v + MIN2(v_next - old_v, (t.jerkmax * ts + prev_acc) * ts), 0.0)
        # (the lower jerk branch needs vNext < vMax - EPS, and vNext is vMax here: §8.1)
        v_delay = 0.0 if self._startup_held(veh) else v_next
        v_next = self._slow_to_start(veh, v_delay, old_v, now, prev_acc)
        # (internalspeedlimit changes nothing on this ring, §8.3; the Wiener processes have no effect, §1)
        if veh.ap == 0:
            veh.lastacc = veh.wouldacc = veh.minaccel
            veh.lastrealacc = veh.realacc
            veh.lastleaderacc = veh.realleaderacc
        veh.ap = 0 if float(veh.ap) >= self.ap_reset else veh.ap + 1
        if (
            (veh.wouldacc - veh.lastacc) < -t.epsilonacc
            or veh.wouldacc < -t.emergency_decel
            or (old_v < EST_REAC_THRESHOLD and v_next < old_v)
        ):
            veh.ap = 0  # an early action point
        veh.minaccel = veh.realacc = veh.realleaderacc = 100.0
        veh.stop = []
        return v_next

    def _startup_held(self, veh: _Vehicle) -> bool:
        """MSCFModel::applyStartupDelay with startupDelay 0 and EIDM's addTime (§8.1): a vehicle that waited
        longer than the threshold starts at its next action point. (All terms are whole steps, so the delay
        left is at least one step: the speed is 0, never a fraction.)"""
        add_ms = veh.ap * self.step_ms
        elapsed_ms = veh.since_startup_ms - self.step_ms
        if add_ms - elapsed_ms < self.step_ms:
            add_ms = 0
        return veh.since_startup_ms > 0 and elapsed_ms < add_ms

    def _slow_to_start(self, veh: _Vehicle, new_speed: float, cur: float, now: float, prev_acc: float) -> float:
        """MSCFModel_EIDM::slowToStartTerm (§8.2): a drive-off from below the clutch speed starts a tanh ramp of
        taccmax. It runs on every accelerating step, and cur + (new - cur) is not always new: as written."""
        t = self.t
        if new_speed == 0 or new_speed <= cur:
            return new_speed
        if (
            cur < CLUTCH_ENGAGE_SPEED
            and veh.t_off + 4.0 - EPS < now
            and veh.ap == 0
            and prev_acc < MIN2(t.accel / 4, 0.2)
        ):
            veh.t_off = now
        if veh.t_off + t.taccmax + EPS > now:
            ramp = math.tanh(((now - veh.t_off) * 2.0 / t.taccmax - t.mbegin) * t.mflatness)
            return cur + (new_speed - cur) * (ramp + 1.0) / 2.0
        return cur + (new_speed - cur)
