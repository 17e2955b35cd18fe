"""Driving a generated ring through libsumo, in this process: humans on SUMO's own IDM, the AVs on the very
controller function the internal simulator uses, fed with SUMO's own gap and leader speed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import lanes
from ..errors import SimulationError
from ..ring import RingSystem
from ..scenario import Scenario
from . import netgen

SUPPORTED_SUMO = ((1, 20), (2, 0))  # [min, max) of SUMO versions this coupling was written against
AV_SPEED_MODE = 0  # setSpeed is applied as given: no safe-speed, accel or decel checks by SUMO


def _libsumo():
    try:
        import libsumo
    except ImportError as e:
        raise SimulationError("libsumo is not installed: pip install eclipse-sumo libsumo sumolib") from e
    return libsumo


def sumo_version() -> tuple[int, ...]:
    import importlib.metadata as md

    try:
        text = md.version("libsumo")
    except md.PackageNotFoundError as e:
        raise SimulationError("libsumo is not installed: pip install eclipse-sumo libsumo sumolib") from e
    parts = [int(p) for p in text.split(".")[:3] if p.isdigit()]
    return tuple(parts + [0] * (3 - len(parts)))


def check_version():
    v = sumo_version()
    lo, hi = SUPPORTED_SUMO
    if not (lo <= v[:2] < hi):
        raise SimulationError(
            f"SUMO {'.'.join(map(str, v))} is not supported (need >= {lo[0]}.{lo[1]}, < {hi[0]}.{hi[1]})"
        )
    return v


@dataclass
class SumoRun:
    """Recorded SUMO trajectories: lane positions as SUMO keeps them (ringsumo.lanes)."""

    x: np.ndarray  # (steps+1, n) lane positions [m]
    v: np.ndarray  # (steps+1, n) [m/s]
    gaps: np.ndarray  # (steps+1, n) bumper-to-bumper from SUMO's positions [m]
    collisions: int
    teleports: int
    wall_s: float = 0.0
    step_us: float = 0.0
    leader_gap_max_diff_m: float = 0.0  # |getLeader gap + minGap - ringsumo.lanes.leader_gap| over AV steps


class SumoRing:
    """One libsumo session on a scenario's generated files. Use as a context manager; runs can follow each other."""

    def __init__(self, sc: Scenario, files_dir: Path, reader: str = "getters", options=()):
        """``options``: more SUMO command-line options for this session (e.g. an --fcd-output)."""
        if reader not in ("subscriptions", "getters"):
            raise ValueError(reader)
        self.sc = sc
        self.reader = reader
        self.dir = Path(files_dir)
        self.options = [str(o) for o in options]
        check_version()
        self.ls = _libsumo()
        self.ids = [netgen.vehicle_id(i) for i in range(sc.n_vehicles)]
        self._started = False
        # the getters read every vehicle every step: bound once, and the SWIG functions themselves where the
        # module has them (a third less per call than the wrappers around them)
        raw = getattr(self.ls, "_libsumo", None)
        self._lane_position = getattr(raw, "vehicle_getLanePosition", None) or self.ls.vehicle.getLanePosition
        self._speed = getattr(raw, "vehicle_getSpeed", None) or self.ls.vehicle.getSpeed

    def __enter__(self):
        cfg = self.dir / f"{netgen.NET_NAME}.sumocfg"
        if not cfg.exists():
            raise SimulationError(f"SUMO files missing: {cfg} (run `ringsumo netgen`)")
        opts = []
        for k, v in netgen.sumo_options(self.sc):
            opts += [f"--{k}", v]
        self.ls.start(
            ["sumo", "-c", str(cfg), "--no-warnings", "true", "--duration-log.disable", "true", *opts, *self.options]
        )
        self._started = True
        return self

    def __exit__(self, *exc):
        if self._started:
            self.ls.close()
            self._started = False
        return False

    # -- reading state ---------------------------------------------------------------------------------
    def _subscribe(self):
        tc = self.ls.constants
        for vid in self.ids:
            self.ls.vehicle.subscribe(vid, [tc.VAR_SPEED, tc.VAR_LANEPOSITION])
        self._tc = tc

    def read(self):
        """(lane position [m], speed [m/s]) of every vehicle, in vehicle-index order."""
        if self.reader == "subscriptions":
            res = self.ls.vehicle.getAllSubscriptionResults()
            tc = self._tc
            try:
                rows = [res[vid] for vid in self.ids]
            except KeyError as e:
                raise SimulationError(f"vehicle {e.args[0]} was lost from the SUMO network") from None
            return (
                np.fromiter((r[tc.VAR_LANEPOSITION] for r in rows), float, len(rows)),
                np.fromiter((r[tc.VAR_SPEED] for r in rows), float, len(rows)),
            )
        try:
            return np.array(list(map(self._lane_position, self.ids))), np.array(list(map(self._speed, self.ids)))
        except self.ls.TraCIException as e:
            raise SimulationError(f"a vehicle was lost from the SUMO network: {e}") from None

    # -- the run ---------------------------------------------------------------------------------------
    def run(self, system: RingSystem, params, av_idx, warmup_steps: int, horizon_steps: int, progress=None) -> SumoRun:
        """Run warm-up on SUMO's IDM from the inserted initial state, then hand the AVs to the controller of
        ``system`` for the horizon. Returns SUMO's own lane positions and speeds."""
        ls, sc = self.ls, self.sc
        n = sc.n_vehicles
        steps = warmup_steps + horizon_steps
        X = np.empty((steps + 1, n))
        V = np.empty_like(X)
        ls.simulationStep()  # inserts every vehicle at its departPos / departSpeed; nobody has moved yet
        present = set(ls.vehicle.getIDList())
        missing = [v for v in self.ids if v not in present]
        if missing:
            raise SimulationError(f"SUMO did not insert {len(missing)} vehicle(s), first {missing[0]}")
        if self.reader == "subscriptions":
            self._subscribe()
            ls.simulation.step(ls.simulation.getTime())  # refresh subscription results without moving
        X[0], V[0] = self.read()
        # SUMO's positions are lane positions, whatever the flavour compared with: gaps as SUMO computes them
        on_lanes = RingSystem.from_scenario(sc, geometry=RingSystem.geometry_of(sc, lanes=True))
        lane_length = sc.length / sc.sumo_edges
        collisions = ls.simulation.getCollidingVehiclesNumber()
        teleports = 0
        av_idx = np.asarray(av_idx, dtype=int)
        av_ids = [self.ids[i] for i in av_idx]
        lead_ids = [self.ids[(i - 1) % n] for i in av_idx]
        controlled = system.has_controller
        min_gap = sc.human_table()[:, 2]  # getLeader's gap excludes the follower's own minGap (its vType's)
        leader_diff = 0.0
        t_start = time.perf_counter()
        for t in range(steps):
            if controlled and t >= warmup_steps:
                if t == warmup_steps:
                    for vid in av_ids:
                        ls.vehicle.setSpeedMode(vid, AV_SPEED_MODE)
                        ls.vehicle.setMaxSpeed(vid, sc.lane_speed)
                        ls.vehicle.setColor(vid, (220, 30, 30, 255))
                gap = np.empty(len(av_ids))
                vl = np.empty(len(av_ids))
                for k, (vid, lid) in enumerate(zip(av_ids, lead_ids, strict=True)):
                    lead = ls.vehicle.getLeader(vid, sc.length)
                    if not lead or lead[0] != lid:
                        raise SimulationError(
                            f"AV {vid} no longer follows {lid} at step {t} (SUMO reports {lead[0] if lead else None}) "
                            f"after {collisions} collision(s): vehicles passed through each other"
                        )
                    gap[k] = lead[1] + min_gap[av_idx[k]]
                    vl[k] = V[t, (av_idx[k] - 1) % n]
                v_av = V[t, av_idx]
                a = system.controller_accel(gap, v_av, vl, params)
                v_cmd = system.command_speed(v_av, a)
                for vid, vc in zip(av_ids, v_cmd, strict=True):
                    ls.vehicle.setSpeed(vid, float(vc))
                for k, i in enumerate(av_idx):
                    mine = lanes.leader_gap(X[t, i], X[t, i - 1], lane_length, sc.vehicle_length, min_gap[i])
                    leader_diff = max(leader_diff, abs(mine - gap[k]))
            ls.simulationStep()
            collisions += ls.simulation.getCollidingVehiclesNumber()
            teleports += ls.simulation.getStartingTeleportNumber()
            X[t + 1], V[t + 1] = self.read()
            if progress and (t + 1) % 5000 == 0:
                progress(f"  [sumo {sc.name}] step {t + 1}/{steps}")
        wall = time.perf_counter() - t_start
        if self.reader == "subscriptions":
            for vid in self.ids:
                ls.vehicle.unsubscribe(vid)
        gaps = on_lanes.gaps(X)
        return SumoRun(X, V, gaps, int(collisions), int(teleports), wall, 1e6 * wall / max(steps, 1), leader_diff)


def lap_length(sc: Scenario, files_dir: Path, max_steps: int = 2000) -> float:
    """Odometer distance of one lap: drive vehicle 0 until its lane position is back where it started."""
    ls = _libsumo()
    opts = []
    for k, v in netgen.sumo_options(sc):
        opts += [f"--{k}", v]
    ls.start(["sumo", "-c", str(Path(files_dir) / f"{netgen.NET_NAME}.sumocfg"), "--no-warnings", "true", *opts])
    try:
        ls.simulationStep()
        vid = netgen.vehicle_id(0)
        edge0, pos0 = ls.vehicle.getRoadID(vid), ls.vehicle.getLanePosition(vid)
        d0 = ls.vehicle.getDistance(vid)
        seen_other = False
        for _ in range(max_steps):
            ls.simulationStep()
            edge, pos = ls.vehicle.getRoadID(vid), ls.vehicle.getLanePosition(vid)
            seen_other = seen_other or edge != edge0
            if seen_other and edge == edge0 and pos >= pos0:
                # lap distance = odometer minus what it drove past the start point
                return ls.vehicle.getDistance(vid) - d0 - (pos - pos0)
        raise SimulationError("vehicle 0 did not complete a lap")
    finally:
        ls.close()
