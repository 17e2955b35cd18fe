"""SUMO's geometry of the ring: positions on lanes (edges), and the gaps SUMO computes from them.

The `sumo` flavours keep each vehicle's position as SUMO does, relative to the start of the lane it is on,
in [0, lane length]; a vehicle that passes the end of its lane continues on the next one with the lane
length subtracted (exact, by Sterbenz's lemma). The gap arithmetic below is SUMO's, operation for operation,
so that the flavour reproduces SUMO's trajectories to the bit. It was established against SUMO 1.28
(MSVehicle::planMoveInternal / adaptToLeaders and vehicle.getLeader) by comparing every vehicle-step of an
8,000-step sumo-twin run: all 328,000 next speeds agreed exactly.

On a ring of equal lanes the absolute lane index never enters the dynamics: only whether a leader is on the
next lane, which shows as its lane position being behind the follower's (no overtaking; no lane empty).
"""

from __future__ import annotations

import numpy as np

from ._jit import njit
from .models._piecewise import re

OVERTAKE_MARGIN = 20.0  # [m]: more than a follower can pass its leader by in one step


def ring_to_lanes(x, ring_length, edges: int):
    """(lane index, lane position) of ring coordinates; the lane positions are the ones written into SUMO's
    routes as departPos."""
    pos = np.mod(np.asarray(x, dtype=float), ring_length)
    seg = ring_length / edges
    j = np.minimum((pos // seg).astype(int), edges - 1)
    return j, pos - j * seg


@njit
def leader_gap(p, p_lead, lane_length, length, min_gap):
    """SUMO's vehicle.getLeader(...)[1] + minGap: the bumper gap the AV controller is fed in SUMO. A leader whose
    back is still on the own lane counts from its back position there; one fully on the next lane from the
    distance to the lane end.

    A follower that has passed its leader by d sees it as on the next lane, at gap lane_length - length - d; no
    legitimate gap comes within OVERTAKE_MARGIN of that (the lane between would be all but empty), so it shows
    as the negative gap it is: a collision never hides behind the lane arithmetic."""
    back = p_lead - length
    if re(p_lead) < re(p):  # the leader is on the next lane
        if re(p_lead) < length:  # ... with its back still on the own lane
            g = (back + lane_length) - p
        else:
            g = (lane_length - p) + back
    else:
        g = back - p
    g = (g - min_gap) + min_gap
    if re(g) > lane_length - length - OVERTAKE_MARGIN:
        g = g - lane_length
    return g


@njit
def own_lane_gap2pred(p, p_lead, lane_length, length, min_gap):
    """SUMO's gap2pred (the bumper gap less the follower's minGap) to the leader seen on the own lane
    (MSVehicle::adaptToLeaders), as the car-following models receive it; and whether there is one: a leader
    whose front is on the next lane still occupies the own lane while its back is there."""
    back = p_lead - length
    cross = re(p_lead) < re(p)
    partial = cross and re(p_lead) < length
    if partial:
        back = back + lane_length
    return (back - p) - min_gap, (not cross) or partial


@njit
def own_lane_gap(p, p_lead, lane_length, length, min_gap):
    """:func:`own_lane_gap2pred` as SUMO's IDM uses it (it adds minGap back)."""
    g, has = own_lane_gap2pred(p, p_lead, lane_length, length, min_gap)
    return g + min_gap, has


@njit
def next_lane_gap2pred(p, p_next, lane_length, length, min_gap):
    """gap2pred to the last vehicle of the next lane (planMoveInternal's look-ahead)."""
    return (((p_next - length) + ((lane_length - p) + lane_length)) - lane_length) - min_gap


@njit
def next_lane_gap(p, p_next, lane_length, length, min_gap):
    """:func:`next_lane_gap2pred` as SUMO's IDM uses it (minGap added back)."""
    return next_lane_gap2pred(p, p_next, lane_length, length, min_gap) + min_gap


@njit
def next_lane_rearmost(p, far):
    """far[i] = index of the rearmost vehicle on the lane after vehicle i's own lane.

    The frontmost vehicle of a lane is the one whose leader is on the next lane; going ahead from vehicle i
    (i, i-1, ...) the first such vehicle m is the front of i's lane, and m's leader the rear of the next one.
    """
    n = p.shape[0]
    last = -1  # the frontmost vehicle with the highest index: where the search wraps past vehicle 0
    for m in range(n):
        if re(p[m - 1 if m > 0 else n - 1]) < re(p[m]):
            last = m
    front = last
    for i in range(n):
        if re(p[i - 1 if i > 0 else n - 1]) < re(p[i]):
            front = i
        far[i] = front - 1 if front > 0 else n - 1


@njit
def wrap(p, lane_length):
    """SUMO moves a vehicle past the end of its lane onto the next one (MSVehicle::executeMove)."""
    return p - lane_length if re(p) > lane_length else p


@njit
def _lanes_to_ring(P, lane_length, edges, R):
    n = P.shape[1]
    wraps = 0
    for t in range(P.shape[0]):
        if t and P[t, n - 1] < P[t - 1, n - 1] - 0.5 * lane_length:
            wraps += 1  # the last vehicle moved onto the next lane
        lane = wraps
        R[t, n - 1] = (lane % edges) * lane_length + P[t, n - 1]
        for i in range(n - 2, -1, -1):
            if P[t, i] < P[t, i + 1]:  # vehicle i+1's leader (vehicle i) is one lane further
                lane += 1
            R[t, i] = (lane % edges) * lane_length + P[t, i]


def lanes_to_ring(P, lane_length, edges: int):
    """Ring coordinates of recorded lane positions P (steps, n), for plots and comparisons: the lane of the last
    vehicle counts its wraps over time, the others follow by the lane changes between neighbours."""
    P = np.require(P, float, ["C"])
    R = np.empty_like(P)
    _lanes_to_ring(P, float(lane_length), int(edges), R)
    return R
