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


def _re(z):
    return z.real if np.iscomplexobj(z) else z


def ring_to_lanes(x, ring_length, edges: int):
    """(lane index, lane position) of ring coordinates; the lane positions are the ones written into SUMO's
    routes as departPos."""
    pos = np.mod(np.asarray(x, dtype=float), ring_length)
    seg = ring_length / edges
    j = np.minimum((pos // seg).astype(int), edges - 1)
    return j, pos - j * seg


def leader_on_next_lane(p, p_lead):
    return _re(p_lead) < _re(p)


def leader_geometry(p, p_lead, length):
    """(cross, partial, back): the leader is on the next lane; its back is still on the own lane; its back's
    lane position (on its own lane)."""
    cross = leader_on_next_lane(p, p_lead)
    partial = cross & (_re(p_lead) < length)
    return cross, partial, p_lead - length


def getleader_gap(p, p_lead, lane_length, length, min_gap, geometry=None):
    """SUMO's vehicle.getLeader(...)[1] + minGap: the bumper gap the AV controller is fed in SUMO. A leader whose
    back is still on the own lane counts from its back position there; one fully on the next lane from the
    distance to the lane end."""
    cross, partial, back = geometry or leader_geometry(p, p_lead, length)
    g = np.where(cross & ~partial, (lane_length - p) + back, np.where(partial, back + lane_length, back) - p)
    return (g - min_gap) + min_gap


OVERTAKE_MARGIN = 20.0  # [m]: more than a follower can pass its leader by in one step


def overtaken_negative(g, lane_length, length):
    """A follower that has passed its leader by d sees it as on the next lane, at gap lane_length - length - d; no
    legitimate gap comes within OVERTAKE_MARGIN of that (the lane between would be all but empty), so show it as
    the negative gap it is: a collision never hides behind the lane arithmetic."""
    return np.where(_re(g) > lane_length - length - OVERTAKE_MARGIN, g - lane_length, g)


def own_lane_gap(p, p_lead, lane_length, length, min_gap, geometry=None):
    """Gap to the leader seen on the own lane (MSVehicle::adaptToLeaders), as SUMO's IDM receives it
    (gap2pred + minGap); and whether there is one: a leader whose front is on the next lane still occupies
    the own lane while its back is there."""
    cross, partial, back = geometry or leader_geometry(p, p_lead, length)
    back = np.where(partial, back + lane_length, back)
    return ((back - p) - min_gap) + min_gap, ~cross | partial


def next_lane_gap(p, p_next, lane_length, length, min_gap):
    """Gap to the last vehicle of the next lane (planMoveInternal's look-ahead), as SUMO's IDM receives it."""
    return ((((p_next - length) + ((lane_length - p) + lane_length)) - lane_length) - min_gap) + min_gap


def next_lane_rearmost(p, lead, cross=None):
    """Index of the rearmost vehicle on the lane after each vehicle's own lane.

    The frontmost vehicle of a lane is the one whose leader is on the next lane; going ahead from vehicle i
    (i, i-1, ...) the first such vehicle m is the front of i's lane, and m's leader the rear of the next one.
    """
    n = p.shape[-1]
    if cross is None:
        cross = leader_on_next_lane(p, p[..., lead])
    idx = np.where(cross, np.arange(n), -1)
    front = np.maximum.accumulate(idx, axis=-1)
    front = np.where(front < 0, idx.max(axis=-1, keepdims=True), front)  # wraps past vehicle 0
    return (front - 1) % n


def wrap(p, lane_length):
    """SUMO moves a vehicle past the end of its lane onto the next one (MSVehicle::executeMove)."""
    return np.where(_re(p) > lane_length, p - lane_length, p)


def lanes_to_ring(P, lane_length, edges: int):
    """Ring coordinates of recorded lane positions P (steps, n), for plots and comparisons: the lane of the last
    vehicle counts its wraps over time, the others follow by the lane changes between neighbours."""
    P = np.asarray(P, dtype=float)
    tail = P[:, -1]
    wraps = np.concatenate([[0], np.cumsum(tail[1:] < tail[:-1] - 0.5 * lane_length)])
    lead = np.roll(np.arange(P.shape[-1]), 1)
    cross = (P[:, lead] < P).astype(int)  # vehicle m's leader is one lane further
    # lane of vehicle i = lane of the last vehicle + crossings between i+1 .. n-1 and their leaders
    ahead = np.cumsum(cross[:, ::-1], axis=1)[:, ::-1]  # ahead[:, i] = sum of cross[:, i:]
    lane = wraps[:, None] + np.concatenate([ahead[:, 1:], np.zeros((P.shape[0], 1), int)], axis=1)
    return np.mod(lane, edges) * lane_length + P
