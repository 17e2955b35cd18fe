"""Traffic metrics of a recorded run (speeds V and gaps G of shape (steps+1, n))."""

from __future__ import annotations

import math
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Energy:
    """Fuel and CO2 of a recorded horizon, per vehicle: the steps 1 .. T - 1 of its states 0 .. T - 1, each
    step's emission E(v, a) dt at the speed it ended in and its acceleration (ringsumo.models.energy: SUMO's
    HBEFA4 model, and what SUMO's emission device adds up). Built by :func:`energy` (the internal model on
    recorded speeds) or :func:`sumo_energy` (SUMO's own per-step values): the one place both are summed."""

    emission_class: str
    fuel_g: np.ndarray  # (n,) [g] each vehicle's fuel over the horizon
    co2_g: np.ndarray  # (n,) [g] each vehicle's CO2
    distance_m: np.ndarray  # (n,) [m] each vehicle's distance over the same steps, sum of v dt
    av_idx: tuple[int, ...]
    density_g_per_l: float  # SUMO's density of the class's fuel, for litres

    def _groups(self) -> dict:
        n = self.fuel_g.shape[0]
        av = np.zeros(n, bool)
        av[list(self.av_idx)] = True
        return {"all": np.ones(n, bool), "humans": ~av, "avs": av}

    def _distance(self, group: str) -> float | None:
        """The group's distance [m], or None where the group is empty or did not move (a per-distance figure
        is undefined there, reported as null / n/a, not as an infinity or a warning)."""
        m = self._groups()[group]
        d = float(self.distance_m[m].sum()) if m.any() else 0.0
        return d if d > 0.0 else None

    def fuel_l_per_100km(self, group: str = "all") -> float | None:
        d = self._distance(group)
        m = self._groups()[group]
        return None if d is None else float(self.fuel_g[m].sum() / self.density_g_per_l / (d / 1e5))

    def co2_g_per_km(self, group: str = "all") -> float | None:
        d = self._distance(group)
        m = self._groups()[group]
        return None if d is None else float(self.co2_g[m].sum() / (d / 1e3))

    def to_dict(self, baseline: "Energy | None" = None) -> dict:
        """results.json's ``energy`` (docs/results.md); ``baseline``: the same horizon without control, for the
        saving (the relative drop of fuel per 100 km and CO2 per km over all vehicles)."""
        groups = ("all", "humans", "avs")
        saving = None
        if baseline is not None:
            f0, c0 = baseline.fuel_l_per_100km(), baseline.co2_g_per_km()
            f1, c1 = self.fuel_l_per_100km(), self.co2_g_per_km()
            if f0 and c0 and f1 is not None and c1 is not None:  # none where a ring did not move over the horizon
                saving = {"fuel_percent": 100.0 * (1.0 - f1 / f0), "co2_percent": 100.0 * (1.0 - c1 / c0)}
        return {
            "emission_class": self.emission_class,
            "fuel_l_per_100km": {g: self.fuel_l_per_100km(g) for g in groups},
            "co2_g_per_km": {g: self.co2_g_per_km(g) for g in groups},
            "fuel_g": float(self.fuel_g.sum()),
            "co2_g": float(self.co2_g.sum()),
            "distance_km": float(self.distance_m.sum() / 1e3),
            "fuel_g_per_vehicle": [float(f) for f in self.fuel_g],
            "saving_vs_no_control": saving,
        }


def _step_sums(R, dt: float) -> np.ndarray:
    """(n,) sum over t = 1 .. T - 1 of R[t] dt, in time order (the order trajectory_totals adds in)."""
    s = np.zeros(R.shape[1])
    for t in range(1, R.shape[0]):
        s += R[t] * dt
    return s


def energy(V, dt: float, emission_class: str, av_idx=()) -> Energy:
    """The internal model's fuel and CO2 of recorded speeds V (T, n) [m/s] at step dt [s]."""
    from .models import energy as model

    cls = model.get_class(emission_class)
    V = np.ascontiguousarray(V, dtype=float)
    out = np.empty((V.shape[1], cls.table.shape[0]))
    model.trajectory_totals(V, float(dt), cls.table, out)
    return Energy(
        emission_class,
        out[:, model.FUEL] / 1e3,
        out[:, model.CO2] / 1e3,
        _step_sums(V, dt),
        tuple(int(i) for i in av_idx),
        cls.density,
    )


def sumo_energy(fuel_rate, co2_rate, V, dt: float, emission_class: str, av_idx=()) -> Energy:
    """SUMO's own fuel and CO2 from its per-step values [mg/s] (T, n) (ringsumo.sumo.runner.SumoRun; row 0,
    the state before the first step, is not read), with its recorded speeds V for the distance."""
    from .models import energy as model

    return Energy(
        emission_class,
        _step_sums(np.asarray(fuel_rate), dt) / 1e3,
        _step_sums(np.asarray(co2_rate), dt) / 1e3,
        _step_sums(np.asarray(V, dtype=float), dt),
        tuple(int(i) for i in av_idx),
        model.get_class(emission_class).density,
    )


def run_energy(r, baseline=None) -> dict:
    """results.json's ``energy`` of a horizon run (ringsumo.ring.Run), with the saving over ``baseline`` (the
    same scenario's run without control; None: no saving given)."""
    sc = r.scenario
    e = energy(r.v, sc.dt, sc.emission_class, r.av_idx if r.system.has_controller else ())
    b = None if baseline is None else energy(baseline.v, sc.dt, sc.emission_class)
    return e.to_dict(b)
