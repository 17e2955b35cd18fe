"""Driving a generated ring in SUMO: humans on SUMO's own IDM, the AVs on the very controller function the
internal simulator uses, fed with SUMO's own gap and leader speed.

One coupling, two ways to reach SUMO: libsumo, SUMO inside this process (the default, and the fastest), or the
traci module, a SUMO program (``sumo`` or ``sumo-gui``) over a socket. Both modules have the same API, so the
run below is the same code on either; traci only adds the process around it.
"""

from __future__ import annotations

import contextlib
import io
import logging
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import lanes
from ..errors import SimulationError
from ..progress import Task
from ..ring import RingSystem, place_avs
from ..scenario import Scenario
from . import netgen

# The one SUMO release line this coupling supports: the committed nets and the agreement to the bit are checked on
# it. pyproject.toml pins eclipse-sumo, libsumo, sumolib and traci to SUMO_PIN (tests/test_packaging.py checks the
# two agree), and check_version refuses any other SUMO at run time.
SUPPORTED_SUMO = (1, 28)  # (major, minor): every 1.28.x release
SUMO_PIN = f"~={SUPPORTED_SUMO[0]}.{SUPPORTED_SUMO[1]}.0"  # >= 1.28.0, == 1.28.*
AV_SPEED_MODE = 0  # setSpeed is applied as given: no safe-speed, accel or decel checks by SUMO
AV_COLOR = (220, 30, 30, 255)  # the AVs from the start of the horizon on (sumo-gui, ringsumo watch)
PROGRESS_EVERY = 100  # [steps] between updates of a run's bar
PROGRESS_LINE_EVERY = 5000  # [steps] between its plain lines (CI logs)
_log = logging.getLogger(__name__)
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

    def __reduce__(self) -> tuple:  # (a replication's worker raises it: it crosses the process pool)
        return (type(self), (str(self), self.output))


def sumo_version() -> tuple[int, ...]:
    import importlib.metadata as md

    try:
        text = md.version("libsumo")
    except md.PackageNotFoundError as e:
        raise SimulationError("libsumo is not installed: pip install eclipse-sumo libsumo sumolib") from e
    parts = [int(p) for p in text.split(".")[:3] if p.isdigit()]
    return tuple(parts + [0] * (3 - len(parts)))


def check_version() -> tuple[int, ...]:
    """The installed SUMO's version, if it is of the release line pyproject.toml pins (SUMO_PIN); else a
    one-line SimulationError naming the installed version and the supported range."""
    v = sumo_version()
    if v[:2] != SUPPORTED_SUMO:
        major, minor = SUPPORTED_SUMO
        pins = " ".join(f"'{p}{SUMO_PIN}'" for p in ("eclipse-sumo", "libsumo", "sumolib", "traci"))
        raise SimulationError(
            f"SUMO {'.'.join(map(str, v))} is installed; ringsumo supports SUMO {major}.{minor}.x only "
            f"(>= {major}.{minor}.0, < {major}.{minor + 1}): pip install {pins}"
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
    lane: np.ndarray | None = None  # (steps+1, n) lane index of every vehicle (several lanes only)
    leader: np.ndarray | None = None  # (steps+1, n) index of each vehicle's leader on its lane (several lanes)
    av_idx: np.ndarray | None = None  # the AVs the run controlled
    # SUMO's own fuel and CO2 of every vehicle and state [mg/s] (vehicle.getFuelConsumption, getCO2Emission: the
    # step that ended in the state), read in the controlled horizon of a session with ``energy`` only (validate);
    # NaN elsewhere (ringsumo.metrics.energy)
    fuel_rate: np.ndarray | None = None
    co2_rate: np.ndarray | None = None

    @property
    def ring_coordinates(self) -> bool:
        """x holds ring positions (several lanes), not lane positions."""
        return self.lane is not None


class SumoRing:
    """One SUMO session on a scenario's generated files. Use as a context manager; runs can follow each other.

    ``module``: libsumo (the default: SUMO in this process) or traci (SUMO as a program driven over a socket;
    ``binary`` is that program, default the wheel's sumo, e.g. ``netgen.binary("sumo-gui")``). The run is the
    same code on either, and gives the same trajectories to the bit.
    """

    def __init__(
        self,
        sc: Scenario,
        files_dir: Path,
        reader: str = "getters",
        options=(),
        module=None,
        binary=None,
        energy: bool = False,
    ):
        """``options``: more SUMO command-line options for this session (e.g. an --fcd-output). ``energy``: read
        SUMO's own fuel and CO2 of every vehicle in the controlled horizon (SumoRun.fuel_rate, co2_rate: what
        validate's energy block reports); off, they stay NaN and the session skips two getters a vehicle and
        step (a fifth of a coupled step on sumo-twin, measured: docs/benchmarks.md)."""
        if reader not in ("subscriptions", "getters"):
            raise ValueError(reader)
        self.sc = sc
        self.reader = reader
        self.energy = bool(energy)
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
        self.index = {vid: i for i, vid in enumerate(self.ids)}
        self._started = False
        self._bind_getters()

    def _bind_getters(self):
        # the getters read every vehicle every step: bound once, and the SWIG functions themselves where the
        # module has them (libsumo: a third less per call than the wrappers around them)
        raw = getattr(self.ls, "_libsumo", None)
        self._lane_position = getattr(raw, "vehicle_getLanePosition", None) or self.ls.vehicle.getLanePosition
        self._speed = getattr(raw, "vehicle_getSpeed", None) or self.ls.vehicle.getSpeed
        self._road_id = getattr(raw, "vehicle_getRoadID", None) or self.ls.vehicle.getRoadID
        self._lane_index = getattr(raw, "vehicle_getLaneIndex", None) or self.ls.vehicle.getLaneIndex
        self._fuel = getattr(raw, "vehicle_getFuelConsumption", None) or self.ls.vehicle.getFuelConsumption
        self._co2 = getattr(raw, "vehicle_getCO2Emission", None) or self.ls.vehicle.getCO2Emission

    def __enter__(self):
        cfg = self.dir / f"{netgen.NET_NAME}.sumocfg"
        if not cfg.exists():
            raise SimulationError(f"SUMO files missing: {cfg} (run `ringsumo netgen`)")
        # no emissions device in the coupling's sessions unless ``options`` asks for one: it makes SUMO's ring step
        # much slower (docs/benchmarks.md) and the coupling reads SUMO's fuel and CO2 through the getters, which
        # compute them alike without it (the same doubles, tests/test_energy.py); the .sumocfg keeps it for
        # `sumo -c` runs (--tripinfo-output)
        device = "device.emissions.probability"
        opts = []
        for k, v in netgen.sumo_options(self.sc):
            if k != device:
                opts += [f"--{k}", v]
        if f"--{device}" not in self.options:
            opts += [f"--{device}", "0"]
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
        # fuel and CO2 too where the session reads them (``energy``: every step of the horizon, read_energy), one
        # message for all
        names = [tc.VAR_SPEED, tc.VAR_LANEPOSITION]
        if self.energy:
            names += [tc.VAR_FUELCONSUMPTION, tc.VAR_CO2EMISSION]
        for vid in self.ids:
            self.ls.vehicle.subscribe(vid, names)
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

    def read_energy(self):
        """SUMO's own fuel and CO2 of the step just made [mg/s] (HBEFA4, its emission class), every vehicle."""
        if self.reader == "subscriptions":
            res = self.ls.vehicle.getAllSubscriptionResults()
            tc = self._tc
            rows = [res[vid] for vid in self.ids]
            return [r[tc.VAR_FUELCONSUMPTION] for r in rows], [r[tc.VAR_CO2EMISSION] for r in rows]
        return list(map(self._fuel, self.ids)), list(map(self._co2, self.ids))

    # -- the run ---------------------------------------------------------------------------------------
    def run(
        self,
        system: RingSystem,
        params,
        av_idx,
        warmup_steps: int,
        horizon_steps: int,
        on_step=None,
    ) -> SumoRun:
        """Run warm-up on SUMO's humans from the inserted initial state, then hand the AVs to the controller of
        ``system`` for the horizon. Returns SUMO's own lane positions and speeds (one lane), or ring positions
        and lane indices (several lanes).

        ``av_idx=None``: the AVs are placed by the scenario's rule on SUMO's own state at the end of the warm-up
        (its drivers need not be the internal ones), and ``system`` is rebuilt on them.

        ``on_step(t, x, v)``: called after every step with the step reached and its lane positions and speeds
        (t = 0: the inserted state), e.g. to colour the vehicles in sumo-gui; it must not move them."""
        rec = Recorder(self, warmup_steps + horizon_steps)
        self.insert(rec)
        if on_step is not None:
            on_step(0, rec.X[0], rec.V[0])
        t_start = time.perf_counter()
        with Task(_log, f"sumo {self.sc.name}", rec.steps, "steps") as task:
            self.drive(rec, 0, warmup_steps, on_step=on_step, task=task)
            if av_idx is None:
                av_idx = place_avs(self.sc, rec.V[warmup_steps])
                system = RingSystem.from_scenario(self.sc, system.controller.name, av_idx)
            self.drive(rec, warmup_steps, horizon_steps, system, params, av_idx, on_step, task)
        wall = time.perf_counter() - t_start
        if self.reader == "subscriptions":
            for vid in self.ids:
                self.ls.vehicle.unsubscribe(vid)
        return rec.finish(wall, av_idx)

    def insert(self, rec: "Recorder"):
        """The first step: SUMO inserts every vehicle at its departPos / departSpeed; nobody has moved yet."""
        ls = self.ls
        ls.simulationStep()
        present = set(ls.vehicle.getIDList())
        missing = [v for v in self.ids if v not in present]
        if missing:
            raise SimulationError(f"SUMO did not insert {len(missing)} vehicle(s), first {missing[0]}")
        if self.reader == "subscriptions":
            self._subscribe()
            ls.simulation.step(ls.simulation.getTime())  # refresh subscription results without moving
        rec.record(0)
        rec.collisions += ls.simulation.getCollidingVehiclesNumber()
        for i in self.sc.geo.driven:  # a road's first car drives its profile from the start
            ls.vehicle.setSpeedMode(self.ids[i], AV_SPEED_MODE)

    def skip(self, steps: int):
        """Advance ``steps`` steps without recording or control (a warm-up SUMO runs on its own: one call).
        Only collisions and teleports are counted, by SUMO's own tally over the skipped steps."""
        ls = self.ls
        if self.sc.geo.driven:
            raise SimulationError("a road's leader is driven every step: record its warm-up")
        if steps <= 0:
            return
        before = ls.simulation.getTime()
        ls.simulationStep(before + steps * self.sc.dt)

    def save_state(self, path: Path):
        """SUMO's whole state (vehicles, random number generators) at full precision, to ``path``."""
        self.ls.simulation.saveState(str(path))

    def resume(self, rec: "Recorder", step: int):
        """A session started from a saved state (``options=["--load-state", FILE]``): its vehicles are there
        already; their state becomes ``rec``'s state ``step``. (A fresh session, not simulation.loadState in a
        running one: only a fresh start re-seeds SUMO's random number generators to the saved draw counts, so
        that two runs from one state draw the same numbers.)"""
        present = set(self.ls.vehicle.getIDList())
        missing = [v for v in self.ids if v not in present]
        if missing:
            raise SimulationError(f"the saved state lacks {len(missing)} vehicle(s), first {missing[0]}")
        if self.reader == "subscriptions":
            self._subscribe()
            self.ls.simulation.step(self.ls.simulation.getTime())
        rec.record(step)

    def drive(
        self,
        rec: "Recorder",
        t0: int,
        steps: int,
        system: RingSystem | None = None,
        params=None,
        av_idx=(),
        on_step=None,
        task: Task | None = None,
    ):
        """Steps t0 .. t0 + steps - 1, recorded into ``rec`` (state t0 must be there): the AVs ``av_idx`` under
        the controller of ``system`` (none: humans only), a road's first car on its profile; ``task``: the
        run's progress (ringsumo.progress.Task over every step of the run)."""
        if steps <= 0:  # (a watch that ends within the warm-up: the AVs are not handed over, nor coloured)
            return
        ls, sc = self.ls, self.sc
        n = sc.n_vehicles
        X, V = rec.X, rec.V
        lane_length = sc.length / sc.sumo_lanes
        av_idx = np.asarray(av_idx, dtype=int)
        controlled = system is not None and system.has_controller and av_idx.size > 0
        lead_system = system or RingSystem.from_scenario(sc)
        av_ids = [self.ids[i] for i in av_idx]
        lead_ids = [self.ids[(i - 1) % n] for i in av_idx]
        min_gap = sc.human_table()[:, 2]  # getLeader's gap excludes the follower's own minGap (its vType's)
        if controlled:
            self.hand_over(av_idx)
        gap = np.empty(len(av_ids))
        vl = np.empty(len(av_ids))
        for t in range(t0, t0 + steps):
            self.lead(lead_system, V, t)
            if controlled:
                assert system is not None
                for k, (vid, lid) in enumerate(zip(av_ids, lead_ids, strict=True)):
                    lead = ls.vehicle.getLeader(vid, sc.length)
                    if self.multilane:  # whoever leads on the AV's own lane now
                        if lead and lead[0]:
                            gap[k] = lead[1] + min_gap[av_idx[k]]
                            vl[k] = V[t, self.index[lead[0]]]
                        else:  # alone on its lane: a free road
                            gap[k], vl[k] = sc.length, V[t, av_idx[k]]
                        continue
                    if not lead or lead[0] != lid:
                        raise SimulationError(
                            f"AV {vid} no longer follows {lid} at step {t} (SUMO reports {lead[0] if lead else None}) "
                            f"after {rec.collisions} collision(s): vehicles passed through each other"
                        )
                    gap[k] = lead[1] + min_gap[av_idx[k]]
                    vl[k] = V[t, (av_idx[k] - 1) % n]
                v_av = V[t, av_idx]
                self.command(system, av_ids, v_av, system.controller_accel(gap, v_av, vl, params))
                if not self.multilane:
                    for k, i in enumerate(av_idx):
                        mine = lanes.leader_gap(X[t, i], X[t, i - 1], lane_length, sc.vehicle_length, min_gap[i])
                        rec.leader_diff = max(rec.leader_diff, abs(mine - gap[k]))
            self.advance(rec, t, energy=self.energy and system is not None)
            if on_step is not None:
                on_step(t + 1, X[t + 1], V[t + 1])
            if task is not None and (t + 1) % PROGRESS_EVERY == 0:
                line = f"  [sumo {sc.name}] step {t + 1}/{rec.steps}" if (t + 1) % PROGRESS_LINE_EVERY == 0 else None
                task.update(t + 1, line)

    # -- the pieces of a controlled step: also what the SUMO backend of ringsumo.envs drives -------------------
    def hand_over(self, av_idx):
        """The AVs ``av_idx`` from now on: their speeds set from outside as given, in the AVs' colour."""
        keep_lane = self.multilane and not self.sc.sumo.av_lane_change
        for i in av_idx:
            vid = self.ids[int(i)]
            self.ls.vehicle.setSpeedMode(vid, AV_SPEED_MODE)
            self.ls.vehicle.setMaxSpeed(vid, self.sc.lane_speed)
            self.ls.vehicle.setColor(vid, AV_COLOR)
            if keep_lane:
                self.ls.vehicle.setLaneChangeMode(vid, 0)  # no lane change of its own, nor to cooperate

    def lead(self, system: RingSystem, V, t: int):
        """The driven vehicles (a road's first car) on their profile for step t (from their recorded speeds V[t]):
        SUMO is handed the speed the flavour gives; nothing on a ring."""
        for i in self.sc.geo.driven:
            a0 = np.array([system.lead_accel(V[t, i], t)])
            self.ls.vehicle.setSpeed(self.ids[i], float(system.command_speed(V[t, i : i + 1], a0)[0]))

    def command(self, system: RingSystem, av_ids, v_av, a):
        """The AVs ``av_ids`` (at speeds v_av [m/s]) on the accelerations a [m/s^2] for the next step: the speed
        the flavour's step gives, handed to setSpeed."""
        for vid, vc in zip(av_ids, system.command_speed(v_av, a), strict=True):
            self.ls.vehicle.setSpeed(vid, float(vc))

    def advance(self, rec: "Recorder", t: int, energy: bool = False):
        """SUMO's step from state t; collisions and teleports counted, state t + 1 recorded (with ``energy``,
        SUMO's fuel and CO2 of the step too, through libsumo's getters: cheap beside the step)."""
        ls = self.ls
        ls.simulationStep()
        rec.collisions += ls.simulation.getCollidingVehiclesNumber()
        rec.teleports += ls.simulation.getStartingTeleportNumber()
        rec.record(t + 1)
        if energy:
            rec.fuel[t + 1], rec.co2[t + 1] = self.read_energy()

    @property
    def multilane(self) -> bool:
        return self.sc.sumo.lanes > 1

    def read_state(self):
        """(positions, speeds, lane indices or None) now: lane positions on one lane; on several lanes ring
        positions in [0, L) (the edge's start plus the lane position, both exact after a saved state is
        loaded, which SUMO's odometer is not) and each vehicle's lane index."""
        if not self.multilane:
            x, v = self.read()
            return x, v, None
        try:
            p = np.array(list(map(self._lane_position, self.ids)))
            edge = np.array([int(r[1:]) for r in map(self._road_id, self.ids)])  # edges e0, e1, ...
            v = np.array(list(map(self._speed, self.ids)))
            lane = np.array(list(map(self._lane_index, self.ids)), dtype=np.int64)
        except self.module.TraCIException as e:
            raise SimulationError(f"a vehicle was lost from the SUMO network: {e}") from None
        return edge * (self.sc.length / self.sc.sumo_edges) + p, v, lane


class Recorder:
    """The states of one SUMO run as they come (positions, speeds, lanes), and its tallies."""

    def __init__(self, ring: SumoRing, steps: int):
        self.ring, self.steps = ring, steps
        n = ring.sc.n_vehicles
        self.X = np.full((steps + 1, n), np.nan)
        self.V = np.full_like(self.X, np.nan)
        self.fuel = np.full_like(self.X, np.nan)  # [mg/s] SUMO's, in the horizon (SumoRun.fuel_rate)
        self.co2 = np.full_like(self.X, np.nan)
        self.lane = np.zeros((steps + 1, n), dtype=np.int64) if ring.multilane else None
        self.collisions = 0
        self.teleports = 0
        self.leader_diff = 0.0

    def record(self, t: int):
        x, v, lane = self.ring.read_state()
        self.X[t], self.V[t] = x, v
        if self.lane is not None:
            self.lane[t] = lane

    def finish(self, wall: float, av_idx, first: int = 0) -> SumoRun:
        """The run from state ``first`` on (the states before it were not recorded)."""
        sc = self.ring.sc
        X, V = self.X[first:], self.V[first:]
        lane = None if self.lane is None else self.lane[first:]
        if lane is None:
            on_lanes = RingSystem.from_scenario(sc, geometry=RingSystem.geometry_of(sc, lanes=True))
            gaps, leader = on_lanes.gaps(X), None
        else:
            gaps, leader = multilane_gaps(X, lane, sc.length, sc.vehicle_length)
        steps = max(X.shape[0] - 1, 1)
        return SumoRun(
            X,
            V,
            gaps,
            int(self.collisions),
            int(self.teleports),
            wall,
            1e6 * wall / steps,
            self.leader_diff,
            lane=lane,
            leader=leader,
            av_idx=np.asarray(av_idx, dtype=int),
            fuel_rate=self.fuel[first:],
            co2_rate=self.co2[first:],
        )


def multilane_gaps(X, lane, L: float, length: float):
    """Bumper gaps on a ring of several lanes: each vehicle to the next one ahead on its own lane, from ring
    positions X (steps+1, n) and lane indices; and that leader's index (-1: alone on its lane, gap L - length)."""
    T, n = X.shape
    G = np.empty_like(X)
    leader = np.full((T, n), -1, dtype=np.int64)
    pos = np.mod(X, L)
    for t in range(T):
        order = np.lexsort((pos[t], lane[t]))  # by lane, then position along the ring
        ln, p = lane[t, order], pos[t, order]
        nxt = np.roll(np.arange(n), -1)
        same = ln[nxt] == ln
        # the vehicle ahead of a lane's frontmost one is that lane's rearmost (around the ring)
        first_of = {int(v): int(np.flatnonzero(ln == v)[0]) for v in np.unique(ln)}
        ahead = np.where(same, nxt, [first_of[int(v)] for v in ln])
        d = np.mod(p[ahead] - p, L)
        alone = ahead == np.arange(n)
        G[t, order] = np.where(alone, L, d) - length
        leader[t, order] = np.where(alone, -1, order[ahead])
    return G, leader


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
