"""The scenario's geometry, chosen once and handed on (the way jax-md's ``space.periodic`` is): a ring, or an
open road behind a leader that drives a prescribed speed profile.

A scenario's ``geometry`` field names one of :data:`GEOMETRIES`; ``Scenario.geo`` is that object, and every
place that depends on the shape asks it (the ring's length and spacing, the initial state, where the AVs go,
the kernels' geometry code and lead profile, how SUMO's positions map back, the platoon metrics, the axis
label) instead of branching on the name. The TOML files are unchanged: the geometry's own fields
(``ring_length`` / ``v_eq`` and the perturbation for a ring; ``road_length`` and the ``leader_*`` profile for a
road) stay in the flat scenario table. SUMO's network of each geometry is written by
``ringsumo.sumo.netgen`` (``NETWORKS``, keyed by the same names): this module imports nothing of SUMO.

One hierarchy in two levels: the shapes (:class:`Geometry`: ring, road), which a scenario asks, and the
kernels' geometries (:class:`Ring` and kin: a ring's or road's lengths, its code for the compiled kernels, a
road's leader profile), which a shape builds for the kernels (:meth:`Geometry.kernel_geometry`) and which
ringsumo.ring's systems hold. The dependencies run one way: ringsumo.scenario and ringsumo.ring import this
module; it imports neither (only the kernels' codes and the lane arithmetic below them).

Adding a geometry: a subclass with each method below, an entry in GEOMETRIES, its network in netgen's
NETWORKS, and the kernels' code if its gaps differ (CONTRIBUTING.md, "Adding a geometry").
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from . import kernels, lanes
from .fields import Rule

if TYPE_CHECKING:
    from .scenario import Scenario

ROAD_MARGIN = 200.0  # [m] of road left ahead of the leader at the end of the run (SUMO's look-ahead stays on it)
LEADER_PROFILES = ("stop-and-go",)  # built-in leader profiles on a road; or the path of a CSV time_s,speed_mps


# -- the kernels' geometries: chosen once per system, a compile-time fact of its kernels (kernels.Choice) ----
class Ring:
    """A plain ring of length L: unwrapped ring coordinates, gaps are differences."""

    code = kernels.RING
    edges = 0
    lead = np.zeros(0)  # no prescribed leader on a ring

    def __init__(self, ring_length):
        self.ring_length = np.atleast_1d(np.asarray(ring_length, dtype=float))  # (B,) [m]
        self.lane_length = np.zeros_like(self.ring_length)  # unused by the RING kernels

    def ring_positions(self, X):
        """Recorded positions as ring coordinates in [0, L), for plots and comparisons."""
        return np.mod(X, self.ring_length[0] if self.ring_length.size == 1 else self.ring_length[:, None])


class Lanes(Ring):
    """SUMO's ring of ``edges`` equal lanes: lane positions and SUMO's gap arithmetic (ringsumo.lanes)."""

    code = kernels.LANES

    def __init__(self, ring_length, edges: int):
        super().__init__(ring_length)
        self.edges = int(edges)
        self.lane_length = self.ring_length / self.edges  # (B,) [m]

    def ring_positions(self, X):
        if self.ring_length.size != 1:
            raise ValueError("ring positions of lane positions need one ring")
        return lanes.lanes_to_ring(X, float(self.lane_length[0]), self.edges)


class Road(Ring):
    """An open road of one straight lane: positions along it, plain gap differences, no seam. Vehicle 0 leads
    on the prescribed speeds ``lead`` (one per step of the whole run, warm-up included)."""

    code = kernels.ROAD

    def __init__(self, road_length, lead):
        super().__init__(road_length)
        self.lane_length = self.ring_length.copy()
        self.lead = np.ascontiguousarray(lead, dtype=float)

    def ring_positions(self, X):
        return np.asarray(X)  # a road has no wrap: positions are positions


class RoadLanes(Road):
    """The road as SUMO holds it: its one lane, SUMO's arithmetic of a gap on the own lane."""

    code = kernels.ROAD_LANES
    edges = 1


# -- the shapes: what a scenario asks ----------------------------------------------------------------------


class Geometry:
    """What depends on the shape of the road. Methods take the scenario whose fields they read."""

    name = ""
    position_label = ""  # the axis label of positions in the figures
    # vehicles driven by a prescribed speed profile instead of a model (the road's leader): SUMO is handed
    # their speed every step, the AVs are never among them, and the safety counts leave them out
    driven: tuple[int, ...] = ()
    # the vehicles close on themselves (drawn on a circle); its perturbation starts the wave, which an
    # environment's reset may redraw (ringsumo.envs), where an open road's wave comes from its leader's profile
    periodic = True

    def length(self, sc: Scenario) -> float:
        raise NotImplementedError

    def spacing(self, sc: Scenario) -> float:
        """Equilibrium distance front bumper to front bumper [m]."""
        raise NotImplementedError

    def flow_length(self, sc: Scenario) -> float:
        """The length over which the flow's density is taken [m]."""
        raise NotImplementedError

    def sumo_lanes(self, sc: Scenario) -> int:
        """Lanes (edges) of SUMO's network in a row."""
        raise NotImplementedError

    def lead_profile(self, sc: Scenario) -> np.ndarray | None:
        """The driven vehicle's speed at every step of the run [m/s] (None: no vehicle is driven)."""
        return None

    def kernel_geometry(self, sc: Scenario, length, lanes: bool) -> Ring:
        """The kernels' geometry (:class:`Ring` and kin) for ring lengths ``length`` ((B,) or a number);
        ``lanes``: in SUMO's lane positions and gap arithmetic (the sumo flavours)."""
        raise NotImplementedError

    def initial_state(self, sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
        """Positions (in ring or road coordinates) [m] and speeds [m/s] at step 0, vehicle i following i-1."""
        raise NotImplementedError

    def flavour_positions(self, sc: Scenario, x: np.ndarray) -> np.ndarray:
        """Ring (road) coordinates as the sumo flavours hold them: SUMO's lane positions."""
        return x

    def sumo_positions(self, sc: Scenario, x: np.ndarray, ring_coordinates: bool) -> np.ndarray:
        """SUMO's recorded positions (lane positions, or ring coordinates when the reader made them so) in the
        coordinates of :meth:`initial_state`."""
        return x

    def even_avs(self, sc: Scenario) -> np.ndarray:
        raise NotImplementedError

    def random_avs(self, sc: Scenario) -> np.ndarray:
        raise NotImplementedError

    def extra_metrics(self, V: np.ndarray, G: np.ndarray) -> dict:
        """Metrics of a run beyond ringsumo.metrics.summarize's (a road's platoon figures)."""
        return {}

    def describe(self, sc: Scenario) -> str:
        raise NotImplementedError

    def seam(self, sc: Scenario) -> float | None:
        """The length [m] at which positions wrap (a ring's), None where they do not."""
        return None

    def pinned_length(self, sc: Scenario) -> dict:
        """The fields that give this scenario's length outright (a derived scenario keeps its road or ring)."""
        raise NotImplementedError

    # what must hold for this geometry beyond each field's own range (ringsumo.fields.Rule): the scenario's
    # validator runs them after its own, and the field reference lists them
    rules: tuple[Rule, ...] = ()


class RingGeometry(Geometry):
    """A closed single-lane ring: vehicle 0 follows vehicle n-1 across the seam; the equilibrium spacing is
    L / n, and a perturbation of one vehicle starts the wave."""

    name = "ring"
    position_label = "position on ring [m]"

    def length(self, sc):
        """From ring_length, or from the equilibrium at v_eq, rounded to 1e-9 m: the rounding lets SUMO's
        network file (lane lengths with 10 decimals) hold the same ring exactly, so the two simulators do not
        differ by a ring 5e-11 m longer or shorter."""
        if sc.ring_length is not None:
            return round(float(sc.ring_length), 9)
        assert sc.v_eq is not None  # validated: a scenario gives v_eq or ring_length
        return round(sc.n_vehicles * (sc.human.equilibrium_gap(sc.v_eq) + sc.vehicle_length), 9)

    def spacing(self, sc):
        return sc.length / sc.n_vehicles

    def flow_length(self, sc):
        return sc.length

    def sumo_lanes(self, sc):
        return sc.sumo_edges

    def kernel_geometry(self, sc, length, lanes):
        return Lanes(length, sc.sumo_edges) if lanes else Ring(length)

    def initial_state(self, sc):
        """Equilibrium spacing, vehicle i at (L/n)(n-1-i), all at the equilibrium speed; then the perturbation."""
        n = sc.n_vehicles
        x = sc.spacing * (n - 1 - np.arange(n, dtype=float))
        v = np.full(n, sc.equilibrium_speed)
        j = sc.perturb_vehicle % n
        x[j] += sc.perturb_position
        v[j] += sc.perturb_speed
        return x, v

    def flavour_positions(self, sc, x):
        return lanes.ring_to_lanes(x, sc.length, sc.sumo_edges)[1]

    def sumo_positions(self, sc, x, ring_coordinates):
        if ring_coordinates:
            return np.mod(x, sc.length)
        return lanes.lanes_to_ring(x, sc.length / sc.sumo_edges, sc.sumo_edges)

    def even_avs(self, sc):
        n = sc.n_vehicles
        return np.array(sorted({int(round(j * n / sc.n_av)) % n for j in range(sc.n_av)}), dtype=int)

    def random_avs(self, sc):
        rng = np.random.default_rng(sc.av_seed)
        return np.sort(rng.choice(sc.n_vehicles, size=sc.n_av, replace=False)).astype(int)

    def describe(self, sc):
        return f"ring L={sc.length:.3f} m"

    def seam(self, sc):
        return sc.length

    def pinned_length(self, sc):
        return {"ring_length": sc.length, "v_eq": None}


class RoadGeometry(Geometry):
    """An open road of one straight lane: vehicle 0 leads, driving the speed profile ``leader_speeds`` (the
    disturbance); the others follow at the equilibrium spacing of v_eq, with no perturbation."""

    name = "road"
    position_label = "position along the road [m]"
    driven = (0,)
    periodic = False

    def length(self, sc):
        """road_length, or the length the run needs (:meth:`length_needed`) rounded up to 10 m."""
        if sc.road_length is not None:
            return round(float(sc.road_length), 9)
        return float(10.0 * math.ceil(self.length_needed(sc) / 10.0))

    def length_needed(self, sc) -> float:
        """The road the run needs [m]: the platoon's extent, the leader's distance over the run, a margin."""
        v = sc.leader_speeds()
        # forward Euler moves by the old speeds, SUMO's Euler by the new ones, ballistic by their mean
        travelled = max(float(np.sum(v[1:])), float(np.sum(v[:-1]))) * sc.dt
        return (sc.n_vehicles - 1) * sc.spacing + travelled + ROAD_MARGIN

    def spacing(self, sc):
        assert sc.v_eq is not None
        return sc.human.equilibrium_gap(sc.v_eq) + sc.vehicle_length

    def flow_length(self, sc):
        """The platoon's initial extent: n equilibrium spacings."""
        return sc.n_vehicles * sc.spacing

    def sumo_lanes(self, sc):
        return 1

    def lead_profile(self, sc):
        return sc.leader_speeds()

    def kernel_geometry(self, sc, length, lanes):
        return RoadLanes(length, sc.leader_speeds()) if lanes else Road(length, sc.leader_speeds())

    def initial_state(self, sc):
        """The ring's spacing behind the leader, the leader at its profile's first speed."""
        n = sc.n_vehicles
        x = sc.spacing * (n - 1 - np.arange(n, dtype=float))
        v = np.full(n, sc.equilibrium_speed)
        v[0] = sc.leader_speeds()[0]
        return x, v

    def even_avs(self, sc):
        """The middle of n_av equal blocks of followers 1 .. n-1."""
        n = sc.n_vehicles
        return np.array(sorted({1 + (2 * j + 1) * (n - 1) // (2 * sc.n_av) for j in range(sc.n_av)}), dtype=int)

    def random_avs(self, sc):
        rng = np.random.default_rng(sc.av_seed)
        return np.sort(1 + rng.choice(sc.n_vehicles - 1, size=sc.n_av, replace=False)).astype(int)

    def extra_metrics(self, V, G):
        from .metrics import platoon

        return {"platoon": platoon(V, G)}

    def describe(self, sc):
        return f"road {sc.length:g} m, leader {sc.leader_profile}"

    def pinned_length(self, sc):
        return {"road_length": sc.length}


def _road_start(sc: Scenario, need) -> None:
    need(
        not sc.stale_initial_headway, "stale_initial_headway", "reproduces the paper's ring start only; set it to false"
    )


def _road_avs(sc: Scenario, need) -> None:
    need(
        sc.av_placement != "indices" or not set(sc.geo.driven) & set(sc.av_indices),
        "av_indices",
        "vehicle 0 leads the road on its speed profile; the AVs are among vehicles 1 ..",
    )


def _leader_low_speed(sc: Scenario, need) -> None:
    if sc.leader_profile in LEADER_PROFILES:
        assert sc.v_eq is not None
        need(
            sc.leader_low_speed < sc.v_eq,
            "leader_low_speed",
            f"must be in [0, v_eq = {sc.v_eq:g}) m/s (got {sc.leader_low_speed!r})",
        )


def _leader_profile(sc: Scenario, need) -> None:
    if sc.leader_profile in LEADER_PROFILES:
        return
    need(
        sc.leader_profile.endswith(".csv"),
        "leader_profile",
        f"must be one of {', '.join(LEADER_PROFILES)} or a .csv file of time_s,speed_mps (got {sc.leader_profile!r})",
    )
    top = max(float(np.max(sc.leader_speeds())), 0.0)
    need(
        top <= sc.lane_speed,
        "leader_profile",
        f"{sc.leader_profile}: speeds must not exceed lane_speed = {sc.lane_speed:g} m/s (got {top:g})",
    )


def _road_length(sc: Scenario, need) -> None:
    if sc.road_length is not None:
        road = sc.geo
        assert isinstance(road, RoadGeometry)
        needed = road.length_needed(sc)
        need(
            sc.road_length >= needed,
            "road_length",
            f"must be >= {needed:.1f} m for this run: the platoon, the leader's distance over the "
            f"{sc.warmup_steps + sc.horizon_steps} steps and {ROAD_MARGIN:g} m ahead (got {sc.road_length!r})",
        )


# the road's checks beyond its fields' own (scenario.SCENARIO_FIELDS): the scenario's validator runs them last
RoadGeometry.rules = (
    Rule(("stale_initial_headway",), "false (the paper's start is a ring's)", _road_start),
    Rule(("av_indices",), "no AV at vehicle 0, the leader", _road_avs),
    Rule(("leader_low_speed",), "stop-and-go: < v_eq", _leader_low_speed),
    Rule(
        ("leader_profile",),
        f"{' or '.join(LEADER_PROFILES)}, or a .csv file of time_s,speed_mps whose speeds stay <= lane_speed",
        _leader_profile,
    ),
    Rule(
        ("road_length",),
        f">= the platoon's extent + the leader's distance over the run + {ROAD_MARGIN:g} m",
        _road_length,
    ),
)


GEOMETRIES: dict[str, Geometry] = {g.name: g for g in (RingGeometry(), RoadGeometry())}
