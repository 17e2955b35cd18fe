"""Traffic metrics of a recorded run (speeds V and gaps G of shape (steps+1, n))."""

from __future__ import annotations

import math

import numpy as np


def collisions(G, max_listed: int = 10) -> dict:
    """Every (step, vehicle) with gap <= 0, counted; the first few listed. A collision is never silent."""
    t, i = np.nonzero(G <= 0.0)
    order = np.lexsort((i, t))
    t, i = t[order], i[order]
    return {
        "count": int(t.size),
        "first": [
            {"step": int(a), "vehicle": int(b), "gap_m": float(G[a, b])}
            for a, b in zip(t[:max_listed], i[:max_listed], strict=True)
        ],
    }


def summarize(V, G, ring_length: float, n_vehicles: int) -> dict:
    """Mean speed over all vehicles and all recorded states (the paper's average), flow, spread, gaps."""
    mean = float(V.mean())
    per_vehicle = V.mean(axis=0)
    return {
        "mean_speed": mean,
        "flow_veh_per_h": n_vehicles / ring_length * mean * 3600.0,
        "speed_std": float(V.std()),
        "per_vehicle_speed_std_mean": float(V.std(axis=0).mean()),
        "per_vehicle_mean_speed_min": float(per_vehicle.min()),
        "per_vehicle_mean_speed_max": float(per_vehicle.max()),
        "min_speed": float(V.min()),
        "max_speed": float(V.max()),
        "min_gap": float(G.min()),
        "final_speed_std": float(V[-1].std()),
        "collisions": collisions(G),
    }


def platoon(V, G) -> dict:
    """How a platoon on a road carries its leader's disturbance (vehicle 0 leads, vehicle n-1 is last).

    ``amplification``: the speed standard deviation of the last vehicle over the leader's; below 1 the wave
    is damped along the platoon. ``min_ttc_s``: the least time-to-collision gap / closing speed over every
    follower and state where it closes in (None: nobody ever closes in)."""
    V, G = np.asarray(V, dtype=float), np.asarray(G, dtype=float)
    std = V.std(axis=0)
    closing = V[:, 1:] - V[:, :-1]  # follower minus its leader: > 0 closing in
    gaps = G[:, 1:]
    ttc = np.divide(gaps, closing, out=np.full_like(gaps, np.inf), where=closing > 0)
    min_ttc = float(ttc.min()) if ttc.size else math.inf
    return {
        "speed_std_per_vehicle": [float(s) for s in std],
        "leader_speed_std": float(std[0]),
        "last_speed_std": float(std[-1]),
        "amplification": float(std[-1] / std[0]) if std[0] > 0 else None,
        "min_gap": float(gaps.min()),
        "min_ttc_s": min_ttc if math.isfinite(min_ttc) else None,
    }


HARD_BRAKE_MPS2 = 4.5  # [m/s^2]: SUMO's default passenger-car decel, the braking it calls comfortable at most


def safety(V, G, leader, dt: float, skip_leader: bool = False) -> dict:
    """Surrogate safety measures of a recorded run: the least time-to-collision and the hard brakings.

    ``leader``: each vehicle's leader index, (n,) for all states or (steps+1, n) per state (several lanes;
    -1: no leader). ``min_ttc_s``: the least gap / closing speed over every follower and state where it closes
    in (None: nobody ever does). ``hard_brakings``: events (runs of consecutive steps) in which a vehicle
    decelerates harder than HARD_BRAKE_MPS2. ``skip_leader``: vehicle 0 drives a profile (a road's leader)."""
    V, G = np.asarray(V, dtype=float), np.asarray(G, dtype=float)
    leader = np.asarray(leader)
    L = np.broadcast_to(leader, V.shape)
    has = L >= 0
    vl = np.take_along_axis(V, np.where(has, L, 0), axis=1)
    closing = np.where(has, V - vl, 0.0)
    if skip_leader:
        closing[:, 0] = 0.0
    # an overlap (gap <= 0) is a collision, counted as one; the time to collide is taken before it
    ttc = np.divide(G, closing, out=np.full_like(G, np.inf), where=(closing > 0) & (G > 0))
    min_ttc = float(ttc.min()) if ttc.size else math.inf
    decel = -np.diff(V, axis=0) / dt
    hard = decel > HARD_BRAKE_MPS2
    starts = hard & ~np.vstack([np.zeros((1, V.shape[1]), bool), hard[:-1]])
    return {"min_ttc_s": min_ttc if math.isfinite(min_ttc) else None, "hard_brakings": int(starts.sum())}
