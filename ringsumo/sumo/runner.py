"""Driving a generated ring in SUMO: humans on SUMO's own IDM, the AVs on the very controller function the
internal simulator uses, fed with SUMO's own gap and leader speed.

One coupling, two ways to reach SUMO: libsumo, SUMO inside this process (the default, and the fastest), or the
traci module, a SUMO program (``sumo`` or ``sumo-gui``) over a socket. Both modules have the same API, so the
run below is the same code on either; traci only adds the process around it.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import tempfile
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
AV_COLOR = (220, 30, 30, 255)  # the AVs from the start of the horizon on (sumo-gui, ringsumo watch)
CONNECT_TIMEOUT_S = 60.0  # a traci SUMO process must listen within this (sumo-gui takes about a second)


def _libsumo():
    try:
        import libsumo
    except ImportError as e:
        raise SimulationError("libsumo is not installed: pip install eclipse-sumo libsumo sumolib") from e
    return libsumo


def telling_line(output: str) -> str:
    """The line of a SUMO program's output that says what went wrong: its last error, else its last line
    (sumo-gui prints font configuration warnings of the host around the real message)."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    return (errors or lines or [""])[-1]


def exit_status(code: int | None) -> str:
    import signal

    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit status {code}"


class SumoStartError(SimulationError):
    """A SUMO program (traci) ended before it accepted the connection; ``output`` is what it printed."""

    def __init__(self, message: str, output: str):
        super().__init__(message)
        self.output = output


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
    """One SUMO session on a scenario's generated files. Use as a context manager; runs can follow each other.

    ``module``: libsumo (the default: SUMO in this process) or traci (SUMO as a program driven over a socket;
    ``binary`` is that program, default the wheel's sumo, e.g. ``netgen.binary("sumo-gui")``). The run is the
    same code on either, and gives the same trajectories to the bit.
    """

    def __init__(self, sc: Scenario, files_dir: Path, reader: str = "getters", options=(), module=None, binary=None):
        """``options``: more SUMO command-line options for this session (e.g. an --fcd-output)."""
        if reader not in ("subscriptions", "getters"):
            raise ValueError(reader)
        self.sc = sc
        self.reader = reader
        self.dir = Path(files_dir)
        self.options = [str(o) for o in options]
        check_version()
        self.module = _libsumo() if module is None else module
        self.remote = not self.module.isLibsumo()  # traci: SUMO runs as its own process
        if binary is not None and not self.remote:
            raise ValueError("binary applies to the traci module only (libsumo is SUMO itself)")
        self.binary = binary
        self.ls = self.module  # what the run calls: the libsumo module, or the traci connection once started
        self.process: subprocess.Popen | None = None
        self.ids = [netgen.vehicle_id(i) for i in range(sc.n_vehicles)]
        self._started = False
        self._bind_getters()

    def _bind_getters(self):
        # the getters read every vehicle every step: bound once, and the SWIG functions themselves where the
        # module has them (libsumo: a third less per call than the wrappers around them)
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
        args = ["-c", str(cfg), "--no-warnings", "true", "--duration-log.disable", "true", *opts, *self.options]
        if self.remote:
            self._start_remote([self.binary or netgen.binary("sumo"), *args])
        else:
            self.ls.start(["sumo", *args])
        self._started = True
        return self

    def _start_remote(self, cmd):
        """Start the SUMO program and connect traci to it. traci.start would restart a program that exits at
        once (sumo-gui without a display) sixty times over; here its first exit is the answer."""
        from sumolib.miscutils import getFreeSocketPort

        port = getFreeSocketPort()
        self._log = tempfile.TemporaryFile("w+")  # the program's output: shown when it fails, gone after
        self.process = subprocess.Popen(
            [*cmd, "--remote-port", str(port)], stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
        wait = 0.05
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # traci prints every retry
                conn = self.module.connect(
                    port,
                    numRetries=int(CONNECT_TIMEOUT_S / wait),
                    proc=self.process,
                    waitBetweenRetries=wait,
                )
        except (self.module.TraCIException, self.module.FatalTraCIError):
            self._stop_process()
            out = self.output()
            self._log.close()
            last = telling_line(out) or exit_status(self.process.returncode)
            raise SumoStartError(f"{Path(cmd[0]).name} did not start: {last}", out) from None
        except BaseException:
            self._stop_process()
            self._log.close()
            raise
        self.ls = conn
        self._bind_getters()

    def output(self) -> str:
        """What the SUMO program (traci) printed, so far or (after the session) in all."""
        log = getattr(self, "_log", None)
        if log is None or log.closed:
            return getattr(self, "_final_output", "")
        log.flush()
        log.seek(0)
        return log.read()

    def _stop_process(self, wait_for_exit: bool = False, grace_s: float = 0.0):
        """End the SUMO program: wait for it to exit by itself (after a close), or terminate it (after
        ``grace_s`` seconds to exit by itself)."""
        proc = self.process
        if proc is None:
            return
        try:
            if not wait_for_exit and grace_s > 0:
                try:
                    proc.wait(timeout=grace_s)
                except subprocess.TimeoutExpired:
                    pass
            if not wait_for_exit and proc.poll() is None:
                proc.terminate()
            proc.wait()
        finally:  # interrupted while waiting: the program must not outlive us
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    def __exit__(self, *exc):
        if self._started:
            self._started = False
            if not self.remote:
                self.ls.close()
                return False
            if exc[0] is None:
                # a clean close: the program exits by itself (sumo-gui once its window is closed, or at once
                # with --quit-on-end)
                try:
                    self.ls.close(wait=False)
                except (self.module.FatalTraCIError, OSError):
                    pass  # it has gone already (its window was closed): nothing to close
                self._stop_process(wait_for_exit=True)
            else:
                # an error, or an interrupt that may have struck in the middle of a message: the protocol cannot
                # be trusted, so the program is stopped first (after a lost connection, once it had a moment to
                # finish on its own: its exit status tells a closed window from a crash), then the socket goes
                lost = issubclass(exc[0], self.module.FatalTraCIError)
                self._stop_process(grace_s=5.0 if lost else 0.0)
                try:
                    self.ls.close(wait=False)
                except Exception:  # a dead peer fails in any of several ways (socket, protocol): gone either way
                    pass
            self._final_output = self.output()
            self._log.close()
        return False

    # -- reading state ---------------------------------------------------------------------------------
    def _subscribe(self):
        tc = self.module.constants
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
        except self.module.TraCIException as e:
            raise SimulationError(f"a vehicle was lost from the SUMO network: {e}") from None

    # -- the run ---------------------------------------------------------------------------------------
    def run(
        self,
        system: RingSystem,
        params,
        av_idx,
        warmup_steps: int,
        horizon_steps: int,
        progress=None,
        on_step=None,
    ) -> SumoRun:
        """Run warm-up on SUMO's IDM from the inserted initial state, then hand the AVs to the controller of
        ``system`` for the horizon. Returns SUMO's own lane positions and speeds.

        ``on_step(t, x, v)``: called after every step with the step reached and its lane positions and speeds
        (t = 0: the inserted state), e.g. to colour the vehicles in sumo-gui; it must not move them."""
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
        if on_step is not None:
            on_step(0, X[0], V[0])
        # SUMO's positions are lane positions, whatever the flavour compared with: gaps as SUMO computes them
        on_lanes = RingSystem.from_scenario(sc, geometry=RingSystem.geometry_of(sc, lanes=True))
        lane_length = sc.length / sc.sumo_lanes
        collisions = ls.simulation.getCollidingVehiclesNumber()
        # a road's first car drives its profile: its acceleration stepped by the flavour like an AV's command and
        # handed to setSpeed, in the internal simulator's arithmetic
        if sc.is_road:
            ls.vehicle.setSpeedMode(self.ids[0], AV_SPEED_MODE)
        teleports = 0
        av_idx = np.asarray(av_idx, dtype=int)
        av_ids = [self.ids[i] for i in av_idx]
        lead_ids = [self.ids[(i - 1) % n] for i in av_idx]
        controlled = system.has_controller
        min_gap = sc.human_table()[:, 2]  # getLeader's gap excludes the follower's own minGap (its vType's)
        leader_diff = 0.0
        t_start = time.perf_counter()
        for t in range(steps):
            if sc.is_road:
                a0 = np.array([system.lead_accel(V[t, 0], t)])
                ls.vehicle.setSpeed(self.ids[0], float(system.command_speed(V[t, :1], a0)[0]))
            if controlled and t >= warmup_steps:
                if t == warmup_steps:
                    for vid in av_ids:
                        ls.vehicle.setSpeedMode(vid, AV_SPEED_MODE)
                        ls.vehicle.setMaxSpeed(vid, sc.lane_speed)
                        ls.vehicle.setColor(vid, AV_COLOR)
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
            if on_step is not None:
                on_step(t + 1, X[t + 1], V[t + 1])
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
