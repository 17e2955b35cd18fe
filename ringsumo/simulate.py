"""The internal ring simulator: vectorised state arrays, one flavour's step, humans on IDM, AVs on a controller.

State is two arrays, positions x [m] (unwrapped: they grow without bound, so gaps are smooth) and speeds
v [m/s], of shape (n,) or (B, n) for a batch. Vehicle i follows vehicle i-1; vehicle 0 follows n-1 across
the ring seam. The public entry points are :func:`run` (warm-up, AV placement, horizon) and
:class:`RingSystem` (the map the adjoint differentiates).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import lanes
from .dynamics import get_flavour
from .errors import ConfigError
from .models.controllers import IDM_FORMS, ControllerSpec, get_controller
from .models.idm import libm_pow
from .scenario import Scenario


@dataclass(frozen=True, eq=False)
class RingSystem:
    """Everything one step needs: ring geometry, human IDM, flavour, AV indices and the controller functions."""

    n: int
    ring_length: float | np.ndarray  # [m]; (B, 1) for a batch of rings
    vehicle_length: float  # [m]
    dt: float  # [s]
    human_params: tuple  # (v0, T, s0, a, b), floats or (B, 1) arrays
    delta: float
    flavour_name: str
    av_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    controller: str = "none"
    edges: int = 0  # > 0 (sumo flavours): SUMO's lanes; positions are lane positions, SUMO's gap arithmetic
    per_av: bool = False  # each AV its own parameter vector: p holds k*P values, AV by AV (Scenario.av_policy)

    def __post_init__(self):
        fl = get_flavour(self.flavour_name)
        object.__setattr__(self, "_flavour", fl)
        f, fp = IDM_FORMS[fl.IDM_FORM]
        object.__setattr__(self, "_idm", f)
        object.__setattr__(self, "_idm_partials", fp)
        lead = np.roll(np.arange(self.n), 1)
        object.__setattr__(self, "lead", lead)  # lead[i] = index of vehicle i's leader
        object.__setattr__(self, "follower", np.roll(np.arange(self.n), -1))  # follower[j]: whose leader j is
        seam = np.zeros(self.n)
        seam[0] = 1.0
        object.__setattr__(self, "_seam", seam * self.ring_length)
        if self.edges and not fl.NEXT_EDGE_ANTICIPATION:
            object.__setattr__(self, "edges", 0)
        # sumo flavours: positions are lane positions on `edges` equal lanes (see ringsumo.lanes)
        object.__setattr__(self, "lane_length", self.ring_length / self.edges if self.edges else None)
        spec = get_controller(self.controller)
        has_ctrl = spec.name != "none" and len(self.av_idx) > 0
        # the controller's own parameter count; spec.n_params is what p holds (k times P for per-AV)
        object.__setattr__(self, "controller_n_params", spec.n_params)
        if has_ctrl and self.per_av:
            spec = spec.per_av(self.av_idx)
        object.__setattr__(self, "spec", spec)
        object.__setattr__(self, "has_controller", has_ctrl)
        if has_ctrl:
            ca, cp = spec.functions(fl.IDM_FORM, self.delta)
            object.__setattr__(self, "_ctrl", ca)
            object.__setattr__(self, "_ctrl_partials", cp)

    @classmethod
    def from_scenario(cls, sc: Scenario, controller: str = "none", av_idx=()) -> "RingSystem":
        h = sc.human
        return cls(n=sc.n_vehicles, ring_length=sc.length, vehicle_length=sc.vehicle_length, dt=sc.dt,
                   human_params=(h.v0, h.T, h.s0, h.a, h.b), delta=h.delta, flavour_name=sc.flavour,
                   av_idx=np.asarray(av_idx, dtype=int), controller=controller, edges=sc.sumo_edges,
                   per_av=sc.av_policy == "per-av")

    @classmethod
    def batch(cls, scenarios, controller: str = "none", av_idx=()) -> "RingSystem":
        """One system for B scenarios advanced in one set of (B, n) arrays: ring length and human parameters
        may differ per scenario; vehicle count, step, flavour, SUMO edges, AV policy and indices must be shared."""
        first = scenarios[0]
        for sc in scenarios[1:]:
            for f in ("n_vehicles", "dt", "flavour", "vehicle_length", "sumo_edges", "av_policy"):
                if getattr(sc, f) != getattr(first, f):
                    raise ConfigError(f"scenario.{f}", f"must be the same in a batch ({getattr(sc, f)!r} vs {getattr(first, f)!r})")
            if sc.human.delta != first.human.delta:
                raise ConfigError("scenario.human.delta", "must be the same in a batch")

        def column(values):
            return np.asarray(values, dtype=float)[:, None]

        hp = tuple(column([getattr(sc.human, k) for sc in scenarios]) for k in ("v0", "T", "s0", "a", "b"))
        return cls(n=first.n_vehicles, ring_length=column([sc.length for sc in scenarios]),
                   vehicle_length=first.vehicle_length, dt=first.dt, human_params=hp, delta=first.human.delta,
                   flavour_name=first.flavour, av_idx=np.asarray(av_idx, dtype=int), controller=controller,
                   edges=first.sumo_edges, per_av=first.av_policy == "per-av")

    @property
    def flavour(self):
        return self._flavour

    # -- the map -----------------------------------------------------------------------------------
    def gaps(self, x):
        """Bumper-to-bumper gap to the leader [m]: leader's rear bumper minus own front bumper, on the ring.

        Sumo flavours: the gap as SUMO's vehicle.getLeader reports it (plus minGap), which feeds the AVs."""
        if self.edges:
            g = lanes.getleader_gap(x, x[..., self.lead], self.lane_length, self.vehicle_length, self.human_params[2])
            return lanes.overtaken_negative(g, self.lane_length, self.vehicle_length)
        return x[..., self.lead] - x - self.vehicle_length + self._seam

    def gaps_vjp(self, lg):
        """Pull dF/dgap back to dF/dx: gap_i = x_lead(i) - x_i (+ a constant)."""
        return lg[..., self.follower] - lg

    def _sumo_candidates(self, x):
        """SUMO's two follow candidates: the own-lane leader (where there is one) and the next lane's last car;
        and the leader geometry, which also gives the AVs' getLeader gap."""
        s0 = self.human_params[2]
        pl = x[..., self.lead]
        geo = lanes.leader_geometry(x, pl, self.vehicle_length)
        g_own, has_own = lanes.own_lane_gap(x, pl, self.lane_length, self.vehicle_length, s0, geo)
        far = lanes.next_lane_rearmost(x, self.lead, geo[0])
        g_next = lanes.next_lane_gap(x, np.take_along_axis(x, far, -1), self.lane_length, self.vehicle_length, s0)
        return g_own, has_own, far, g_next, geo

    def accel(self, x, v, p=None):
        vl = v[..., self.lead]
        if self.edges:
            g_own, has_own, far, g_next, geo = self._sumo_candidates(x)
            free = libm_pow(v / self.human_params[0], self.delta)  # the same for both leaders
            a_own = self._idm(g_own, v, vl, *self.human_params, self.delta, free)
            a_next = self._idm(g_next, v, np.take_along_axis(v, far, -1), *self.human_params, self.delta, free)
            a = np.where(has_own, np.minimum(a_own, a_next), a_next)
            if self.has_controller:
                g = lanes.overtaken_negative(lanes.getleader_gap(x, x[..., self.lead], self.lane_length,
                                                                 self.vehicle_length, self.human_params[2], geo),
                                             self.lane_length, self.vehicle_length)
        else:
            g = self.gaps(x)
            a = self._idm(g, v, vl, *self.human_params, self.delta)
        if self.has_controller:
            i = self.av_idx
            if len(i) == 1 and a.ndim == 1 and p.ndim == 1 and a.dtype.kind == "f":
                j = int(i[0])  # one AV, one parameter set: the controller runs on scalars (see models._piecewise)
                a[j] = self._ctrl(g[j], v[j], vl[j], p)
            else:
                a[..., i] = self._ctrl(g[..., i], v[..., i], vl[..., i], self._per_vehicle(p))
        return a

    def _per_vehicle(self, p):
        """Per-AV parameters as (1 or B, k, P), one row per AV, so each AV's column reads its own row
        (the leading axis keeps them apart from a batch (B, P) of shared parameter sets)."""
        if self.per_av:
            return p.reshape((p.shape[:-1] or (1,)) + (len(self.av_idx), self.controller_n_params))
        return p

    def param_grad(self, w):
        """dF/dp from the per-AV contributions w [..., k, P]: summed over the AVs when they share p."""
        if self.per_av:
            return w.reshape(w.shape[:-2] + (w.shape[-2] * w.shape[-1],))
        return w.sum(axis=-2)

    def controller_accel(self, gap, v, vl, p):
        """The AV controller's acceleration from gap, own and leader speed: the function the SUMO coupling
        calls, the same one :meth:`accel` applies inside the internal simulator."""
        a = self._ctrl(gap, v, vl, self._per_vehicle(np.asarray(p)))
        return a.reshape(np.shape(gap)) if self.per_av and np.ndim(p) == 1 else a

    def step(self, x, v, p=None):
        x1, v1 = self._flavour.step(x, v, self.accel(x, v, p), self.dt)
        return self.rebase(x1), v1

    def rebase(self, x):
        """Keep positions small, for rounding-level agreement with SUMO (whose lane positions stay below the
        lane length).

        Sumo flavours: a vehicle past the end of its lane moves onto the next (ringsumo.lanes.wrap).
        Otherwise positions stay unwrapped within a ring (gaps are plain differences and an overtaking shows as a
        negative gap) and the whole ring shifts back by L once its last vehicle has done a lap. Both are
        translations: no gap and no derivative changes.
        """
        if self.edges:
            return lanes.wrap(x, self.lane_length)
        if x.ndim == 1:  # the common case, without array calls
            if x[-1].real >= self.ring_length:
                x = x - self.ring_length
            return x
        tail = x[..., self.n - 1:]
        done = (tail.real if np.iscomplexobj(tail) else tail) >= self.ring_length
        if np.any(done):
            x = x - np.where(done, self.ring_length, 0.0)
        return x

    def ring_positions(self, X):
        """Recorded positions as ring coordinates in [0, L), for plots and comparisons."""
        if self.edges:
            return lanes.lanes_to_ring(X, self.lane_length, self.edges)
        return np.mod(X, self.ring_length)

    def accel_partials(self, x, v, p=None):
        """Partials of the accelerations at state (x, v): (a, da/dgap, da/dv, da/dv_ref, da/dp [..., k, P], ref).

        Each vehicle's acceleration depends on one reference vehicle ahead: its leader, or, for SUMO's humans,
        the next lane's rearmost vehicle where that branch of the minimum is active. ``ref`` gives its index
        (None: always the leader); every gap is x_ref - x_i plus a constant.
        """
        g = self.gaps(x)
        vl = v[..., self.lead]
        ref = None
        if self.edges:
            g_own, has_own, far, g_next, _ = self._sumo_candidates(x)
            a, dg, dv, dvl, _ = self._idm_partials(g_own, v, vl, *self.human_params, self.delta)
            af, dgf, dvf, dvlf, _ = self._idm_partials(g_next, v, np.take_along_axis(v, far, -1),
                                                        *self.human_params, self.delta)
            use = ~has_own | (af < a)
            a, dg, dv, dvl = (np.where(use, u, w) for u, w in ((af, a), (dgf, dg), (dvf, dv), (dvlf, dvl)))
            ref = np.where(use, far, self.lead)
        else:
            a, dg, dv, dvl, _ = self._idm_partials(g, v, vl, *self.human_params, self.delta)
        dp = None
        if self.has_controller:
            i = self.av_idx
            ca, cg, cv, cvl, dp = self._ctrl_partials(g[..., i], v[..., i], vl[..., i], self._per_vehicle(p))
            a[..., i], dg[..., i], dv[..., i], dvl[..., i] = ca, cg, cv, cvl
            if ref is not None:
                ref[..., i] = self.lead[i]
        return a, dg, dv, dvl, dp, ref


# -- initial state, warm-up, AV placement --------------------------------------------------------
def initial_state(sc: Scenario):
    """The initial state in the flavour's coordinates: ring coordinates, or lane positions for the sumo
    flavours (the very values written into SUMO's routes as departPos)."""
    x, v = initial_ring_state(sc)
    if get_flavour(sc.flavour).NEXT_EDGE_ANTICIPATION:
        _, x = lanes.ring_to_lanes(x, sc.length, sc.sumo_edges)
    return x, v


def initial_ring_state(sc: Scenario):
    """Equilibrium spacing, vehicle i at (L/n)(n-1-i), all at the equilibrium speed; then the perturbation."""
    n = sc.n_vehicles
    x = sc.spacing * (n - 1 - np.arange(n, dtype=float))
    v = np.full(n, sc.equilibrium_speed)
    j = sc.perturb_vehicle % n
    x[j] += sc.perturb_position
    v[j] += sc.perturb_speed
    return x, v


def place_avs(sc: Scenario, v_end_of_warmup) -> np.ndarray:
    """Indices of the AVs, sorted.

    tail-of-jam: among the slowest vehicles at the end of warm-up, the one with the highest index
    (furthest upstream in the initial order), as in Keane & Gao's experiment.
    """
    n = sc.n_vehicles
    if sc.av_placement == "indices":
        return np.array(sorted(sc.av_indices), dtype=int)
    if sc.av_placement == "tail-of-jam":
        v = np.asarray(v_end_of_warmup)
        slowest = np.flatnonzero(v <= v.min() + 1e-9)
        return np.array([slowest.max()], dtype=int)
    if sc.av_placement == "even":
        return np.array(sorted({int(round(j * n / sc.n_av)) % n for j in range(sc.n_av)}), dtype=int)
    if sc.av_placement == "random":
        rng = np.random.default_rng(sc.av_seed)
        return np.sort(rng.choice(n, size=sc.n_av, replace=False)).astype(int)
    raise ConfigError("scenario.av_placement", f"unknown placement {sc.av_placement!r}")


def rollout(system: RingSystem, x0, v0, steps: int, p=None, record: bool = True):
    """Advance ``steps`` steps. With record, returns arrays (steps+1, ..., n) including the initial state;
    otherwise the final (x, v). Positions come back rebased (see RingSystem.rebase): compare them modulo L."""
    x, v = batch_state(x0, v0, p)
    dtype = x.dtype
    if not record:
        for _ in range(steps):
            x, v = system.step(x, v, p)
        return x, v
    X = np.empty((steps + 1,) + x.shape, dtype=dtype)
    V = np.empty_like(X)
    X[0], V[0] = x, v
    for t in range(steps):
        x, v = system.step(x, v, p)
        X[t + 1], V[t + 1] = x, v
    return X, V


def batch_state(x0, v0, p=None):
    """Copies of the state as arrays, complex if p is (complex step), broadcast to (B, n) for p of shape (B, P)."""
    dtype = np.result_type(x0, v0, p if p is not None else 0.0, float)
    x, v = np.array(x0, dtype=dtype), np.array(v0, dtype=dtype)
    if p is not None and np.ndim(p) == 2 and x.ndim == 1:
        B = np.shape(p)[0]
        x, v = np.tile(x, (B, 1)), np.tile(v, (B, 1))
    return x, v


@dataclass(frozen=True)
class Warmup:
    """The human-only warm-up: its final state hands over to the controller."""

    x: np.ndarray
    v: np.ndarray
    av_idx: np.ndarray
    min_gap: float
    first_collision: tuple[int, int] | None  # (step, vehicle) of the first gap <= 0, if any


def warmup_rollout(sc: Scenario, record: bool = False):
    """The human-only warm-up from the scenario's initial state: recorded (steps+1, n) arrays, or the final state."""
    system = RingSystem.from_scenario(sc)
    x, v = initial_state(sc)
    if sc.warmup_steps == 0:
        return (x[None], v[None]) if record else (x, v)
    a = system.accel(x, v)
    if sc.stale_initial_headway:
        # the perturbed vehicle's follower still sees the equilibrium headway in the first step (see Scenario)
        f = (sc.perturb_vehicle + 1) % sc.n_vehicles
        g = system.gaps(x)[f] - sc.perturb_position
        a[f] = system._idm(g, v[f], v[system.lead[f]], *system.human_params, system.delta)
    x1, v1 = system.flavour.step(x, v, a, sc.dt)
    x1 = system.rebase(x1)
    if not record:
        return rollout(system, x1, v1, sc.warmup_steps - 1, record=False)
    X, V = rollout(system, x1, v1, sc.warmup_steps - 1)
    return np.concatenate([x[None], X]), np.concatenate([v[None], V])


_WARMUP_CACHE: dict = {}


def warmup(sc: Scenario) -> Warmup:
    """Run (and memoise: it does not depend on the controller) the human-only warm-up of a scenario."""
    key = sc.replace(av_policy="shared", horizon_steps=1)  # fields the warm-up does not read
    if key in _WARMUP_CACHE:
        return _WARMUP_CACHE[key]
    X, V = warmup_rollout(sc, record=True)
    system = RingSystem.from_scenario(sc)
    G = system.gaps(X)
    bad = np.argwhere(G <= 0)
    first = (int(bad[0, 0]), int(bad[0, 1])) if len(bad) else None
    w = Warmup(X[-1].copy(), V[-1].copy(), place_avs(sc, V[-1]), float(G.min()), first)
    if len(_WARMUP_CACHE) > 64:
        _WARMUP_CACHE.clear()
    _WARMUP_CACHE[key] = w
    return w


@dataclass(frozen=True, eq=False)
class Run:
    """A controlled horizon: recorded states (steps+1, n), gaps, and what produced them."""

    scenario: Scenario
    controller: str
    params: np.ndarray
    av_idx: np.ndarray
    x: np.ndarray
    v: np.ndarray
    gaps: np.ndarray
    warmup: Warmup
    system: RingSystem

    @property
    def ring_x(self):
        """Positions as ring coordinates in [0, L) (lane positions are converted), for plots."""
        return self.system.ring_positions(self.x)


def scenario_spec(sc: Scenario, controller: str) -> ControllerSpec:
    """The controller's parameter vector as this scenario lays it out: the controller's own, or one per AV
    (av_policy = "per-av", which needs the AVs' indices and so the warm-up)."""
    if sc.av_policy == "per-av" and controller != "none":
        # only the tail-of-jam placement needs the warm-up to know where the AVs are
        av_idx = warmup(sc).av_idx if sc.av_placement == "tail-of-jam" else place_avs(sc, None)
        return get_controller(controller).per_av(av_idx)
    return get_controller(controller)


def resolve_params(sc: Scenario, controller: str, params=None) -> np.ndarray:
    spec = scenario_spec(sc, controller)
    if params is None:
        return np.asarray(spec.default_params, dtype=float)
    return spec.check_params(params)


def horizon_system(sc: Scenario, controller: str = "none", av_idx=None) -> RingSystem:
    if av_idx is None:
        av_idx = warmup(sc).av_idx
    return RingSystem.from_scenario(sc, controller, av_idx)


def run(sc: Scenario, controller: str = "none", params=None) -> Run:
    """Warm up with humans only, place the AVs, then run the horizon under ``controller``."""
    p = resolve_params(sc, controller, params)
    w = warmup(sc)
    system = horizon_system(sc, controller, w.av_idx)
    X, V = rollout(system, w.x, w.v, sc.horizon_steps, p)
    return Run(sc, controller, p, w.av_idx, X, V, system.gaps(X), w, system)


# -- re-exported spec helpers -----------------------------------------------------------------------
__all__ = ["RingSystem", "ControllerSpec", "initial_state", "place_avs", "rollout", "warmup", "run", "Run",
           "Warmup", "horizon_system", "resolve_params", "scenario_spec"]
