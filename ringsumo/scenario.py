"""Ring-road and open-road scenarios: frozen, validated configuration, built-ins and TOML loading.

A scenario fixes everything about a run except the AV controller and its parameters: the ring (or the road
and its leader's speed profile), the human drivers (IDM), the integrator ("dynamics flavour"), the initial
perturbation, the warm-up and horizon lengths and where the AVs sit.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import cut_ins as cut_ins_mod
from .cut_ins import CUT_IN_DV, CUT_IN_DV_SD, CUT_IN_GAP, CUT_IN_GAP_SD
from .dynamics import FLAVOURS as _FLAVOUR_MODULES
from .errors import ConfigError
from .fields import Field, Rule, When, check_rules, check_table
from .geometry import GEOMETRIES, LEADER_PROFILES, Geometry
from .io import read_toml
from .models.energy import CLASSES as EMISSION_CLASSES
from .sumo_settings import SPEED_FACTOR_CUTOFF, SUMO_FIELDS, SumoSettings, settings_from_dict, to_toml_lines

FLAVOURS = tuple(_FLAVOUR_MODULES)  # the flavours' names, from their one registry (ringsumo.dynamics)
# [-] the most warm-up or horizon steps: 29 days at 0.25 s. Recorded runs hold every state (41 vehicles: 6.6 GB
# at this many), and a road's leader profile is an array over the run, built when the scenario is checked.
MAX_STEPS = 10_000_000
AV_PLACEMENTS = ("tail-of-jam", "even", "random", "indices")
AV_POLICIES = ("shared", "per-av")
HUMAN_FIELDS = ("v0", "T", "s0", "a", "b", "delta")  # the IDM parameters, in the order of a per-vehicle table


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model (Treiber, Hennecke, Helbing 2000); the paper's c1..c5 plus delta."""

    v0: float = 33.33  # desired (free-road) speed [m/s]                 (paper c1)
    T: float = 1.2  # desired time headway [s]                          (paper c2)
    s0: float = 2.0  # jam distance / SUMO minGap [m]                   (paper c3)
    a: float = 1.1  # maximum acceleration [m/s^2]                      (paper c4)
    b: float = 1.5  # comfortable deceleration [m/s^2]                  (paper c5)
    delta: float = 4.0  # free-road acceleration exponent [-]

    def equilibrium_gap(self, v: float) -> float:
        """Bumper-to-bumper gap s_eq at which a follower at speed v behind a leader at v has zero acceleration;
        inf where (v / v0)^delta rounds to 1 (v next to v0, or a tiny delta): the gap grows without bound there."""
        rest = 1.0 - (v / self.v0) ** self.delta
        return (self.s0 + self.T * v) / math.sqrt(rest) if rest > 0 else math.inf


@dataclass(frozen=True)
class Scenario:
    """A single-lane ring with n vehicles; vehicle i follows vehicle i-1 and vehicle 0 follows n-1.

    With ``geometry = "road"``: one straight lane instead; vehicle 0 leads, driving the speed profile
    ``leader_profile``, and the n - 1 others follow it from the IDM equilibrium at v_eq."""

    name: str = "paper"  # names the run in outputs, and the folder netgen and the pipeline write its files to
    n_vehicles: int = 41  # number of vehicles on the ring, AVs included [-]
    vehicle_length: float = 2.0  # vehicle length [m]
    human: IDMParams = field(default_factory=IDMParams)
    v_eq: float | None = 15.0  # equilibrium speed that sets the ring length [m/s]; or give ring_length
    ring_length: float | None = None  # ring length L [m]; derived from v_eq when not given
    dt: float = 0.25  # time step [s]
    flavour: str = "forward-euler"  # integrator / IDM variant: one of FLAVOURS
    perturb_vehicle: int = -1  # index of the perturbed vehicle (negative counts from the end)
    perturb_position: float = 1.0  # added to its initial position [m]
    perturb_speed: float = 1.0  # added to its initial speed [m/s]
    # Keane & Gao's code (havsim, commit 52fc17b) moves the perturbed vehicle but leaves its follower's stored
    # headway at the equilibrium value for the first step. True reproduces that start, and with it Table 1
    # to the digit (the AV lands on vehicle 21, FS default gives 14.061); False starts from the positions.
    stale_initial_headway: bool = False
    warmup_steps: int = 25_000  # human-only steps that let the stop-and-go wave form [-]
    horizon_steps: int = 5_000  # controlled steps over which the metrics and the loss are taken [-]
    n_av: int = 1  # number of AVs, all running the one controller [-]
    av_placement: str = "tail-of-jam"  # one of AV_PLACEMENTS
    av_indices: tuple[int, ...] = ()  # explicit AV indices when av_placement = "indices"
    av_seed: int = 0  # seed for av_placement = "random"
    # "shared": every AV uses one parameter vector (P values); "per-av": each AV has its own, k*P values by
    # ascending vehicle index, named like d1@21 (parameter d1 of the AV that is vehicle 21)
    av_policy: str = "shared"
    # Heterogeneous drivers: each vehicle's IDM parameter q is q (1 + U(-r, r)) with r = human_variation[q]
    # (relative spread [-], e.g. {v0 = 0.1, T = 0.1, a = 0.1}), drawn once per vehicle from human_seed. The
    # internal simulator, the adjoint and SUMO (one vType per vehicle) all use the same per-vehicle values.
    human_variation: tuple[tuple[str, float], ...] = ()
    human_seed: int = 0  # seed of the per-vehicle draws of human_variation
    # Per-vehicle IDM values given outright (a calibration's result, ringsumo calibrate's calibrated.toml): for
    # each named parameter (HUMAN_FIELDS, units of IDMParams) one value per vehicle, by vehicle index. A column
    # given here replaces that parameter for every vehicle; human_variation may spread the other parameters.
    # TOML: human_per_vehicle = { T = [1.1, 1.3, ...], a = [...] }
    human_per_vehicle: tuple[tuple[str, tuple[float, ...]], ...] = ()
    lane_speed: float = 50.0  # SUMO lane speed limit [m/s]; must be >= human.v0 so v0 is the desired speed
    sumo_edges: int = 2  # lanes (arcs) of the SUMO ring; with 2 their length L/2 is exact in the net file
    # -- the open road (geometry = "road"); the ring ignores these fields --
    geometry: str = "ring"  # one of GEOMETRIES
    road_length: float | None = None  # [m]; by default long enough for the run (leader's distance + platoon)
    # the first vehicle's speeds: "stop-and-go" (the leader_* fields below), or a CSV file with the columns
    # time_s,speed_mps (linear between rows, the last speed held after the last row)
    leader_profile: str = "stop-and-go"
    leader_cruise_s: float = 60.0  # stop-and-go: time at v_eq before each slow-down [s]
    leader_low_speed: float = 4.0  # stop-and-go: the speed it slows to [m/s]
    leader_brake: float = 1.0  # stop-and-go: its deceleration [m/s^2]
    leader_hold_s: float = 10.0  # stop-and-go: time at the low speed [s]
    leader_accel: float = 0.5  # stop-and-go: its acceleration back to v_eq [m/s^2]
    # -- energy (ringsumo.models.energy): every car's emission class, in both simulators (SUMO's vType
    # emissionClass), and the weight of the fuel in the loss (optimizer.loss): F + energy_weight x the ring's
    # fuel over the horizon in g; 0 leaves the paper's loss as it is --
    emission_class: str = "HBEFA4/PC_petrol_Euro-4"  # one of ringsumo.models.energy.CLASSES (SUMO 1.28's default)
    energy_weight: float = 0.0  # [1/g] >= 0
    # the loss's hard-braking term (optimizer.loss): F + brake_weight x sum over steps and vehicles of
    # max(0, deceleration - brake_decel)^2; 0 leaves the paper's loss as it is
    brake_weight: float = 0.0  # [s^4/m^2] >= 0
    brake_decel: float = 4.5  # [m/s^2] > 0: the braking it starts at (ringsumo.metrics.HARD_BRAKE_MPS2)
    # the loss's time-to-collision term (optimizer.loss): F + ttc_weight x sum over states and vehicles closing in
    # on their leader of max(0, ttc_min - gap / closing speed)^2; 0 leaves the loss as it is
    ttc_weight: float = 0.0  # [m^2/s^4] >= 0 (F's m^2/s^2 per s^2 of time-to-collision short of ttc_min)
    ttc_min: float = 1.5  # [s] > 0: the time-to-collision below which it counts
    # -- cut-ins ahead of the AVs in the internal simulator's horizon (ringsumo.cut_ins): SUMO's lane changes into
    # an AV's gap, as a jump of its leader, drawn once from cut_in_seed; 0 leaves the horizon as it is. SUMO's
    # runs have their own lane changes (several lanes: [sumo] lanes) and ignore these --
    cut_ins: int = 0  # per AV over the horizon [-]
    cut_in_gap: float = CUT_IN_GAP  # mean gap the cutter leaves ahead of the AV [m] (lognormal)
    cut_in_gap_sd: float = CUT_IN_GAP_SD  # its standard deviation [m]
    cut_in_dv: float = CUT_IN_DV  # mean speed of the cutter over the AV's [m/s] (normal)
    cut_in_dv_sd: float = CUT_IN_DV_SD  # its standard deviation [m/s]
    cut_in_seed: int = 0  # seed of the draws
    # -- the safety layer (ringsumo.models.safety), in both simulators: each AV's command capped so that it can
    # still stop behind its leader, both braking at safety_decel after safety_tau, keeping safety_gap --
    safety: bool = False  # true: every controller runs inside the layer
    safety_decel: float = 4.5  # the deceleration b both are assumed to brake at [m/s^2] (SUMO's default decel)
    safety_gap: float = 2.0  # the distance s kept at a standstill [m] (the humans' s0 in the built-ins)
    safety_tau: float = 1.0  # the time tau within which the AV reaches the safe speed [s] (Krauss' tau)
    # -- how SUMO drives the humans ([sumo] table, ringsumo.sumo_settings); the defaults are the twin --
    sumo: SumoSettings = field(default_factory=SumoSettings)

    def __post_init__(self):
        _validate(self)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def geo(self) -> Geometry:
        """The geometry object (ringsumo.geometry): everything that depends on the shape asks it."""
        return GEOMETRIES[self.geometry]

    @property
    def safety_numbers(self) -> tuple[float, float, float] | None:
        """(b [m/s^2], s [m], tau [s]) of the safety layer, None without it (ringsumo.ring.RingSystem)."""
        return (self.safety_decel, self.safety_gap, self.safety_tau) if self.safety else None

    @property
    def human_model(self) -> str:
        """The internal simulator's human drivers: ``krauss`` (SUMO's Krauss, ringsumo.models.krauss, dawdling
        by the [sumo] table's sigma: :attr:`dawdle`) where the [sumo] table runs Krauss humans and the internal
        simulator reproduces them (the ``sumo`` flavour on the ring); ``idm-action`` (SUMO's IDM deciding every
        :attr:`action_steps` steps, ringsumo.models.action_step) where the [sumo] table gives IDM humans an
        action step and the internal simulator reproduces them (the ``sumo-ballistic`` flavour on the ring: SUMO
        switches to the ballistic step itself); ``eidm`` (SUMO's EIDM, ringsumo.models.eidm) where the [sumo] table
        runs EIDM humans on the sumo flavours' ring of two lanes (sumo_edges = 2, one lane across, no speed
        factors or driver state, at least two vehicles: the reference's scope, docs/notes/eidm.md), SUMO's to the
        bit with their random terms off and in distribution with them on (:attr:`eidm_noise`); else ``idm``
        (the flavour's IDM form)."""
        if self.geometry != "ring":
            return "idm"
        st = self.sumo
        if st.human_model == "krauss" and self.flavour == "sumo":
            return "krauss"
        acting = st.action_step_length is not None
        if st.human_model == "idm" and acting and self.flavour == "sumo-ballistic":
            return "idm-action"
        if (
            st.human_model == "eidm"
            and self.flavour in ("sumo", "sumo-ballistic")
            and self.sumo_edges == 2
            and self.n_vehicles >= 2
            and st.lanes == 1
            and st.speed_dev == 0
            and not acting
            and not st.driver_state
        ):
            return "eidm"
        return "idm"

    @property
    def action_steps(self) -> int:
        """The steps between the humans' decisions in SUMO (the [sumo] table's action_step_length / dt; 1 without
        one)."""
        asl = self.sumo.action_step_length
        return 1 if asl is None else int(round(asl / self.dt))

    @property
    def dawdle(self) -> tuple[float, float]:
        """(sigma, seed) of the internal Krauss humans' dawdling (ringsumo.models.krauss): the [sumo] table's
        sigma and seed, so that a seed names one run of each simulator (their random numbers differ: the two
        agree in distribution); (0, seed) for IDM humans."""
        return (float(self.sumo.sigma) if self.human_model == "krauss" else 0.0, float(self.sumo.seed))

    @property
    def eidm_noise(self) -> tuple[float, float, float]:
        """EIDM humans' random terms in the internal simulator (ringsumo.models.eidm): the [sumo] table's
        (eidm_sigma_leader, eidm_sigma_gap, eidm_sigma_error) where :attr:`human_model` is ``eidm``, their numbers
        drawn by a generator of their own seeded by the [sumo] seed (they agree with SUMO's in distribution);
        zeros otherwise."""
        st = self.sumo
        if self.human_model != "eidm":
            return (0.0, 0.0, 0.0)
        return (float(st.eidm_sigma_leader), float(st.eidm_sigma_gap), float(st.eidm_sigma_error))

    @property
    def twin(self) -> bool:
        """SUMO's humans drive exactly as the internal simulator's (seeds aside): SUMO's IDM with the twin's
        settings, or Krauss with sigma 0 where the internal simulator runs Krauss (:attr:`human_model`)."""
        if self.human_model == "krauss":
            return self.sumo.sigma == 0 and dataclasses.replace(self.sumo, human_model="idm").is_twin
        if self.human_model == "idm-action":
            return dataclasses.replace(self.sumo, action_step_length=None).is_twin
        if self.human_model == "eidm":  # no random term, the rest of the settings the twin's
            if self.sumo.eidm_noisy:
                return False
            base = SumoSettings()
            return dataclasses.replace(
                self.sumo,
                human_model="idm",
                eidm_sigma_leader=base.eidm_sigma_leader,
                eidm_sigma_gap=base.eidm_sigma_gap,
                eidm_sigma_error=base.eidm_sigma_error,
            ).is_twin
        return self.sumo.is_twin

    def cut_in_events(self, n_av: int) -> np.ndarray:
        """The horizon's cut-ins ahead of n_av AVs (ringsumo.cut_ins.draw): (E, 4), none where cut_ins = 0."""
        return cut_ins_mod.draw(
            self.cut_ins,
            n_av,
            self.horizon_steps,
            self.cut_in_gap,
            self.cut_in_gap_sd,
            self.cut_in_dv,
            self.cut_in_dv_sd,
            self.cut_in_seed,
        )

    @property
    def is_road(self) -> bool:
        """A prescribed leader drives at the front (geometry "road")."""
        return bool(self.geo.driven)

    @property
    def heterogeneous(self) -> bool:
        """The drivers differ from vehicle to vehicle (spread by human_variation or given per vehicle)."""
        return bool(self.human_variation or self.human_per_vehicle)

    @property
    def length(self) -> float:
        """Ring length L [m], or the road's length (ringsumo.geometry: RingGeometry.length, RoadGeometry.length)."""
        return self.geo.length(self)

    @property
    def equilibrium_speed(self) -> float:
        """Speed of the uniform-flow equilibrium on this ring [m/s]."""
        if self.v_eq is not None and self.ring_length is None:
            return float(self.v_eq)
        gap = self.length / self.n_vehicles - self.vehicle_length
        lo, hi = 0.0, self.human.v0 * (1 - 1e-12)
        for _ in range(200):  # bisection: s_eq(v) is increasing in v
            mid = 0.5 * (lo + hi)
            if self.human.equilibrium_gap(mid) < gap:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    @property
    def spacing(self) -> float:
        """Equilibrium distance front bumper to front bumper [m]: L/n on a ring, s_eq(v_eq) + length on a road."""
        return self.geo.spacing(self)

    @property
    def flow_length(self) -> float:
        """The length over which the flow's density is taken [m]: the ring, or the platoon's initial extent
        (n equilibrium spacings) on a road."""
        return self.geo.flow_length(self)

    @property
    def sumo_lanes(self) -> int:
        """Lanes of SUMO's network: the ring's arcs, or the road's one lane."""
        return self.geo.sumo_lanes(self)

    def leader_speeds(self) -> np.ndarray:
        """Road: the first vehicle's speed at every step 0 .. warmup_steps + horizon_steps [m/s]."""
        return _leader_speeds(self)

    def human_table(self) -> np.ndarray:
        """(n, 6) IDM parameters of every vehicle, columns HUMAN_FIELDS: the base values, spread by
        human_variation (the same draw wherever it is asked for: a generator seeded by human_seed, one uniform
        number per vehicle and varied field, fields in HUMAN_FIELDS order); then the columns human_per_vehicle
        gives."""
        base = np.array([getattr(self.human, f) for f in HUMAN_FIELDS], dtype=float)
        table = np.tile(base, (self.n_vehicles, 1))
        spread = dict(self.human_variation)
        if spread:
            rng = np.random.default_rng(self.human_seed)
            for j, f in enumerate(HUMAN_FIELDS):
                if f in spread:
                    table[:, j] *= 1.0 + rng.uniform(-spread[f], spread[f], self.n_vehicles)
        for f, values in self.human_per_vehicle:
            table[:, HUMAN_FIELDS.index(f)] = values
        return table

    @property
    def speed_factors(self) -> np.ndarray:
        """(n,) each vehicle's desired-speed factor [-] in the internal simulator: 1 for every vehicle unless the
        [sumo] table's speed_dev draws them in SUMO (normc(1, speed_dev, 0.2, 2), ringsumo.sumo.vtypes). Then the
        internal simulator draws its own from the same distribution (a normal, drawn again where it falls outside
        the bounds, rounded to four decimals as SUMO's are), by a generator seeded by the [sumo] seed: one seed
        names one run of each simulator, as for Krauss's dawdling (:attr:`dawdle`); the draws differ, the
        distribution is SUMO's (tests/test_speed_factors.py)."""
        n, dev = self.n_vehicles, float(self.sumo.speed_dev)
        if dev == 0:
            return np.ones(n)
        lo, hi = SPEED_FACTOR_CUTOFF
        rng = np.random.default_rng([int(self.sumo.seed), 0x5F])  # (its own stream: not human_variation's)
        f = rng.normal(1.0, dev, n)
        while np.any((f < lo) | (f > hi)):
            bad = (f < lo) | (f > hi)
            f[bad] = rng.normal(1.0, dev, int(bad.sum()))
        return np.round(f, 4)  # (SUMO's factors have four decimals: libsumo's getSpeedFactor)

    def internal_human_table(self) -> np.ndarray:
        """:meth:`human_table` as the internal simulator drives it: each vehicle's desired speed v0 times its
        :attr:`speed_factors` (SUMO's desired speed under a speed factor f: min(maxSpeed, f min(lane speed,
        desiredMaxSpeed)) = f v0 with the vTypes ringsumo writes). The SUMO files take :meth:`human_table`."""
        table = self.human_table()
        if self.sumo.speed_dev > 0:
            table[:, 0] = table[:, 0] * self.speed_factors
        return table

    def replace(self, **changes: Any) -> "Scenario":
        return dataclasses.replace(self, **changes)

    def to_toml(self) -> str:
        """The scenario as a TOML file that `--scenario FILE.toml` loads back to an equal scenario."""

        def val(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):  # a TOML basic string: quotes, backslashes and control characters escaped
                return (
                    '"'
                    + "".join(_TOML_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if c < " " or c == "\x7f" else c) for c in v)
                    + '"'
                )
            if isinstance(v, (tuple, list)):
                return "[" + ", ".join(val(x) for x in v) + "]"
            return repr(v)

        lines = ["# resolved ringsumo scenario: ringsumo simulate --scenario THIS_FILE ..."]
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("human", "sumo") or v is None:
                continue
            if f.name == "human_variation":
                lines.append("human_variation = {" + ", ".join(f"{k} = {val(r)}" for k, r in v) + "}")
                continue
            if f.name == "human_per_vehicle":
                if v:
                    lines.append("human_per_vehicle = {" + ", ".join(f"{k} = {val(list(c))}" for k, c in v) + "}")
                continue
            lines.append(f"{f.name} = {val(v)}")
        lines.append("")
        lines.append("[human]")
        lines += [f"{f.name} = {val(getattr(self.human, f.name))}" for f in dataclasses.fields(IDMParams)]
        lines += to_toml_lines(self.sumo)
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["av_indices"] = list(self.av_indices)
        d["human_variation"] = dict(self.human_variation)
        d["human_per_vehicle"] = {k: list(c) for k, c in self.human_per_vehicle}
        d["sumo"]["seeds"] = list(self.sumo.seeds)
        d["resolved_ring_length"] = self.length
        d["resolved_equilibrium_speed"] = self.equilibrium_speed
        return d


_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\"}


# -- the fields, as data (ringsumo.fields): the table _validate walks and the reference prints ----------------
def _stop_and_go_road(s: Scenario) -> bool:
    return bool(s.geo.driven) and s.leader_profile in LEADER_PROFILES


_ROAD = When("road", lambda s: bool(s.geo.driven))  # (the leader's fields: read where one drives)
_STOP_AND_GO = When("road, stop-and-go profile", _stop_and_go_road)
IDM_FIELDS = (
    Field("v0", float, "desired (free-road) speed (paper c1)", 33.33, "m/s", lower=0.0, lower_open=True),
    Field("T", float, "desired time headway (paper c2)", 1.2, "s", lower=0.0, lower_open=True),
    Field("s0", float, "jam distance / SUMO minGap (paper c3)", 2.0, "m", lower=0.0, lower_open=True),
    Field("a", float, "maximum acceleration (paper c4)", 1.1, "m/s^2", lower=0.0, lower_open=True),
    Field("b", float, "comfortable deceleration (paper c5)", 1.5, "m/s^2", lower=0.0, lower_open=True),
    Field("delta", float, "free-road acceleration exponent", 4.0, "-", lower=0.0, lower_open=True),
)
SCENARIO_FIELDS = (
    Field("name", str, "names the run in outputs, and the folder netgen and the pipeline write its files to", "paper"),
    Field("n_vehicles", int, "number of vehicles on the ring, AVs included", 41, "-", 2),
    Field("vehicle_length", float, "vehicle length", 2.0, "m", lower=0.0, lower_open=True),
    Field("human", IDMParams, "the human drivers' IDM (the table below)", IDMParams(), fields=IDM_FIELDS),
    Field(
        "v_eq",
        float,
        "equilibrium speed that sets the ring length (or give ring_length); a road's platoon speed",
        15.0,
        "m/s",
        optional=True,
        lower=0.0,
        lower_open=True,
    ),
    Field("ring_length", float, "ring length L; derived from v_eq when not given", None, "m", optional=True),
    Field("dt", float, "time step", 0.25, "s", 0.0, 2.0, lower_open=True),
    Field("flavour", str, "integrator / IDM variant", "forward-euler", choices=FLAVOURS),
    Field("perturb_vehicle", int, "index of the perturbed vehicle (negative counts from the end)", -1, "-"),
    Field("perturb_position", float, "added to its initial position", 1.0, "m"),
    Field("perturb_speed", float, "added to its initial speed", 1.0, "m/s"),
    Field(
        "stale_initial_headway",
        bool,
        "true: the perturbed vehicle's follower keeps the equilibrium headway for the first step, as Keane & "
        "Gao's code does (Table 1 to the digit); false: start from the positions",
        False,
    ),
    Field("warmup_steps", int, "human-only steps that let the stop-and-go wave form", 25_000, "-", 0, MAX_STEPS),
    Field(
        "horizon_steps", int, "controlled steps over which the metrics and the loss are taken", 5_000, "-", 1, MAX_STEPS
    ),
    Field("n_av", int, "number of AVs, all running the one controller", 1, "-"),
    Field("av_placement", str, "where the AVs sit", "tail-of-jam", choices=AV_PLACEMENTS),
    Field("av_indices", tuple, "explicit AV indices when av_placement = 'indices'", (), items=Field("", int, "")),
    Field("av_seed", int, "seed for av_placement = 'random'", 0, "-"),
    Field(
        "av_policy",
        str,
        "shared: every AV uses one parameter vector; per-av: each AV its own, named like d1@21 (parameter d1 of "
        "the AV that is vehicle 21)",
        "shared",
        choices=AV_POLICIES,
    ),
    Field(
        "human_variation",
        tuple,
        "each vehicle's IDM parameter q is q (1 + U(-r, r)) with r = human_variation[q], drawn once per vehicle "
        "from human_seed, e.g. { v0 = 0.1, T = 0.1 }",
        (),
        "-",
        items=Field("", float, "a relative spread", unit="-", lower=0.0, upper=1.0, upper_open=True),
        keys=HUMAN_FIELDS,
        pairs=True,
    ),
    Field("human_seed", int, "seed of the per-vehicle draws of human_variation", 0, "-", 0),
    Field(
        "human_per_vehicle",
        tuple,
        "per-vehicle IDM values given outright (a calibration's result): one value per vehicle, by vehicle "
        "index, for each parameter named, in the units of human; e.g. { T = [1.1, 1.3, ...] }",
        (),
        items=Field("", tuple, "one value per vehicle", items=Field("", float, "", lower=0.0, lower_open=True)),
        keys=HUMAN_FIELDS,
        pairs=True,
    ),
    Field(
        "lane_speed", float, "SUMO lane speed limit, at least the largest v0", 50.0, "m/s", lower=0.0, lower_open=True
    ),
    Field("sumo_edges", int, "lanes (arcs) of the SUMO ring; with 2 their length L/2 is exact", 2, "-", 2, 64),
    Field("geometry", str, "a ring, or an open road behind a prescribed leader", "ring", choices=tuple(GEOMETRIES)),
    Field(
        "road_length",
        float,
        "the road's length; by default long enough for the run (leader's distance + platoon)",
        None,
        "m",
        optional=True,
        when=_ROAD,
    ),
    Field(
        "leader_profile",
        str,
        "the first vehicle's speeds: stop-and-go (the leader_* fields), or a CSV file time_s,speed_mps (linear "
        "between rows, the last speed held)",
        "stop-and-go",
    ),
    Field("leader_cruise_s", float, "time at v_eq before each slow-down", 60.0, "s", 0.0, when=_STOP_AND_GO),
    Field("leader_low_speed", float, "the speed it slows to", 4.0, "m/s", 0.0, when=_STOP_AND_GO),
    Field("leader_brake", float, "its deceleration", 1.0, "m/s^2", when=_STOP_AND_GO, lower=0.0, lower_open=True),
    Field("leader_hold_s", float, "time at the low speed", 10.0, "s", 0.0, when=_STOP_AND_GO),
    Field(
        "leader_accel",
        float,
        "its acceleration back to v_eq",
        0.5,
        "m/s^2",
        when=_STOP_AND_GO,
        lower=0.0,
        lower_open=True,
    ),
    Field(
        "emission_class",
        str,
        "every car's emission class, in both simulators (SUMO's vType emissionClass)",
        "HBEFA4/PC_petrol_Euro-4",
        choices=EMISSION_CLASSES,
    ),
    Field(
        "energy_weight", float, "the loss's fuel term: F + energy_weight x fuel over the horizon in g", 0.0, "1/g", 0.0
    ),
    Field(
        "brake_weight",
        float,
        "the loss's hard-braking term: F + brake_weight x sum of max(0, deceleration - brake_decel)^2",
        0.0,
        "s^4/m^2",
        0.0,
    ),
    Field("brake_decel", float, "the deceleration the hard-braking term starts at", 4.5, "m/s^2", 0.0, 20.0, True),
    Field(
        "ttc_weight",
        float,
        "the loss's time-to-collision term: F + ttc_weight x sum of max(0, ttc_min - gap / closing speed)^2",
        0.0,
        "m^2/s^4",
        0.0,
    ),
    Field("ttc_min", float, "the time-to-collision below which it counts", 1.5, "s", 0.0, 60.0, True),
    Field(
        "cut_ins",
        int,
        "cut-ins ahead of each AV over the internal simulator's horizon (ringsumo.cut_ins: its leader jumps back "
        "to a drawn gap and speed); SUMO ignores it",
        0,
        "-",
        0,
        1000,
    ),
    Field("cut_in_gap", float, "the mean gap a cutter leaves ahead (lognormal)", CUT_IN_GAP, "m", 0.0, 500.0, True),
    Field("cut_in_gap_sd", float, "its standard deviation", CUT_IN_GAP_SD, "m", 0.0, 500.0),
    Field("cut_in_dv", float, "the mean speed of the cutter over the AV's (normal)", CUT_IN_DV, "m/s", -50.0, 50.0),
    Field("cut_in_dv_sd", float, "its standard deviation", CUT_IN_DV_SD, "m/s", 0.0, 50.0),
    Field("cut_in_seed", int, "seed of the cut-ins' draws", 0, "-", 0, 2**31, upper_open=True),
    Field("safety", bool, "true: every controller runs inside the safety layer (ringsumo.models.safety)", False),
    Field("safety_decel", float, "the deceleration both are assumed to brake at", 4.5, "m/s^2", 0.0, 20.0, True),
    Field("safety_gap", float, "the distance kept at a standstill", 2.0, "m", 0.0, 50.0),
    Field("safety_tau", float, "the time within which the AV reaches the safe speed", 1.0, "s", 0.0, 10.0, True),
    Field(
        "sumo", SumoSettings, "how SUMO drives the humans (the [sumo] table below)", SumoSettings(), fields=SUMO_FIELDS
    ),
)


def _name_is_a_folder(s: Scenario, need) -> None:
    need(s.name != "", "name", "must be a non-empty string")
    need(  # netgen and the pipeline write a scenario's files in a folder of this name: it must stay one folder
        s.name not in (".", "..") and not any(c in s.name for c in "/\\\0"),
        "name",
        f"must be usable as a folder name: no '/', '\\' or NUL, not '.' or '..' (got {s.name!r})",
    )


def _ring_length(s: Scenario, need) -> None:
    if s.ring_length is not None:
        need(s.geometry == "ring", "ring_length", "a road has no ring; give v_eq (the platoon's speed) and road_length")
        need(s.v_eq is None, "v_eq", "give either v_eq or ring_length, not both")
        jam = s.n_vehicles * (s.vehicle_length + s.human.s0)
        need(
            s.ring_length > jam,
            "ring_length",
            f"must exceed n_vehicles * (vehicle_length + human.s0) = {jam:g} m (got {s.ring_length!r})",
        )


def _v_eq(s: Scenario, need) -> None:
    if s.ring_length is not None:
        return
    h = s.human
    need(s.v_eq is not None, "v_eq", "give either v_eq or ring_length")
    assert s.v_eq is not None
    need(s.v_eq < h.v0, "v_eq", f"must be in (0, human.v0 = {h.v0:g}) m/s (got {s.v_eq!r})")
    gap = h.equilibrium_gap(s.v_eq)
    need(
        math.isfinite(n_gap := s.n_vehicles * (gap + s.vehicle_length)),
        "v_eq",
        f"gives no finite ring length ({n_gap:g} m): the IDM's equilibrium gap at {s.v_eq!r} m/s is {gap:g} m; "
        f"lower v_eq below human.v0 = {h.v0:g} or raise human.delta = {h.delta:g}",
    )


def _perturb_vehicle(s: Scenario, need) -> None:
    need(
        -s.n_vehicles <= s.perturb_vehicle < s.n_vehicles,
        "perturb_vehicle",
        f"must be an integer in [{-s.n_vehicles}, {s.n_vehicles - 1}] (got {s.perturb_vehicle!r})",
    )


def _perturb_position(s: Scenario, need) -> None:
    need(
        abs(s.perturb_position) < s.spacing - s.vehicle_length - 1e-9,
        "perturb_position",
        f"must be smaller in size than the equilibrium gap {s.spacing - s.vehicle_length:g} m",
    )


def _perturb_speed(s: Scenario, need) -> None:
    need(
        s.perturb_speed >= -s.equilibrium_speed,
        "perturb_speed",
        f"must be >= -{s.equilibrium_speed:g} m/s so the initial speed is not negative",
    )


def _stale_headway(s: Scenario, need) -> None:
    need(
        not s.stale_initial_headway or s.flavour == "forward-euler",
        "stale_initial_headway",
        "reproduces the paper's forward-Euler start only; set it to false for the sumo flavours "
        "(SUMO starts from the positions)",
    )


def _av_indices(s: Scenario, need) -> None:
    if s.av_placement == "indices":
        idx = s.av_indices
        need(len(idx) >= 1, "av_indices", "must list at least one vehicle index when av_placement = 'indices'")
        need(
            all(0 <= i < s.n_vehicles for i in idx),
            "av_indices",
            f"must be integers in [0, {s.n_vehicles - 1}] (got {list(idx)!r})",
        )
        need(len(set(idx)) == len(idx), "av_indices", f"must not repeat an index (got {list(idx)!r})")


def _n_av(s: Scenario, need) -> None:
    if s.av_placement != "indices":
        need(
            1 <= s.n_av <= s.n_vehicles - 1,
            "n_av",
            f"must be an integer in [1, {s.n_vehicles - 1}] (got {s.n_av!r})",
        )
        need(
            s.av_placement != "tail-of-jam" or s.n_av == 1,
            "n_av",
            "av_placement 'tail-of-jam' places exactly one AV; use 'even', 'random' or 'indices' for more",
        )


def _per_vehicle(s: Scenario, need) -> None:
    spread = dict(s.human_variation)
    for k, col in s.human_per_vehicle:
        fld = f"human_per_vehicle.{k}"
        need(k not in spread, fld, f"is also spread by human_variation.{k}; give it in one of the two")
        need(len(col) == s.n_vehicles, fld, f"must list one value per vehicle: {s.n_vehicles} (got {len(col)})")


def _lane_speed(s: Scenario, need) -> None:
    v0_max = s.human.v0 * (1.0 + dict(s.human_variation).get("v0", 0.0))
    for k, col in s.human_per_vehicle:
        if k == "v0":  # the column replaces every vehicle's v0
            v0_max = max(col)
    need(
        s.lane_speed >= v0_max,
        "lane_speed",
        f"must be >= the largest human v0 = {v0_max:g} m/s so that v0 is the desired speed (got {s.lane_speed!r})",
    )


def _cut_ins_apply(s: Scenario, need) -> None:
    if s.cut_ins:
        need(s.geometry == "ring", "cut_ins", f"cut-ins need the ring (got geometry {s.geometry!r}); leave it 0")
        need(
            s.human_model != "idm-action",
            "cut_ins",
            "cut-ins and humans with an action step do not combine (the held accelerations of the moved leader); "
            "leave it 0",
        )
        need(
            s.human_model != "eidm",
            "cut_ins",
            "cut-ins and EIDM humans do not combine (what the moved leader's follower remembers of it); leave it 0",
        )


def _reaction_time(s: Scenario, need) -> None:
    step = s.sumo.action_step_length
    if step is not None:
        k = step / s.dt
        need(
            abs(k - round(k)) <= 1e-9 * max(1.0, k) and round(k) >= 1,
            "sumo.action_step_length",
            f"must be a positive multiple of dt = {s.dt:g} s (got {step!r})",
        )


def _sumo_lanes(s: Scenario, need) -> None:
    need(
        s.sumo.lanes == 1 or s.geometry == "ring",
        "sumo.lanes",
        f"several lanes apply to a ring only (geometry {s.geometry!r})",
    )


def _geometry_rules(s: Scenario, need) -> None:
    check_rules(s, s.geo.rules, "scenario.")


# What the fields cannot say alone, in order (a later rule may rely on what an earlier one checked); the
# geometry's own rules (ringsumo.geometry: Geometry.rules) last. The reference prints each under its fields.
SCENARIO_RULES = (
    Rule(("name",), "non-empty, and usable as a folder name: no '/', '\\' or NUL, not '.' or '..'", _name_is_a_folder),
    Rule(
        ("ring_length",),
        "on a ring only, without v_eq; > n_vehicles * (vehicle_length + human.s0)",
        _ring_length,
    ),
    Rule(("v_eq",), "given unless ring_length is; < human.v0, with a finite equilibrium gap", _v_eq),
    Rule(("perturb_vehicle",), "in [-n_vehicles, n_vehicles - 1]", _perturb_vehicle),
    Rule(
        ("perturb_position",), "smaller in size than the equilibrium gap (spacing - vehicle_length)", _perturb_position
    ),
    Rule(("perturb_speed",), ">= -v_eq (no negative initial speed)", _perturb_speed),
    Rule(("stale_initial_headway",), "true with the forward-euler flavour only", _stale_headway),
    Rule(
        ("av_indices",),
        "av_placement = 'indices': at least one, in [0, n_vehicles - 1], none twice",
        _av_indices,
    ),
    Rule(("n_av",), "unless av_placement = 'indices': in [1, n_vehicles - 1]; 1 with tail-of-jam", _n_av),
    Rule(
        ("human_per_vehicle",),
        "one value per vehicle; a parameter not also spread by human_variation",
        _per_vehicle,
    ),
    Rule(("lane_speed",), ">= the largest human v0 (human_variation and human_per_vehicle included)", _lane_speed),
    Rule(("sumo.action_step_length",), "a multiple of dt", _reaction_time),
    Rule(("cut_ins",), "only on the ring, with humans that decide every step", _cut_ins_apply),
    Rule(("sumo.lanes",), "> 1 on a ring only", _sumo_lanes),
    Rule(("geometry",), "the geometry's own rules (Geometry.rules), listed under their fields", _geometry_rules),
)


def _validate(s: Scenario) -> None:
    """Every field of ``s`` checked, a ConfigError naming the first one that is not allowed: the table
    (SCENARIO_FIELDS, each field alone), then SCENARIO_RULES in order."""
    check_table(s, SCENARIO_FIELDS, "scenario.")
    check_rules(s, SCENARIO_RULES, "scenario.")


@functools.lru_cache(maxsize=32)
def _leader_speeds(s: Scenario) -> np.ndarray:
    steps = s.warmup_steps + s.horizon_steps
    t = np.arange(steps + 1) * s.dt
    if s.leader_profile in LEADER_PROFILES:
        return _stop_and_go(s, t)
    times, speeds = read_profile_csv(s.leader_profile)
    out = np.interp(t, times, speeds)  # linear between rows, the first and last speeds held outside them
    out.setflags(write=False)
    return out


def _stop_and_go(s: Scenario, t: np.ndarray) -> np.ndarray:
    """Cruise at v_eq, brake to the low speed, hold it, accelerate back to v_eq; repeated."""
    assert s.v_eq is not None
    drop = s.v_eq - s.leader_low_speed
    t_brake, t_accel = drop / s.leader_brake, drop / s.leader_accel
    period = s.leader_cruise_s + t_brake + s.leader_hold_s + t_accel
    tau = np.mod(t, period)
    v = np.full_like(t, s.v_eq)
    b0 = s.leader_cruise_s
    h0 = b0 + t_brake
    a0 = h0 + s.leader_hold_s
    braking = (tau >= b0) & (tau < h0)
    v[braking] = s.v_eq - s.leader_brake * (tau[braking] - b0)
    v[(tau >= h0) & (tau < a0)] = s.leader_low_speed
    rising = tau >= a0
    v[rising] = s.leader_low_speed + s.leader_accel * (tau[rising] - a0)
    v = np.clip(v, s.leader_low_speed, s.v_eq)
    v.setflags(write=False)
    return v


def read_profile_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """A leader profile file: a header ``time_s,speed_mps``, then rows of increasing times from 0 [s] and
    speeds >= 0 [m/s]. A bad file is a one-line ConfigError naming the line."""
    field = "scenario.leader_profile"
    try:
        text = Path(path).read_text(encoding="utf-8-sig")  # (-sig: the byte-order mark spreadsheets write)
    except OSError as e:
        raise ConfigError(field, f"cannot read {path}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(field, f"{path} is not UTF-8 text (byte {e.start})") from None
    try:
        # lines end at \n, \r\n or \r only, as a CSV reader ends them (str.splitlines also splits at \f, \x1c,
        # U+2028, ..., which joined two rows into one line number or split a cell)
        rows = list(csv.reader(re.split(r"\r\n|\r|\n", text)))
    except csv.Error as e:  # a field beyond the csv module's size limit
        raise ConfigError(field, f"{path}: {e}") from None
    if not rows or [c.strip() for c in rows[0]] != ["time_s", "speed_mps"]:
        raise ConfigError(field, f"{path} line 1: the header must be time_s,speed_mps")
    times: list[float] = []
    speeds: list[float] = []
    for n, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            if len(row) != 2:
                raise ValueError
            t, v = float(row[0]), float(row[1])
        except ValueError:
            raise ConfigError(
                field, f"{path} line {n}: expected two numbers time_s,speed_mps (got {','.join(row)!r})"
            ) from None
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ConfigError(field, f"{path} line {n}: time and speed must be finite")
        if v < 0:
            raise ConfigError(field, f"{path} line {n}: speed must be >= 0 m/s (got {v:g})")
        if times and not t > times[-1]:
            raise ConfigError(field, f"{path} line {n}: times must increase (got {t:g} after {times[-1]:g})")
        if not times and t != 0.0:
            raise ConfigError(field, f"{path} line {n}: the first time must be 0 s (got {t:g})")
        times.append(t)
        speeds.append(v)
    if not times:
        raise ConfigError(field, f"{path}: no rows after the header")
    return np.array(times), np.array(speeds)


# -- built-ins ------------------------------------------------------------------------------------
BUILTINS: dict[str, Scenario] = {
    # Keane & Gao's experiment: 41 cars, forward Euler at dt 0.25 s, ring sized for v_eq = 15 m/s.
    "paper": Scenario(name="paper", stale_initial_headway=True),
    # Same ring and setup in SUMO's own dynamics; with a = 0.8 m/s^2 SUMO's IDM step shows the wave too.
    "sumo-twin": Scenario(name="sumo-twin", human=IDMParams(a=0.8), flavour="sumo"),
    # An open road with sumo-twin's drivers: the first car slows from 15 to 4 m/s and recovers, every 103 s;
    # three such waves reach the platoon within the horizon. One AV in the middle of the platoon.
    "road": Scenario(
        name="road",
        geometry="road",
        human=IDMParams(a=0.8),
        flavour="sumo",
        warmup_steps=0,
        horizon_steps=1300,
        av_placement="even",
    ),
}


def builtin_names() -> tuple[str, ...]:
    return tuple(BUILTINS)


_SCENARIO_FIELDS = {f.name for f in dataclasses.fields(Scenario)}
_IDM_FIELDS = {f.name for f in dataclasses.fields(IDMParams)}


# the scenario's fields a TOML file may give as integers, read as floats
_FLOAT_FIELDS = (
    "vehicle_length",
    "ring_length",
    "v_eq",
    "dt",
    "perturb_position",
    "perturb_speed",
    "lane_speed",
    "road_length",
    "leader_cruise_s",
    "leader_low_speed",
    "leader_brake",
    "leader_hold_s",
    "leader_accel",
    "energy_weight",
    "safety_decel",
    "safety_gap",
    "safety_tau",
    "brake_weight",
    "brake_decel",
    "cut_in_gap",
    "cut_in_gap_sd",
    "cut_in_dv",
    "cut_in_dv_sd",
)


def _human_from_dict(human, base: IDMParams) -> IDMParams:
    """The ``[human]`` table: the IDM parameters it gives, the others ``base``'s."""
    if not isinstance(human, dict):
        raise ConfigError("scenario.human", "must be a table of IDM parameters v0, T, s0, a, b, delta")
    bad = sorted(set(human) - _IDM_FIELDS)
    if bad:
        raise ConfigError(f"scenario.human.{bad[0]}", f"unknown field; allowed: {', '.join(sorted(_IDM_FIELDS))}")
    return dataclasses.replace(base, **{k: _coerce_float(f"human.{k}", v) for k, v in human.items()})


def _variation_from_dict(var) -> tuple[tuple[str, float], ...]:
    """``human_variation``: a table (or pairs) of relative spreads, as sorted (name, spread) pairs."""
    if not isinstance(var, (dict, tuple, list)):
        raise ConfigError("scenario.human_variation", f"must be a table of relative spreads (got {var!r})")
    items = list(var.items() if isinstance(var, dict) else var)
    if not all(isinstance(kv, (tuple, list)) and len(kv) == 2 and isinstance(kv[0], str) for kv in items):
        raise ConfigError("scenario.human_variation", f"must be a table of relative spreads (got {var!r})")
    return tuple(sorted((k, _coerce_float(f"human_variation.{k}", r)) for k, r in items))


def _per_vehicle_from_dict(per) -> tuple:
    """``human_per_vehicle``: a table of lists (one value a vehicle), as (name, values) pairs in HUMAN_FIELDS'
    order."""
    if not isinstance(per, dict):
        raise ConfigError(
            "scenario.human_per_vehicle", f"must be a table of lists, one value per vehicle (got {per!r})"
        )
    cols = []
    for k, col in per.items():
        if not isinstance(col, (list, tuple)):
            raise ConfigError(f"scenario.human_per_vehicle.{k}", f"must be a list of numbers (got {col!r})")
        cols.append((k, tuple(_coerce_float(f"human_per_vehicle.{k}[{i}]", x) for i, x in enumerate(col))))
    order = {f: j for j, f in enumerate(HUMAN_FIELDS)}
    return tuple(sorted(cols, key=lambda kc: (order.get(kc[0], len(order)), str(kc[0]))))


def scenario_from_dict(d: dict, base: Scenario | None = None) -> Scenario:
    """Build a scenario from a (TOML-shaped) dict; keys override ``base`` (the ``paper`` built-in by default).

    ``base = "NAME"`` inside the dict selects another built-in to start from.
    """
    d = dict(d)
    if "base" in d:
        name = d.pop("base")
        if not isinstance(name, str) or name not in BUILTINS:
            raise ConfigError("scenario.base", f"must be one of {', '.join(BUILTINS)} (got {name!r})")
        base = BUILTINS[name]
    base = base or BUILTINS["paper"]
    d.pop("resolved_ring_length", None)
    d.pop("resolved_equilibrium_speed", None)
    unknown = sorted(set(d) - _SCENARIO_FIELDS)
    if unknown:
        raise ConfigError(f"scenario.{unknown[0]}", f"unknown field; allowed: {', '.join(sorted(_SCENARIO_FIELDS))}")
    human = d.pop("human", None)
    if human is not None:
        d["human"] = _human_from_dict(human, base.human)
    if "sumo" in d:
        d["sumo"] = settings_from_dict(d["sumo"], base.sumo)
    for k in _FLOAT_FIELDS:
        if k in d and d[k] is not None:
            d[k] = _coerce_float(k, d[k])
    if "human_variation" in d:
        d["human_variation"] = _variation_from_dict(d["human_variation"])
    if "human_per_vehicle" in d:
        d["human_per_vehicle"] = _per_vehicle_from_dict(d["human_per_vehicle"])
    if "av_indices" in d:
        if not isinstance(d["av_indices"], (list, tuple)):
            raise ConfigError("scenario.av_indices", f"must be a list of vehicle indices (got {d['av_indices']!r})")
        d["av_indices"] = tuple(d["av_indices"])
        d.setdefault("av_placement", "indices")
    # Giving one of ring_length / v_eq replaces the other.
    if d.get("ring_length") is not None:
        d.setdefault("v_eq", None)
    elif d.get("v_eq") is not None:
        d.setdefault("ring_length", None)
    return dataclasses.replace(base, **d)


def _coerce_float(name: str, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"scenario.{name}", f"must be a number (got {v!r})")
    return float(v)


def load_scenario(spec: str | Path, overrides: dict | None = None) -> Scenario:
    """A built-in by name, or a TOML file (its top-level keys are Scenario fields, ``[human]`` the IDM)."""
    spec = str(spec)
    if spec in BUILTINS:
        sc = BUILTINS[spec]
        return scenario_from_dict(overrides, sc) if overrides else sc
    if spec.endswith(".toml"):
        path = Path(spec)
        data = read_toml(path, "scenario")
        data = data.get("scenario", data)
        if isinstance(data, dict):
            data.pop("ensemble", None)  # the file's ensemble (ringsumo.ensemble); the fields are its base
        if not isinstance(data, dict):
            raise ConfigError("scenario", f"{spec}: [scenario] must be a table of fields")
        data.setdefault("name", path.stem)
        profile = data.get("leader_profile")
        if isinstance(profile, str) and profile.endswith(".csv") and not Path(profile).is_absolute():
            data["leader_profile"] = str(path.parent / profile)  # relative to the scenario file, not the shell
        sc = scenario_from_dict(data)
        return scenario_from_dict(overrides, sc) if overrides else sc
    raise ConfigError("scenario", f"must be a built-in ({', '.join(BUILTINS)}) or a .toml file (got {spec!r})")
