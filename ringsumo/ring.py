"""The internal ring simulator: a system (geometry, humans, flavour, AVs and their controller), the horizon
problem (system, start state, steps), and the runs built from a scenario: warm-up, AV placement, horizon.

State is two arrays, positions x [m] and speeds v [m/s], of shape (n,) or (B, n) for a batch. Vehicle i
follows vehicle i-1; vehicle 0 follows n-1 across the ring seam. Every step runs in the compiled core
(ringsumo.kernels); this module builds their one input, the record of the rings (RingSystem.rings), and hands
it over.
"""

from __future__ import annotations

import copy
import functools

import numpy as np

from . import cut_ins as cut_ins_mod
from . import kernels, soa
from . import lanes as lanes_mod
from ._jit import specialised
from .dynamics import get_flavour
from .errors import ConfigError
from .geometry import Lanes, Ring, Road, RoadLanes  # the kernels' geometries, beside the shapes that build them
from .models import eidm
from .models import energy as energy_model
from .models.controllers import ControllerSpec, functions, get_controller
from .models.idm import ACTION, EIDM, FORMS, KRAUSS, human_accel
from .scenario import Scenario


def _array(a, dtype=float):
    """A C-contiguous, writeable array: the one memory layout the kernels are compiled for."""
    return np.require(a, dtype, ["C", "W"])


# -- the parameter layout: one place that knows shared, per-AV and batched parameter vectors ---------------
class ParamLayout:
    """How a parameter vector maps onto the AVs. The kernels take one row of controller parameters per AV,
    (B, k, P); a user gives (P,) shared by all AVs or (k*P,) per AV (av_policy = "per-av", AV by AV), either
    one vector or a batch (B, ...) of them."""

    def __init__(self, n_controller_params: int, k: int, per_av: bool):
        self.P, self.k, self.per_av = n_controller_params, k, per_av
        self.n_params = k * n_controller_params if per_av else n_controller_params

    def expand(self, p):
        """(array (B, k, P), batched): the parameter rows of every AV; dtype float, or complex if p is."""
        if self.P == 0 or self.k == 0:
            return np.zeros((1, self.k, 0)), p is not None and np.ndim(p) == 2
        p = np.asarray(p)
        p = p.astype(complex if np.iscomplexobj(p) else float, copy=False)
        batched = p.ndim == 2
        p2 = p if batched else p[None]
        if p2.shape[-1] != self.n_params:
            raise ConfigError("params", f"takes {self.n_params} values, got {p2.shape[-1]}")
        if self.per_av:
            return np.ascontiguousarray(p2.reshape(p2.shape[0], self.k, self.P)), batched
        return np.ascontiguousarray(np.repeat(p2[:, None, :], self.k, axis=1)), batched

    def reduce(self, G):
        """dF/dp in the user's layout from the per-AV contributions (B, k, P): summed over AVs that share p."""
        if self.per_av:
            return G.reshape(G.shape[0], -1)
        return G.sum(axis=1)


class RingSystem:
    """Everything one step needs: geometry, each vehicle's IDM, flavour, AV indices and the controller.

    A system may describe a batch of B rings (RingSystem.batch): their lengths and human parameters may differ;
    vehicle count, step, flavour, geometry kind and AVs are shared."""

    def __init__(
        self,
        n: int,
        dt: float,
        vehicle_length: float,
        flavour: str,
        geometry: Ring,
        humans,
        av_idx=(),
        controller: str = "none",
        per_av: bool = False,
        energy_weight: float = 0.0,
        emission_class: str = energy_model.DEFAULT_CLASS,
        safety: tuple[float, float, float] | None = None,
        brake: tuple[float, float] = (0.0, 4.5),
        human_model: str = "idm",
        dawdle=(0.0, 0.0),
        ttc: tuple[float, float] = (0.0, 1.5),
        action_steps=1,
        eidm_noise=(0.0, 0.0, 0.0),
    ):
        """``energy_weight`` [1/g] and ``emission_class``: the loss's energy term (Scenario.energy_weight).
        ``safety``: (b [m/s^2], s [m], tau [s]) of the safety layer round the controller (Scenario.safety,
        ringsumo.models.safety), or None. ``brake``: (weight [s^4/m^2], deceleration [m/s^2]) of the loss's
        hard-braking term (Scenario.brake_weight, brake_decel); ``ttc``: (weight [m^2/s^4], threshold [s]) of its
        time-to-collision term (Scenario.ttc_weight, ttc_min). ``action_steps``: the steps between the humans'
        decisions (Scenario.action_steps; one per ring or one for all), read where ``human_model`` is
        ``idm-action``. ``eidm_noise``: EIDM humans' (sigmaleader, sigmagap, sigmaerror) (Scenario.eidm_noise; (3,)
        or (B, 3)), their numbers seeded by ``dawdle``'s seed."""
        self.safety = None if safety is None else tuple(float(x) for x in safety)
        self.n, self.dt, self.vehicle_length = int(n), float(dt), float(vehicle_length)
        # the record's energy field (kernels.Rings.energy): the fuel's weight, the class's fuel row, then the
        # hard-braking term's weight and deceleration (optimizer.loss.step_terms), then the time-to-collision
        # term's weight and threshold (optimizer.loss.state_terms)
        self.energy = _array(
            np.concatenate(
                [[energy_weight], energy_model.get_class(emission_class).table[energy_model.FUEL], brake, ttc]
            )
        )
        assert self.energy.shape == (kernels.LOSS_TERMS,)  # the kernels read it by position
        self.flavour = get_flavour(flavour)
        # the humans' model: the flavour's IDM form, SUMO's Krauss, SUMO's IDM with an action step or SUMO's EIDM
        # (Scenario.human_model)
        self.human_model = human_model
        self.form = FORMS[human_model if human_model in ("krauss", "idm-action", "eidm") else self.flavour.IDM_FORM]
        self.action_steps = np.atleast_1d(np.asarray(action_steps, dtype=np.int64))
        self.plans_speeds = self.form in (KRAUSS, ACTION, EIDM)  # the step takes next speeds (kernels.advance)
        self.idm_form = FORMS[self.flavour.IDM_FORM]  # the IDM an AV's "idm" controller drives
        # Krauss humans' dawdling: (sigma, seed) of each ring, (2,) or (B, 2) (kernels.Rings.dawdle)
        self.dawdle = np.atleast_2d(np.asarray(dawdle, dtype=float))
        self.eidm_noise = np.atleast_2d(np.asarray(eidm_noise, dtype=float))
        self.geometry = geometry
        hp = np.asarray(humans, dtype=float)  # (n, 6) or (B, n, 6): v0, T, s0, a, b, delta per vehicle
        self.humans = _array(hp[None] if hp.ndim == 2 else hp)
        self.batched = self.humans.shape[0] > 1 or geometry.ring_length.size > 1
        self.av_idx = np.asarray(av_idx, dtype=np.int64).reshape(-1)
        own = get_controller(controller)
        self.has_controller = own.name != "none" and self.av_idx.size > 0
        self.controller = own
        self.spec: ControllerSpec = own.per_av(self.av_idx) if (self.has_controller and per_av) else own
        self.layout = ParamLayout(own.n_params, self.av_idx.size, per_av)
        # the AVs the controller drives (the kernels' AV list): empty without a controller, so that every
        # vehicle drives as a human
        self.controlled_avs = self.av_idx if self.has_controller else np.zeros(0, np.int64)
        # what the kernels are compiled for (kernels.Choice): chosen here, once; every kernel call below runs
        # the kernel of this choice (kernel[self.choice])
        self.choice = kernels.Choice(self.flavour.CODE, self.form, geometry.code)
        kernels.check_choice(self.choice)

    @staticmethod
    def geometry_of(sc: Scenario, ring_length=None, lanes: bool | None = None) -> Ring:
        """The scenario's geometry: SUMO's lanes for the sumo flavours (or lanes=True: SUMO's own positions)."""
        L = sc.length if ring_length is None else ring_length
        return sc.geo.kernel_geometry(sc, L, get_flavour(sc.flavour).LANES if lanes is None else lanes)

    @classmethod
    def from_scenario(
        cls, sc: Scenario, controller: str = "none", av_idx=(), geometry: Ring | None = None
    ) -> "RingSystem":
        return cls(
            sc.n_vehicles,
            sc.dt,
            sc.vehicle_length,
            sc.flavour,
            geometry or cls.geometry_of(sc),
            sc.internal_human_table(),
            av_idx,
            controller,
            sc.av_policy == "per-av",
            sc.energy_weight,
            sc.emission_class,
            sc.safety_numbers,
            (sc.brake_weight, sc.brake_decel),
            sc.human_model,
            sc.dawdle,
            (sc.ttc_weight, sc.ttc_min),
            sc.action_steps,
            sc.eidm_noise,
        )

    @classmethod
    def batch(cls, scenarios, controller: str = "none", av_idx=()) -> "RingSystem":
        """One system for B scenarios advanced together: ring length and human parameters may differ per
        scenario; vehicle count, step, flavour, SUMO edges, AV policy and indices must be shared."""
        first = scenarios[0]
        for sc in scenarios[1:]:
            for f in (
                "n_vehicles",
                "dt",
                "flavour",
                "vehicle_length",
                "sumo_edges",
                "av_policy",
                "geometry",
                "energy_weight",  # the loss's energy term is one for the batch (kernels.Rings.energy)
                "emission_class",
                "safety_numbers",  # one controller function for the batch
                "brake_weight",
                "brake_decel",
                "ttc_weight",
                "ttc_min",
                "human_model",  # one kernel choice for the batch
            ):
                if getattr(sc, f) != getattr(first, f):
                    raise ConfigError(
                        f"scenario.{f}", f"must be the same in a batch ({getattr(sc, f)!r} vs {getattr(first, f)!r})"
                    )
        lead = first.geo.lead_profile(first)
        if lead is not None and any(not np.array_equal(sc.geo.lead_profile(sc), lead) for sc in scenarios):
            raise ConfigError("scenario.leader_profile", "must be the same in a batch (one leader drives them all)")
        hp = np.stack([sc.internal_human_table() for sc in scenarios])
        geo = cls.geometry_of(first, [sc.length for sc in scenarios])
        return cls(
            first.n_vehicles,
            first.dt,
            first.vehicle_length,
            first.flavour,
            geo,
            hp,
            av_idx,
            controller,
            first.av_policy == "per-av",
            first.energy_weight,
            first.emission_class,
            first.safety_numbers,
            (first.brake_weight, first.brake_decel),
            first.human_model,
            [sc.dawdle for sc in scenarios],
            (first.ttc_weight, first.ttc_min),
            [sc.action_steps for sc in scenarios],
            [sc.eidm_noise for sc in scenarios],
        )

    # -- the kernels' input: one record ----------------------------------------------------------------------
    def rings(self, P, t0: int = 0, held=None, cut_ins=None, memory=None) -> kernels.Rings:
        """The record every kernel takes (ringsumo.kernels.Rings) for B = P.shape[0] rings under the AVs'
        parameter rows P (B, k, P), from step t0 of the run (where a road's leader profile starts): the one
        place it is built. Complex where P is (a complex step), with an external controller's functions
        compiled for complex numbers. ``held``: humans with an action step, their held accelerations at t0
        ((n,) or (B, n); None: none held, as at insertion). ``cut_ins``: the events (E, 4) of
        ringsumo.cut_ins ahead of the AVs, every ring the same (None: none). ``memory``: EIDM humans, what they
        remember at t0 (ringsumo.models.eidm's state, (n, WIDTH) or (B, n, WIDTH); None: as inserted on lane 0,
        for the kernels that read no memory)."""
        B = P.shape[0]
        av = self.controlled_avs
        kind = "complex" if np.iscomplexobj(P) else "real"
        if kind == "complex" and self.form == EIDM:
            raise ConfigError(
                "scenario.sumo.human_model",
                "EIDM humans run in real numbers only: the complex step and the adjoint do not differentiate them "
                "(their action points and stop list are discrete); use a gradient-free method (method = global)",
            )
        safe = self.safety is not None and av.size > 0
        accel, partials = functions(self.controller, self.idm_form, kind, safe)
        if av.size and P.shape[2] == self.layout.P:  # the row's appended inputs, not tuned
            more = []
            if self.controller.appends_delta:  # the humans' delta of the AV's vehicle (ControllerSpec.appends_delta)
                more.append(np.broadcast_to(self.humans[:, av, 5], (B, av.size))[..., None])
            if safe:  # the safety layer's (b, s, tau), after the controller's own inputs
                more.append(np.broadcast_to(np.asarray(self.safety), (B, av.size, 3)))
            if more:
                P = _array(np.concatenate([P, *(m.astype(P.dtype) for m in more)], axis=2), P.dtype)
        events = cut_ins_mod.NO_EVENTS if cut_ins is None else np.asarray(cut_ins, dtype=float)
        return kernels.Rings(
            dt=self.dt,
            length=self.vehicle_length,
            L=_array(np.broadcast_to(self.geometry.ring_length, (B,))),
            lane=_array(np.broadcast_to(self.geometry.lane_length, (B,))),
            hp=_array(np.broadcast_to(self.humans, (B,) + self.humans.shape[1:])),
            av=av,
            P=P,
            lead=_array(self.geometry.lead[t0:]),
            energy=self.energy,
            dawdle=_array(np.column_stack([np.broadcast_to(self.dawdle, (B, 2)), np.full(B, float(t0))])),
            action_steps=_array(np.broadcast_to(self.action_steps, (B,)), np.int64),
            held=self._held(B, held, P.dtype),
            **self._memory(B, memory),
            eidm_noise=_array(np.broadcast_to(self.eidm_noise, (B, 3))),
            cut_ins=_array(np.broadcast_to(events, (B,) + events.shape)),
            ctrl_a=accel,
            ctrl_p=partials,
        )

    def _held(self, B: int, held, dtype) -> np.ndarray:
        """The record's held accelerations (kernels.Rings.held): (B, n) for humans with an action step, (B, 0)
        for the others."""
        if self.form != ACTION:
            return np.zeros((B, 0), dtype)
        h = np.zeros(self.n) if held is None else np.asarray(held)
        return _array(np.broadcast_to(h, (B, self.n)), np.result_type(dtype, h.dtype))

    def _memory(self, B: int, memory) -> dict:
        """The record's EIDM memory (kernels.Rings.eidm0, .eidm): (B, n, WIDTH) for EIDM humans, the working
        copy a fresh array; (B, 0, WIDTH) for the others."""
        if self.form != EIDM:
            none = np.zeros((B, 0, eidm.WIDTH))
            return {"eidm0": none, "eidm": none}
        m = eidm.inserted(np.zeros(self.n, np.int64)) if memory is None else np.asarray(memory, dtype=float)
        m0 = _array(np.broadcast_to(m, (B, self.n, eidm.WIDTH)))
        return {"eidm0": m0, "eidm": m0.copy()}

    def _no_params(self, B: int, dtype=float):
        """Parameter rows for kernels that read none (gaps, command speeds, the leader): empty, of the
        computation's number type, so that they share the record type of the rollouts."""
        return np.zeros((B, self.layout.k, 0), dtype)

    @functools.cached_property
    def _one_ring(self) -> kernels.Rings:
        """Ring 0's record, real, from step 0, without parameters and without the controller's functions: built
        once, for the calls made once a step (the SUMO coupling's) and the warm-up's first step, which call no
        controller function. numba types a function value in Python on every call, which costs many times what
        handing over a record without one does (docs/benchmarks.md)."""
        return self.rings(self._no_params(1))._replace(ctrl_a=None, ctrl_p=None)

    def _batch_size(self, *arrays) -> int:
        sizes = {a.shape[0] for a in arrays if a.shape[0] > 1} | ({self.humans.shape[0]} if self.batched else set())
        sizes |= {self.geometry.ring_length.size} if self.geometry.ring_length.size > 1 else set()
        if len(sizes) > 1:
            raise ConfigError("batch", f"batch sizes differ: {sorted(sizes)}")
        return sizes.pop() if sizes else 1

    # -- the map, on single states or recorded ones --------------------------------------------------------
    def gaps(self, X):
        """Bumper-to-bumper gap of every vehicle to its leader [m], of a state (n,) / (B, n) or recorded
        states (T, n) / (T, B, n). Sumo flavours: the gap as SUMO's vehicle.getLeader reports it (plus minGap),
        which feeds the AVs; an overtaken leader shows as a negative gap."""
        X = np.asarray(X)
        single_ring = not self.batched and (X.ndim == 1 or X.ndim == 2)
        X3 = X.reshape((-1, 1, self.n)) if single_ring else (X[None] if X.ndim == 2 else X)
        dtype = complex if np.iscomplexobj(X) else float
        X3 = _array(X3, dtype)
        G = np.empty_like(X3)
        kernels.gaps[self.choice](self.rings(self._no_params(X3.shape[1], dtype)), X3, G)
        return G.reshape(X.shape)

    def kernel_input(self, x, v, p, t0: int = 0, v_prev=None, cut_ins=None, memory=None):
        """(record, x (B, n), v (B, n)) for the kernels: state and parameters broadcast to one batch size B
        and to one number type (complex where any of them is). ``v_prev``: the speeds one step before (v), from
        which humans with an action step take their held accelerations, (v - v_prev) / dt as SUMO derives them
        (None: nothing held). ``cut_ins``: the events ahead of the AVs (ringsumo.cut_ins; None: none).
        ``memory``: what EIDM humans remember at the state (:meth:`rings`; None: as just inserted, the lanes read
        from the positions, :func:`eidm_inserted`)."""
        P, _ = self.layout.expand(p if self.has_controller else None)
        dtype = complex if np.iscomplexobj(P) or np.iscomplexobj(x) or np.iscomplexobj(v) else float
        x2, v2 = (np.atleast_2d(np.asarray(a, dtype=dtype)) for a in (x, v))
        B = self._batch_size(x2, P)
        x2, v2 = (_array(np.broadcast_to(a, (B, self.n)), dtype) for a in (x2, v2))
        P = _array(np.broadcast_to(P, (B,) + P.shape[1:]), dtype)
        held = None if v_prev is None else (v2 - np.broadcast_to(np.asarray(v_prev, dtype), (B, self.n))) / self.dt
        if self.form == EIDM and memory is None:
            memory = np.stack([eidm_inserted(np.real(x)) for x in x2])
        return self.rings(P, t0, held, cut_ins, memory), x2, v2

    def accel(self, x, v, p=None, t: int = 0):
        """Every vehicle's acceleration [m/s^2] at state (x, v) (shape (n,) or (B, n)) at step t of the run;
        with Krauss humans, the mean acceleration of the step, (v' - v) / dt."""
        a = self.step_input(x, v, p, t)
        return (a - np.asarray(v)) / self.dt if self.plans_speeds else a

    def step_input(self, x, v, p=None, t: int = 0):
        """What the kernels' step takes at state (x, v): every vehicle's acceleration, or with Krauss humans
        (who plan speeds) every vehicle's next speed (ringsumo.kernels.advance)."""
        rings, x2, v2 = self.kernel_input(x, v, p, t)
        a = np.empty_like(x2)
        g = np.empty_like(x2)
        kernels.accelerations_at[self.choice](rings, x2, v2, 0, a, g)  # the record's leader profile starts at t
        return a.reshape(np.shape(x)) if np.ndim(x) == 1 and a.shape[0] == 1 else a

    def ring_positions(self, X):
        return self.geometry.ring_positions(X)

    # -- the AVs, driven from outside (the SUMO coupling) ---------------------------------------------------
    def controller_accel(self, gap, v, vl, p):
        """The AVs' accelerations from gap, own and leader speed (arrays (k,)), parameters p in the system's
        layout: the very controller code the internal simulator runs."""
        # a run of the coupling calls this every step with the same parameters: their record, and the kernel's
        # specialisation for it, are made once
        gap, v, vl = (_array(a) for a in (gap, v, vl))  # the types the specialisation is for
        key = np.asarray(p, dtype=float).tobytes()
        cached = self.__dict__.get("_controller_call")
        if cached is None or cached[0] != key:
            P, _ = self.layout.expand(p)
            rings = self.rings(_array(P[:1]))._replace(ctrl_p=None)
            cached = self._controller_call = (key, rings, specialised(kernels.controller_accel, rings, gap, v, vl))
        return cached[2](cached[1], gap, v, vl)

    def safety_binds(self, G, V, p, leader=None) -> float | None:
        """The share of the AVs' steps [-] in which the safety layer held the command below the controller's,
        over the states G, V (T, n) (bumper gaps and speeds; ``leader``: each vehicle's leader index (T, n),
        -1 for none, or None for the vehicle ahead on the ring); None without the layer or a controller."""
        if self.safety is None or not self.has_controller:
            return None
        from .models.safety import cap_numpy

        base = copy.copy(self)  # the same controller, outside the layer
        base.safety = None
        base.__dict__.pop("_controller_call", None)
        av = self.av_idx
        ahead = (av - 1) % self.n
        binds = total = 0
        for t in range(G.shape[0] - 1):  # the commands made in states 0 .. T-2
            lead = ahead if leader is None else leader[t, av]
            has = lead >= 0
            vl = np.where(has, V[t, np.maximum(lead, 0)], V[t, av])
            gap = np.where(has, G[t, av], float(self.geometry.ring_length[0]))  # alone on its lane: the coupling's
            a = base.controller_accel(gap, V[t, av], vl, p)
            binds += int(np.count_nonzero(cap_numpy(gap, V[t, av], vl, *self.safety) < a))
            total += av.size
        return binds / total if total else 0.0

    def lead_accel(self, v0, t: int):
        """A road's first vehicle's acceleration at step t of the run from speed v0 (0 on a ring): the kernels'
        own function, so the SUMO coupling hands SUMO the leader's command in the internal arithmetic."""
        return kernels.lead_accel_at[self.choice](self._one_ring, t, v0)

    def command_speed(self, v, a):
        """The speed the flavour's step gives for accelerations a (what SUMO's setSpeed is handed)."""
        v, a = _array(v), _array(a)
        call = self.__dict__.get("_command_call")
        if call is None:
            call = self._command_call = specialised(kernels.command_speeds[self.choice], self._one_ring, v, a)
        return call(self._one_ring, v, a)


class Horizon:
    """The horizon problem: a system, its start state (x0, v0) ((n,) or (B, n)) and a number of steps. What
    rollouts, the loss, the adjoint and the optimisers take."""

    def __init__(self, system: RingSystem, x0, v0, steps: int, t0: int = 0, v_prev=None, cut_ins=None, memory=None):
        """``t0``: the step of the run the horizon starts at (where a road's leader profile is read from).
        ``v_prev``: the speeds of the state before (x0, v0), where humans with an action step hold
        accelerations (None: nothing held, as right after insertion). ``cut_ins``: the events (E, 4) of cut-ins
        ahead of the controlled AVs (ringsumo.cut_ins; None: none). ``memory``: what EIDM humans remember at
        (x0, v0) (ringsumo.models.eidm's state: the warm-up's, Warmup.memory; None: as just inserted)."""
        self.system = system
        self.x0, self.v0 = np.asarray(x0), np.asarray(v0)
        self.v_prev = None if v_prev is None else np.asarray(v_prev)
        self.memory = None if memory is None else np.asarray(memory)
        self.steps, self.t0 = int(steps), int(t0)
        self.cut_ins = cut_ins_mod.NO_EVENTS if cut_ins is None else np.asarray(cut_ins, dtype=float)
        at = self.cut_ins[:, 0]
        if self.cut_ins.shape[1:] != (4,) or np.any(np.diff(at) <= 0) or np.any((at < 0) | (at >= self.steps)):
            raise ConfigError(
                "cut_ins",
                f"events must be rows (step, AV slot, gap, dv) at distinct, sorted steps 0 .. {self.steps - 1}",
            )
        self.batched = self.x0.ndim == 2 or system.batched
        lead = system.geometry.lead
        if system.geometry.code >= kernels.ROAD and lead.size < self.t0 + self.steps + 1:
            raise ConfigError(
                "horizon_steps",
                f"the leader's profile covers {lead.size - 1} steps, the run needs {self.t0 + self.steps}",
            )

    @property
    def spec(self) -> ControllerSpec:
        return self.system.spec

    def kernel_input(self, p):
        """(record (ringsumo.kernels.Rings), x0 (B, n), v0 (B, n)) for the kernels under parameters p,
        broadcast to one batch size B and to one number type (complex where p is)."""
        return self.system.kernel_input(self.x0, self.v0, p, self.t0, self.v_prev, self.cut_ins, self.memory)

    def moved(self, V) -> np.ndarray | None:
        """The vehicle each step's cut-in moved in this horizon's recorded speeds V (ringsumo.cut_ins.moved), what
        optimizer.loss.objective takes; None without cut-ins."""
        if not len(self.cut_ins):
            return None
        return cut_ins_mod.moved(self.cut_ins, V, self.steps, self.system.controlled_avs)

    def _shape(self, out, p_batched):
        return out if (self.batched or p_batched) else out[:, 0] if out.ndim == 3 else out[0]

    def rollout(self, p=None, record: bool = True, memory: bool = False):
        """Recorded states (steps+1, n) or (steps+1, B, n), the initial one included; or (record=False) the
        final (x, v). Positions come back shifted by the geometry (see ringsumo.kernels): compare them
        modulo L, or use the system's ring_positions. ``memory``: also what EIDM humans remember at the final
        state, (n, WIDTH) or (B, n, WIDTH), as a third value (None for the other human models)."""
        _, p_batched = self.system.layout.expand(p if self.system.has_controller else None)
        p_batched = p_batched or (p is not None and np.ndim(p) == 2)
        rings, x0, v0 = self.kernel_input(p)
        T = self.steps + 1 if record else 1
        X = np.empty((T,) + x0.shape, x0.dtype)
        V = np.empty_like(X)
        choice = self.system.choice
        if soa.applies(choice, rings, x0.shape[0]):  # a batch laid out for SIMD: the same numbers, to the bit
            soa.rollout[choice](rings, x0, v0, self.steps, X, V, 0, x0.shape[0])
        else:
            kernels.rollout[choice](rings, x0, v0, self.steps, X, V)
        end = (rings.eidm if (self.batched or p_batched) else rings.eidm[0]) if self.system.form == EIDM else None
        if not record:
            X, V = X[0], V[0]
            out = (X, V) if (self.batched or p_batched) else (X[0], V[0])
        else:
            out = self._shape(X, p_batched), self._shape(V, p_batched)
        return (*out, end) if memory else out


AGGREGATES = ("mean", "worst", "cvar")  # how Members joins its problems' losses


class Members:
    """Several horizon problems under one parameter vector, e.g. an ensemble's train members (they may differ
    in anything but the controller's parameters: human parameters, the IDM form, the SUMO settings they
    stand for), joined into one loss the optimisers minimise (optimizer.loss, optimizer.adjoint):

    - ``mean``: the mean of the members' losses (the default);
    - ``worst``: the largest;
    - ``cvar``: CVaR at ``level`` alpha in (0, 1], the mean of the ceil(alpha M) largest of the M losses (alpha
      = 1 is the mean; alpha <= 1/M the worst).

    The joined loss is a weighted sum of the members' (:meth:`weights`), so its gradient is the same weighted
    sum of theirs, exact wherever no two members tie at the edge of the chosen set (a kink, as everywhere in
    these piecewise models).

    ``baselines`` (M,): each member's loss without control; given, the members are joined by their regrets,
    loss less baseline (:meth:`regrets`), so that ``worst`` and ``cvar`` choose the members where the
    controller does worst against no control there, not those whose traffic is slowest whatever it does (a
    member's loss level follows its own traffic). The mean of the regrets is the mean loss less a constant: the
    same optimum.

    ``shortfall_weight`` w >= 0 (needs baselines): the aggregate plus w times the mean over the members of each
    one's shortfall, max(0, regret), its loss above its loss without control. The mean stays the objective where
    the controller beats no control in every member; a member where it does worse weighs (1 + w)/M instead of
    1/M, so that the search gives up gain in one member only for more gain elsewhere than w times what it loses
    there. It is the same weighted sum of the members' losses, its gradient theirs (a kink where a regret is 0)."""

    def __init__(
        self, problems, aggregate: str = "mean", level: float = 1.0, baselines=None, shortfall_weight: float = 0.0
    ):
        self.problems = list(problems)
        self.baselines = None if baselines is None else np.asarray(baselines, dtype=float)
        if self.baselines is not None and self.baselines.shape != (len(self.problems),):
            raise ValueError(f"Members: one baseline a member ({len(self.problems)}), got {self.baselines.shape}")
        if self.baselines is not None and not np.all(np.isfinite(self.baselines)):
            raise ValueError(f"Members: every baseline must be finite (got {self.baselines})")  # (NaN breaks ranks)
        check_shortfall_weight(shortfall_weight)
        if shortfall_weight > 0 and self.baselines is None:
            raise ValueError("Members: a shortfall_weight needs baselines (each member's loss without control)")
        self.shortfall_weight = float(shortfall_weight)
        names = {q.spec.param_names for q in self.problems}
        if len(names) != 1:
            raise ConfigError(
                "ensemble",
                "every member needs the same controller parameters (the same AV "
                "count, and with av_policy = per-av the same AVs)",
            )
        check_aggregate(aggregate, level)
        self.aggregate, self.level = aggregate, float(level)
        self.spec = self.problems[0].spec
        self.system = self.problems[0].system  # the layout every member shares
        self.steps = max(q.steps for q in self.problems)
        self.batched = False

    def regrets(self, F) -> np.ndarray:
        """The members' losses F (M,) or (M, B) as they are joined: less each member's baseline where there are
        baselines, else unchanged (the same array)."""
        if self.baselines is None:
            return F
        F = np.asarray(F)
        return F - self.baselines.reshape((-1,) + (1,) * (F.ndim - 1))

    def weights(self, F) -> np.ndarray:
        """The weight of each member's loss in the joined one, from the losses F (M,) or (M, B) (ranked by their
        :meth:`regrets`): every column sums to 1, plus the shortfall weight times the share of its members with a
        regret above 0."""
        F = np.real(np.asarray(self.regrets(F)))
        M = F.shape[0]
        if self.aggregate == "mean":
            W = np.full(F.shape, 1.0 / M)
        else:
            k = 1 if self.aggregate == "worst" else max(1, int(np.ceil(self.level * M - 1e-12)))
            order = np.argsort(-F, axis=0, kind="stable")[:k]  # the k largest, ties to the first member
            W = np.zeros(F.shape)
            np.put_along_axis(W, order, 1.0 / k, axis=0)
        if self.shortfall_weight > 0:  # w mean(max(0, R)) is the sum over the members short of (w / M) R
            W = W + (self.shortfall_weight / M) * (F > 0)
        return W

    def join(self, values, W) -> np.ndarray:
        """sum over members of W x values, values (M, ...) shaped like W in its leading axes; the mean as
        NumPy takes it where the aggregate is the plain mean (the same doubles as before aggregates existed)."""
        values = np.asarray(values)
        if self.aggregate == "mean" and self.shortfall_weight == 0:
            return np.mean(values, axis=0)
        return np.sum(W.reshape(W.shape + (1,) * (values.ndim - W.ndim)) * values, axis=0)


def check_aggregate(aggregate: str, level: float, field: str = "ensemble") -> None:
    """Refuse an unknown aggregate or a CVaR level outside (0, 1], naming the field."""
    if aggregate not in AGGREGATES:
        raise ConfigError(f"{field}.aggregate", f"must be one of {', '.join(AGGREGATES)} (got {aggregate!r})")
    if isinstance(level, bool) or not isinstance(level, (int, float)) or not 0.0 < level <= 1.0:
        raise ConfigError(f"{field}.level", f"must be a number in (0, 1] (got {level!r})")


def check_shortfall_weight(weight, field: str = "ensemble.shortfall_weight") -> None:
    """Refuse a shortfall weight that is not a finite number >= 0, naming the field."""
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not 0.0 <= weight < np.inf:
        raise ConfigError(field, f"must be a finite number >= 0 (got {weight!r})")


def rollout(problem: Horizon, p=None, record: bool = True):
    """See :meth:`Horizon.rollout`."""
    return problem.rollout(p, record)


# -- initial state, warm-up, AV placement --------------------------------------------------------
def initial_state(sc: Scenario):
    """The initial state in the flavour's coordinates: ring coordinates, or lane positions for the sumo
    flavours (the very values written into SUMO's routes as departPos)."""
    x, v = initial_ring_state(sc)
    return (sc.geo.flavour_positions(sc, x) if get_flavour(sc.flavour).LANES else x), v


def initial_ring_state(sc: Scenario):
    """The geometry's initial state in ring (road) coordinates (ringsumo.geometry: the equilibrium spacing and
    speed, then the ring's perturbation, or the road's leader at its profile's first speed)."""
    return sc.geo.initial_state(sc)


def place_avs(sc: Scenario, v_end_of_warmup) -> np.ndarray:
    """Indices of the AVs, sorted.

    tail-of-jam: among the slowest vehicles at the end of warm-up, the one with the highest index
    (furthest upstream in the initial order), as in Keane & Gao's experiment.
    """
    if sc.av_placement == "indices":
        return np.array(sorted(sc.av_indices), dtype=int)
    if sc.av_placement == "tail-of-jam":
        v = np.asarray(v_end_of_warmup)
        slowest = np.flatnonzero(v <= v.min() + 1e-9)
        return np.array([slowest.max()], dtype=int)
    if sc.av_placement == "even":  # spread over the vehicles the geometry's model drives (not the road's leader)
        return sc.geo.even_avs(sc)
    if sc.av_placement == "random":
        return sc.geo.random_avs(sc)
    raise ConfigError("scenario.av_placement", f"unknown placement {sc.av_placement!r}")


class Warmup:
    """The human-only warm-up: its final state hands over to the controller."""

    def __init__(self, x, v, av_idx, min_gap: float, first_collision, v_prev=None, memory=None):
        """``v_prev``: the speeds one step before the final state (humans with an action step hold accelerations
        from them: Horizon); None where nothing is held. ``memory``: what EIDM humans remember at the final state
        (Horizon); None for the other human models."""
        self.x, self.v, self.av_idx, self.v_prev, self.memory = x, v, av_idx, v_prev, memory
        self.min_gap = min_gap
        self.first_collision = first_collision  # (step, vehicle) of the first gap <= 0, if any


def eidm_inserted(x) -> np.ndarray:
    """What EIDM humans remember right after insertion (ringsumo.models.eidm.inserted), each vehicle's lane read
    from the lane positions x (n,) of the ring's two lanes: the last vehicle's lane 0, and a vehicle one lane on
    from its follower where its position is behind the follower's. The names of two equal lanes do not matter,
    only which vehicles share one; exact where no lane between two neighbours is empty (the warm-up starts from
    the lanes SUMO is given instead: :func:`warmup_rollout`)."""
    n = len(x)
    lane = np.zeros(n, np.int64)
    for i in range(n - 2, -1, -1):
        lane[i] = (lane[i + 1] + (1 if x[i] < x[i + 1] else 0)) % eidm.LANES
    return eidm.inserted(lane)


def warmup_rollout(sc: Scenario, record: bool = False, memory: bool = False):
    """The human-only warm-up from the scenario's initial state: recorded (steps+1, n) arrays, or the final state;
    ``memory``: also what EIDM humans remember at its end (Horizon.rollout), as a third value."""
    system = RingSystem.from_scenario(sc)
    x, v = initial_state(sc)
    if system.form == EIDM:  # from the insertion on the lanes SUMO's routes give, one rollout (nothing stale)
        edges = lanes_mod.ring_to_lanes(initial_ring_state(sc)[0], sc.length, sc.sumo_edges)[0]
        rest = Horizon(system, x, v, sc.warmup_steps, memory=eidm.inserted(edges))
        out = rest.rollout(record=record, memory=True)
        return out if memory else out[:2]
    if sc.warmup_steps == 0:
        out = (x[None], v[None]) if record else (x, v)
        return (*out, None) if memory else out
    a = system.step_input(x, v)
    if sc.stale_initial_headway and not system.plans_speeds:
        # the perturbed vehicle's follower still sees the equilibrium headway in the first step (see Scenario)
        f = (sc.perturb_vehicle + 1) % sc.n_vehicles
        g = system.gaps(x)[f] - sc.perturb_position
        h = system.humans[0, f]
        a[f] = human_accel(system.form)(g, v[f], v[f - 1], *h)
    x1, v1 = kernels.advance_with[system.choice](system._one_ring, 0, x, v, a)
    rest = Horizon(system, x1, v1, sc.warmup_steps - 1, t0=1, v_prev=v)
    if not record:
        out = rest.rollout(record=False)
    else:
        X, V = rest.rollout()
        out = np.concatenate([x[None], X]), np.concatenate([v[None], V])
    return (*out, None) if memory else out


_WARMUP_CACHE: dict = {}


def warmup_key(sc: Scenario) -> Scenario:
    """The scenario with the fields the warm-up and the AVs' placement do not read set to their defaults: equal
    keys, equal warm-ups (what :func:`warmup` and the environments' start states, ringsumo.envs._rings, are
    memoised by)."""
    # the loss's terms weigh the horizon, the safety layer acts on AVs
    return sc.replace(
        av_policy="shared",
        horizon_steps=1,
        energy_weight=0.0,
        emission_class=Scenario.emission_class,
        brake_weight=0.0,
        ttc_weight=0.0,
        brake_decel=Scenario.brake_decel,
        safety=False,
    )


def warmup(sc: Scenario) -> Warmup:
    """Run (and memoise: it does not depend on the controller) the human-only warm-up of a scenario."""
    key = warmup_key(sc)
    if key in _WARMUP_CACHE:
        return _WARMUP_CACHE[key]
    X, V, memory = warmup_rollout(sc, record=True, memory=True)
    G = RingSystem.from_scenario(sc).gaps(X)
    bad = np.argwhere(G <= 0)
    first = (int(bad[0, 0]), int(bad[0, 1])) if len(bad) else None
    held = V[-2].copy() if len(V) > 1 and sc.human_model == "idm-action" else None
    w = Warmup(X[-1].copy(), V[-1].copy(), place_avs(sc, V[-1]), float(G.min()), first, held, memory)
    if len(_WARMUP_CACHE) > 64:
        _WARMUP_CACHE.clear()
    _WARMUP_CACHE[key] = w
    return w


class Run:
    """A controlled horizon: recorded states (steps+1, n), gaps, and what produced them."""

    def __init__(
        self,
        scenario: Scenario,
        controller: str,
        params,
        av_idx,
        x,
        v,
        gaps,
        warmup: Warmup,
        system: RingSystem,
        moved: np.ndarray | None = None,
    ):
        self.scenario, self.controller, self.params, self.av_idx = scenario, controller, params, av_idx
        self.x, self.v, self.gaps = x, v, gaps
        self.warmup, self.system = warmup, system
        self.moved = moved  # the vehicle each step's cut-in moved (Horizon.moved); None: no cut-in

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


def horizon_problem(sc: Scenario, controller: str = "none", av_idx=None) -> Horizon:
    """The scenario's horizon after its warm-up, under ``controller`` on the placed AVs."""
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, controller, w.av_idx if av_idx is None else av_idx)
    events = sc.cut_in_events(system.controlled_avs.size)  # ahead of the AVs the controller drives
    return Horizon(
        system, w.x, w.v, sc.horizon_steps, t0=sc.warmup_steps, v_prev=w.v_prev, cut_ins=events, memory=w.memory
    )


def run(sc: Scenario, controller: str = "none", params=None) -> Run:
    """Warm up with humans only, place the AVs, then run the horizon under ``controller``."""
    p = resolve_params(sc, controller, params)
    w = warmup(sc)
    problem = horizon_problem(sc, controller, w.av_idx)
    X, V = problem.rollout(p)
    return Run(sc, controller, p, w.av_idx, X, V, problem.system.gaps(X), w, problem.system, problem.moved(V))


__all__ = [
    "RingSystem",
    "Horizon",
    "Members",
    "Ring",
    "Lanes",
    "Road",
    "RoadLanes",
    "ParamLayout",
    "ControllerSpec",
    "initial_state",
    "place_avs",
    "rollout",
    "warmup",
    "warmup_key",
    "run",
    "Run",
    "Warmup",
    "horizon_problem",
    "resolve_params",
    "scenario_spec",
]
