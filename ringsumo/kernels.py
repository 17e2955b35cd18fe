"""The compiled core of the internal simulator: one state's accelerations (and their partials), one step, a
recorded rollout, the gaps of recorded states. Everything here is numba-compiled and runs on float64 and on
complex128 (the complex-step check differentiates this very code).

Compiled per choice. The integrator flavour, the humans' IDM form and the geometry shape every kernel; they are
chosen once per system (:class:`Choice`, built in ringsumo.ring.RingSystem.choice) and each kernel is compiled
for that choice alone (``rollout[choice]``, ringsumo._jit.Specialised): the small helpers below take the
choice's codes as their first arguments, and in a specialised kernel those are compile-time constants, so numba
prunes every other branch before it types anything. The large ones (:func:`accelerations`,
:func:`accel_partials`, :func:`advance`, :func:`commanded_ring`) are built per choice themselves, inline
factories bound into each kernel through its ``calls``, and the humans' IDM is picked in Python
(ringsumo.models.idm.idm, a ringsumo._jit.PerChoice): numba inlines a helper's every branch before it prunes
any, so a helper that branched on the codes brought every branch's callees into every kernel. A command
compiles the path it runs and no other. The AVs'
controller is not a choice of the kernels at all: every controller, built-in or external, reaches them as a
pair of compiled function values in the record (ctrl_a, ctrl_p; ringsumo.models.controllers.functions), so a
new controller compiles its own two small functions and no kernel.

A batch of B rings reaches every kernel as one record, :class:`Rings` (built in one place,
``ringsumo.ring.RingSystem.rings``); a kernel of one ring takes the record and the ring's index b. Its state is
two arrays x (positions [m]) and v (speeds [m/s]) of shape (n,), or (B, n) for the batch. Vehicle i follows
vehicle i - 1; vehicle 0 follows n - 1 across the seam. Batched kernels run the rings b0 .. b1 - 1 one after
the other; a batch shares blocks of its rings among the cores by threads calling the same kernel
(ringsumo._jit.over_rings; rings are independent, so the results equal the serial run's to the bit).

Geometry. RING: positions are unwrapped ring coordinates, the gap is a plain difference (plus L across the
seam) and the whole ring shifts back by L once its last vehicle has done a lap. LANES (the sumo flavours):
positions are lane positions and the gaps are SUMO's (ringsumo.lanes); humans also brake for the last car of
the next lane. Both shifts are translations: no gap and no derivative changes.

ROAD and ROAD_LANES (an open road, ``geometry = "road"``): one straight lane, positions along it, no seam and
no shift. Vehicle 0 leads: it has nothing ahead (gap NO_LEADER_GAP) and follows the prescribed speeds
``lead``, by the acceleration (lead[t+1] - v0) / dt, stepped by the flavour like an AV's command, which is
what SUMO is handed through setSpeed: both simulators move it the same, to the bit. Vehicle 0's state does not
depend on the controller's parameters, so its partials are left at zero (its adjoint reaches no other vehicle).
ROAD uses the plain gap difference (forward Euler), ROAD_LANES SUMO's arithmetic of a gap on the own lane.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np
from numba.core import types
from numba.core.types import WrapperAddressProtocol

from . import lanes
from ._jit import check_cache, njit, specialise
from .dynamics import (
    FLAVOURS,
    FORWARD_EULER,
    SUMO_BALLISTIC,
    SUMO_EULER,
    command_speed,
    forward_euler,
    sumo_ballistic,
    sumo_euler,
    vjp_coeffs,
)
from .errors import ConfigError
from .models import action_step, eidm, krauss
from .models._piecewise import minimum, re
from .models.energy import ROW as ENERGY_ROW
from .models.idm import ACTION, EIDM, FORMS, KRAUSS, free_term, idm, idm_partials, idm_sumo, idm_sumo_partials_inline

RING, LANES, ROAD, ROAD_LANES = 0, 1, 2, 3
LOSS_TERMS = 1 + ENERGY_ROW + 4  # the length of Rings.energy (its layout: the record's field comment)
GEOMETRIES = {"ring": RING, "lanes": LANES, "road": ROAD, "road_lanes": ROAD_LANES}  # the kernels' geometry codes
NO_LEADER_GAP = 1.0e6  # [m]: the road's first vehicle sees nothing ahead (a gap no model reacts to, finite for
# the loss's penalty, 0 x gap, and for complex steps)


class Choice(NamedTuple):
    """What a kernel is compiled for: the integrator flavour (ringsumo.dynamics, the module's CODE), the humans'
    IDM form (ringsumo.models.idm.FORMS) and the geometry (:data:`GEOMETRIES`). Chosen once per system
    (ringsumo.ring.RingSystem.choice); ``kernel[choice]`` is the kernel compiled for it."""

    flavour: int
    form: int
    geo: int


_FLAVOUR_NAMES = {m.CODE: m.NAME for m in FLAVOURS.values()}
_FORM_NAMES = {c: n for n, c in FORMS.items()}
_GEO_NAMES = {c: n for n, c in GEOMETRIES.items()}


def _name(codes: dict, code, what: str) -> str:
    if code not in codes:
        raise ConfigError(what, f"no kernels for code {code!r}: the choices are {', '.join(map(str, codes.values()))}")
    return codes[code]


def check_choice(choice) -> str:
    """What a kernel choice (flavour, form, geometry codes: :class:`Choice`) is, in words ("sumo, sumo IDM,
    lanes"); an unknown code is refused here, in Python, before anything compiles, naming the choices."""
    if len(choice) != 3:
        raise ConfigError("choice", f"a kernel choice is (flavour, form, geometry), got {choice!r}")
    f, m, g = choice
    flavour, form, geo = (
        _name(_FLAVOUR_NAMES, f, "flavour"),
        _name(_FORM_NAMES, m, "form"),
        _name(_GEO_NAMES, g, "geometry"),
    )
    if m == KRAUSS and (f != SUMO_EULER or g != LANES):
        raise ConfigError("humans", f"Krauss humans run on the sumo flavour's ring (lanes), not on {flavour}, {geo}")
    if m == ACTION and (f != SUMO_BALLISTIC or g != LANES):
        raise ConfigError(
            "humans",
            f"humans with an action step run on the sumo-ballistic flavour's ring (lanes), not on {flavour}, {geo}",
        )
    if m == EIDM and (f not in (SUMO_EULER, SUMO_BALLISTIC) or g != LANES):
        raise ConfigError("humans", f"EIDM humans run on the sumo flavours' ring (lanes), not on {flavour}, {geo}")
    if m == KRAUSS:
        return f"{flavour}, Krauss humans, {geo}"
    if m == EIDM:
        return f"{flavour}, EIDM humans, {geo}"
    return f"{flavour}, {form} IDM, {geo}" if m != ACTION else f"{flavour}, sumo IDM with an action step, {geo}"


class Rings(NamedTuple):
    """B rings as the kernels take them: what travels together from the system to every kernel, in one record
    (a new input is one field here and one value where ringsumo.ring.RingSystem.rings builds it). What the
    kernel is compiled for (:class:`Choice`) is not in it: that is the kernel's, not the data's.

    A NamedTuple rather than a numba structref: numba passes it by value, so inside the kernels its fields are
    plain values, as separate arguments were (rollouts and gradients as fast as before), it caches
    like them, and it cannot change behind a kernel's back. A structref (a mutable heap object whose fields
    the kernels load through memory) is handed to a kernel faster, but is built by a compiled constructor that
    types its function values in Python, and a record is built for every call."""

    dt: float  # [s] step
    length: float  # [m] vehicle length
    L: np.ndarray  # (B,) [m] ring (road) length
    lane: np.ndarray  # (B,) [m] SUMO's lane length (LANES geometry)
    hp: np.ndarray  # (B, n, 6) each vehicle's IDM parameters v0, T, s0, a, b, delta
    av: np.ndarray  # (k,) int64: the AVs' indices (empty: every vehicle drives as a human)
    P: np.ndarray  # (B, k, P) each AV's controller parameters; complex128 for a complex step
    lead: np.ndarray  # (S,) [m/s] ROAD geometries: the first vehicle's speed at every step from the record's t = 0
    # the loss's terms beyond the paper's (optimizer.loss): [the fuel's weight 1/g, the emission class's fuel row
    # of ringsumo.models.energy, the hard-braking term's weight s^4/m^2 and deceleration m/s^2 (step_terms), the
    # time-to-collision term's weight m^2/s^4 and threshold s (state_terms)]; weights 0: no such term (the
    # paper's loss, to the bit)
    energy: np.ndarray  # (LOSS_TERMS,)
    # (B, 3) Krauss humans' dawdling (ringsumo.models.krauss): sigma [-], the seed of its random numbers, and the
    # run's step at the record's t = 0 (the numbers are drawn by run step: the same wherever a run is resumed)
    dawdle: np.ndarray
    # humans with an action step (ringsumo.models.action_step): each ring's steps between decisions k (1: every
    # step), and every vehicle's held acceleration [m/s^2] at the record's t = 0 (SUMO's, (v_0 - v_-1) / dt);
    # (B, 0) for the other human models, which hold nothing
    action_steps: np.ndarray  # (B,) int64
    held: np.ndarray  # (B, n) or (B, 0)
    # EIDM humans (ringsumo.models.eidm): every vehicle's memory at the record's t = 0 (eidm0, read only) and the
    # one the steps update (eidm: a kernel starts ring b from eidm0[b] and leaves its last state there); (B, 0,
    # eidm.WIDTH) for the other human models, which remember nothing
    eidm0: np.ndarray  # (B, n, eidm.WIDTH) or (B, 0, eidm.WIDTH)
    eidm: np.ndarray  # the same shape
    # (B, 3) EIDM humans' random terms: sigmaleader, sigmagap, sigmaerror (their numbers seeded by dawdle's seed;
    # all 0: SUMO's deterministic EIDM, to the bit)
    eidm_noise: np.ndarray
    # cut-ins ahead of the AVs (ringsumo.cut_ins): each ring's events, one a row (step of the record, the AV's slot
    # q in av, the gap [m] the cutter leaves, its speed over the AV's [m/s]), at distinct steps; (B, 0, 4): none
    cut_ins: np.ndarray  # (B, E, 4)
    ctrl_a: Any  # the AVs' controller's compiled accel (gap, v, vl, p) -> a, for P's number type
    # (ringsumo.models.controllers.functions; None for a kernel that calls no controller, see RingSystem._one_ring)
    ctrl_p: Any  # its compiled partials (gap, v, vl, p, dp) -> (a, da/dgap, da/dv, da/dvl), da/dp into dp

    @property
    def _numba_type_(self):
        """numba's type of the record. numba's dispatcher cannot fingerprint a function value (ctrl_a, ctrl_p);
        for such a value it asks for ``_numba_type_`` before typing it in Python, which for the whole record
        costs more a kernel call than a short horizon takes to run. The type is computed once
        per combination of what numba's type depends on: each array's class, dtype, dimensions, contiguity and
        writeability, each function value's signature, each scalar's class."""
        key = tuple(map(_type_key, self))
        t = _RECORD_TYPES.get(key)
        if t is None:
            t = _RECORD_TYPES[key] = types.NamedTuple([numba.typeof(v) for v in self], Rings)
        return t


_RECORD_TYPES: dict = {}


def _type_key(v):
    if isinstance(v, np.ndarray):
        f = v.flags
        return type(v), v.dtype, v.ndim, f.c_contiguous, f.f_contiguous, f.writeable
    if isinstance(v, WrapperAddressProtocol):
        return type(v), v.signature()
    return type(v)


# Copies between arrays as indexed loops, not slice assignments (``X[t, b] = x``): numba compiles a slice
# assignment's shape check and its error path anew at every one, which made up much of a rollout's compile.
# Indexed, not through views of a row (a view a step costs its reference counts: a small calibration fit ran
# markedly slower).
@njit(inline="always")
def put(dst, src):
    """dst[i] = src[i] for every i of src (1-d)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(inline="always")
def put2(dst1, src1, dst2, src2):
    """:func:`put` of two pairs."""
    for i in range(src1.shape[0]):
        dst1[i] = src1[i]
        dst2[i] = src2[i]


@njit(inline="always")
def put_rows(D, E, r, x, v):
    """D[r, i] = x[i], E[r, i] = v[i]: a state (positions, speeds) into row r of two records."""
    for i in range(x.shape[0]):
        D[r, i] = x[i]
        E[r, i] = v[i]


@njit(inline="always")
def put_rows3(D, E, t, b, x, v):
    """D[t, b, i] = x[i], E[t, b, i] = v[i]: ring b's state at step t of a recorded batch."""
    for i in range(x.shape[0]):
        D[t, b, i] = x[i]
        E[t, b, i] = v[i]


@njit(inline="always")
def get_row(dst, D, r):
    """dst[i] = D[r, i]."""
    for i in range(dst.shape[0]):
        dst[i] = D[r, i]


@njit(inline="always")
def fill(dst, value):
    """dst[i] = value for every i (1-d)."""
    for i in range(dst.shape[0]):
        dst[i] = value


# -- the helpers: the choice's codes first, constants in every specialised kernel ------------------------------
# Reading the record. An inlined helper binds the record it is handed, which counts a reference to every array
# in it, and gives them back where the record is last used; where that is the helper's first block, LLVM drops
# both (otherwise every step pays for them). So each helper below reads the fields it needs at its top and
# does not touch the record after a branch.
@njit(inline="always")
def lead_accel(geo, rings, t, v0):
    """The acceleration that takes the road's first vehicle from speed v0 at step t to lead[t + 1]."""
    lead, dt = rings.lead, rings.dt
    if geo == ROAD or geo == ROAD_LANES:
        return (lead[t + 1] - v0) / dt
    return 0.0 * v0


@njit
def ring_gap(x, i, L, length):
    """Bumper-to-bumper gap of vehicle i to its leader on a RING: leader's rear bumper minus own front."""
    n = x.shape[0]
    g = (x[i - 1 if i > 0 else n - 1] - x[i]) - length
    return g + L if i == 0 else g


@njit(inline="always")
def _gap(geo, x, i, L, lane, length, s0):
    """:func:`leader_gap` from the ring's fields (geometry, ring and lane length, vehicle length, minGap s0)."""
    if geo == RING:
        return ring_gap(x, i, L, length)
    if geo == ROAD or geo == ROAD_LANES:
        if i == 0:
            return NO_LEADER_GAP + 0.0 * x[0]
        if geo == ROAD:
            return (x[i - 1] - x[i]) - length
        return (((x[i - 1] - length) - x[i]) - s0) + s0  # SUMO: back of the leader minus front, minGap off and on
    if geo == LANES:
        n = x.shape[0]
        return lanes.leader_gap(x[i], x[i - 1 if i > 0 else n - 1], lane, length, s0)
    raise ValueError("a geometry code with no branch in ringsumo.kernels")


@njit(inline="always")
def leader_gap(geo, rings, b, x, i):
    """The gap vehicle i of ring b sees to its leader: what the AV's controller is fed and what the loss
    penalises."""
    return _gap(geo, x, i, rings.L[b], rings.lane[b], rings.length, rings.hp[b, i, 2])


@njit(inline="always")
def start_held(form, rings, b, a):
    """What ring b's humans remember at the record's t = 0, where the steps start from it. Humans with an action
    step: a[i] = their held accelerations, which the steps keep in a (see :func:`accelerations`). EIDM humans:
    their memory, eidm0[b] copied into eidm[b], which the steps update. Other forms remember nothing."""
    if form == ACTION:
        held = rings.held[b]
        for i in range(a.shape[0]):
            a[i] = held[i]
    if form == EIDM:
        S0, S = rings.eidm0[b], rings.eidm[b]
        for i in range(S0.shape[0]):
            for c in range(S0.shape[1]):
                S[i, c] = S0[i, c]


@njit(inline="always")
def is_av(av, i):
    """Whether vehicle i is one of the AVs av (a scan: a ring has a few)."""
    for q in range(av.shape[0]):
        if av[q] == i:
            return True
    return False


@njit(inline="always")
def eidm_now(dt, step):
    """SUMO's simulation time [s] of the step that moves a ring from the run's step ``step`` (Rings.dawdle's
    third column, the run's step at the record's t = 0, counted from the insertion, + t): step + 1 steps, in
    whole milliseconds, as SUMO's SIMTIME divides them."""
    ms = round(dt * 1000.0)
    return float((step + 1) * ms) / 1000.0


@njit(inline="always")
def action_step_length(form, rings, b):
    """The humans' action step [s] in ring b (0 for the forms without one: nothing read)."""
    if form == ACTION:
        return rings.action_steps[b] * rings.dt
    return 0.0


@njit(inline="always")
def holds(form, rings, b, t):
    """Whether the humans of ring b keep their accelerations at the record's step t (not a decision step)."""
    if form == ACTION:
        k = rings.action_steps[b]
        return (int(re(rings.dawdle[b, 2])) + t) % k != 0
    return False


@njit(inline="always")
def eidm_humans(S, x, v, a, g, hp, av, length, lane, dt, now, flavour, noise, seed, step):
    """EIDM humans' next speeds a[i] on SUMO's lanes (every vehicle's gap g[i]; the AVs av left to the caller):
    planMove of every human from the state as the step begins, then each one's finalizeSpeed, its memory S
    updated (ringsumo.models.eidm). ``noise``: (sigmaleader, sigmagap, sigmaerror), their numbers drawn by
    ``seed`` at the run's step ``step``."""
    n = x.shape[0]
    sig = (noise[0], noise[1], noise[2])
    ballistic = flavour == SUMO_BALLISTIC
    rear = eidm.rearmost(x, S)  # each lane's rearmost vehicle, as the step begins
    for i in range(n):
        j = i - 1 if i > 0 else n - 1
        g[i] = lanes.leader_gap(x[i], x[j], lane, length, hp[i, 2])
        if not is_av(av, i):
            h = (hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5])  # (a tuple: see eidm.rearmost)
            a[i] = eidm.plan(x, v, S, rear, i, h, length, lane, dt, now, ballistic, sig)
    for i in range(n):  # (after every plan: a finalizeSpeed writes only its own vehicle's memory, moves nobody)
        if not is_av(av, i):
            h = (hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5])
            eidm.startup_clock(S, i, a[i], v[i], dt, h[3])
            e = krauss.EMERGENCY_DECEL
            u = eidm.finalize(x, v, S, rear, i, h, length, lane, dt, now, ballistic, a[i], e, sig, seed, step)
            a[i] = eidm.speed_floor(u, dt)


# -- the large helpers, built per choice: inline factories, bound into each kernel through its calls ------------
# the form's IDM bound per choice (ringsumo.models.idm says why, above idm_of)
@specialise(check_choice, calls={"idm": idm}, what="the accelerations (inlined)", inline="always")
def accelerations(flavour, form, geo):
    def accelerations(rings, b, x, v, a, g, far, a_lead, t):
        """a[i]: every vehicle's acceleration at state (x, v) of ring b at the record's step t (Krauss humans,
        humans with an action step and EIDM humans: its next speed; EIDM's memory, Rings.eidm, updated to the
        step's plan and finalizeSpeed); g[i]: its leader gap. ``far`` is (n,) int scratch; ``a_lead``
        the road's first vehicle's acceleration (:func:`lead_accel`). Humans with an action step read their held
        accelerations from a on entry (:func:`advance` leaves them there)."""
        n = x.shape[0]
        length, L, lane, dt = rings.length, rings.L[b], rings.lane[b], rings.dt
        held_step = holds(form, rings, b, t)
        asl = action_step_length(form, rings, b)
        hp, av, P, ctrl_a = rings.hp[b], rings.av, rings.P[b], rings.ctrl_a
        if geo == ROAD or geo == ROAD_LANES:
            g[0] = _gap(geo, x, 0, L, lane, length, hp[0, 2])
            a[0] = a_lead
            for i in range(1, n):
                gi = _gap(geo, x, i, L, lane, length, hp[i, 2])
                g[i] = gi
                a[i] = idm(gi, v[i], v[i - 1], hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5])
        elif geo == RING:
            for i in range(n):
                j = i - 1 if i > 0 else n - 1
                gi = ring_gap(x, i, L, length)
                g[i] = gi
                a[i] = idm(gi, v[i], v[j], hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5])
        elif geo == LANES and form == KRAUSS:
            lanes.next_lane_rearmost(x, far)
            sigma, seed, step = rings.dawdle[b, 0], rings.dawdle[b, 1], rings.dawdle[b, 2] + t
            for i in range(n):
                j = i - 1 if i > 0 else n - 1
                g[i] = lanes.leader_gap(x[i], x[j], lane, length, hp[i, 2])
                r = krauss.uniform(seed, step, i) if sigma > 0.0 else 0.0
                a[i] = krauss_lanes(x, v, hp, lane, length, i, j, far[i], dt, sigma, r)[0]
        elif geo == LANES and form == EIDM:  # planMove of every human, then finalizeSpeed (ringsumo.models.eidm)
            seed, step = int(re(rings.dawdle[b, 1])), int(re(rings.dawdle[b, 2])) + t
            now = eidm_now(rings.dt, step)  # (the noise's step and SUMO's clock: one count)
            eidm_humans(
                rings.eidm[b], x, v, a, g, hp, av, length, lane, dt, now, flavour, rings.eidm_noise[b], seed, step
            )
        elif geo == LANES and form == ACTION and held_step:  # between decisions: the held accelerations, no leader
            for i in range(n):
                j = i - 1 if i > 0 else n - 1
                g[i] = lanes.leader_gap(x[i], x[j], lane, length, hp[i, 2])
                a[i] = action_step.hold(v[i], a[i], dt)[0]
        elif geo == LANES:
            lanes.next_lane_rearmost(x, far)
            for i in range(n):
                j = i - 1 if i > 0 else n - 1
                v0, T, s0, aa, bb, delta = hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5]
                g[i] = lanes.leader_gap(x[i], x[j], lane, length, s0)
                free = free_term(v[i], v0, delta)  # the same for both leaders
                m = far[i]
                gn = lanes.next_lane_gap(x[i], x[m], lane, length, s0)
                a_next = idm_sumo(gn, v[i], v[m], v0, T, s0, aa, bb, free)
                g_own, has_own = lanes.own_lane_gap(x[i], x[j], lane, length, s0)
                if has_own:
                    a[i] = minimum(idm_sumo(g_own, v[i], v[j], v0, T, s0, aa, bb, free), a_next)
                else:
                    a[i] = a_next
                if form == ACTION:  # a decision: the IDM's speed, bounded by the action step
                    a[i] = action_step.decide(v[i], a[i], dt, v0, asl)[0]
        else:
            raise ValueError("a geometry code with no branch in ringsumo.kernels")
        for q in range(av.shape[0]):
            i = av[q]
            j = i - 1 if i > 0 else n - 1
            a[i] = ctrl_a(g[i], v[i], v[j], P[q])
            if form == KRAUSS or form == ACTION or form == EIDM:  # the step takes speeds: the AV's command's
                a[i] = sumo_euler.command_speed(v[i], a[i], dt)  # (what SUMO is handed)

    return accelerations


# inlined: a call would count a reference to each of the record's arrays, every step
@specialise(
    check_choice,
    calls={"idm_partials": idm_partials},
    what="the partials (inlined)",
    inline="always",
)
def accel_partials(flavour, form, geo):
    def accel_partials(rings, b, x, v, a, g, dg, dv, dvl, ref, dP, far, a_lead, t):
        """Partials of the accelerations at state (x, v) of ring b: a, g as in :func:`accelerations`; da/dgap,
        da/dv, da/dv_ref; dP[q] = da/dp of AV q.

        Each vehicle's acceleration depends on one reference vehicle ahead, ref[i]: its leader, or, for SUMO's
        humans, the next lane's rearmost vehicle where that branch of the minimum is active. Every gap is
        x_ref - x_i plus a constant (piecewise), so d gap / d x_ref = 1 = - d gap / d x_i.

        Humans with an action step between decisions (:func:`holds`) plan v + h dt with h = (v - v_prev) / dt, the
        held acceleration a holds on entry: their ref[i] is -1, dv[i] the partial by v and dvl[i] the one by the
        previous state's own speed v_prev (the adjoint carries it one step back).
        """
        n = x.shape[0]
        length, L, lane, dt = rings.length, rings.L[b], rings.lane[b], rings.dt
        held_step = holds(form, rings, b, t)
        asl = action_step_length(form, rings, b)
        hp, av, P, ctrl_p = rings.hp[b], rings.av, rings.P[b], rings.ctrl_p
        for i in range(n):
            j = i - 1 if i > 0 else n - 1
            v0, T, s0, aa, bb, delta = hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5]
            g[i] = _gap(geo, x, i, L, lane, length, s0)
            ref[i] = j
            if geo == RING or (geo >= ROAD and i > 0):
                a[i], dg[i], dv[i], dvl[i] = idm_partials(g[i], v[i], v[j], v0, T, s0, aa, bb, delta)[:4]
            elif geo >= ROAD:  # the road's first vehicle: prescribed, independent of every parameter
                a[i], dg[i], dv[i], dvl[i], ref[i] = a_lead, 0.0 * a_lead, 0.0 * a_lead, 0.0 * a_lead, 0
        if geo == LANES and form == KRAUSS:
            lanes.next_lane_rearmost(x, far)
            sigma, seed, step = rings.dawdle[b, 0], rings.dawdle[b, 1], rings.dawdle[b, 2] + t
            for i in range(n):
                j = i - 1 if i > 0 else n - 1
                r = krauss.uniform(seed, step, i) if sigma > 0.0 else 0.0
                a[i], dg[i], dv[i], dvl[i], ref[i] = krauss_lanes(x, v, hp, lane, length, i, j, far[i], dt, sigma, r)
        elif geo == LANES and form == ACTION and held_step:
            for i in range(n):
                u, uv, uh = action_step.hold(v[i], a[i], dt)
                a[i], dg[i], dv[i], dvl[i], ref[i] = u, 0.0, uv + uh / dt, -uh / dt, -1
        elif geo == LANES:
            lanes.next_lane_rearmost(x, far)
            for i in range(n):
                j = i - 1 if i > 0 else n - 1
                v0, T, s0, aa, bb, delta = hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5]
                free = free_term(v[i], v0, delta)
                m = far[i]
                gn = lanes.next_lane_gap(x[i], x[m], lane, length, s0)
                an, dgn, dvn, dvln = idm_sumo_partials_inline(gn, v[i], v[m], v0, T, s0, aa, bb, free, delta)[:4]
                g_own, has_own = lanes.own_lane_gap(x[i], x[j], lane, length, s0)
                ao, dgo, dvo, dvlo = idm_sumo_partials_inline(g_own, v[i], v[j], v0, T, s0, aa, bb, free, delta)[:4]
                if (not has_own) or re(an) < re(ao):
                    a[i], dg[i], dv[i], dvl[i], ref[i] = an, dgn, dvn, dvln, m
                else:
                    a[i], dg[i], dv[i], dvl[i] = ao, dgo, dvo, dvlo
                if form == ACTION:  # a decision: the speed the IDM's acceleration gives, bounded (action_step.decide)
                    u, ua, uv = action_step.decide(v[i], a[i], dt, v0, asl)
                    a[i], dg[i], dv[i], dvl[i] = u, ua * dg[i], uv + ua * dv[i], ua * dvl[i]
        for q in range(av.shape[0]):
            i = av[q]
            j = i - 1 if i > 0 else n - 1
            ref[i] = j
            a[i], dg[i], dv[i], dvl[i] = ctrl_p(g[i], v[i], v[j], P[q], dP[q])
            if form == KRAUSS or form == ACTION:  # the command's speed v + dt a (0 below SUMO's floor), partials
                s = sumo_euler.command_speed(v[i], a[i], dt)
                m = dt if re(s) != 0.0 else 0.0
                a[i], dg[i], dv[i], dvl[i] = s, m * dg[i], (m / dt) + m * dv[i], m * dvl[i]
                for c in range(dP.shape[1]):
                    dP[q, c] = m * dP[q, c]

    return accel_partials


# a plain call, not inlined by numba: inlined, its untyped code went into every kernel that inlines the
# accelerations before the Krauss branch was pruned (the IDM twin's kernels compiled longer)
@njit
def krauss_lanes(x, v, hp, lane, length, i, j, m, dt, sigma, r):
    """Krauss human i's next speed on SUMO's lanes (ringsumo.models.krauss): the smaller of its follow speeds
    behind its own lane's leader j (when there is one on the lane) and the next lane's rearmost vehicle m,
    finalised; with its partials by (gap, v, v_ref) and the reference vehicle ref whose follow speed is active."""
    v0, T, s0, aa, bb = hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4]
    e = krauss.EMERGENCY_DECEL
    gn = lanes.next_lane_gap2pred(x[i], x[m], lane, length, s0)
    f, fg, fv, fl = krauss.follow_speed(gn, v[i], v[m], hp[m, 4], aa, bb, T, v0, e, dt)
    ref = m
    g_own, has_own = lanes.own_lane_gap2pred(x[i], x[j], lane, length, s0)
    if has_own:
        # planMoveInternal: the own lane's leader first, then the next lane's; MIN2 keeps the second on a tie
        fo, fog, fov, fol = krauss.follow_speed(g_own, v[i], v[j], hp[j, 4], aa, bb, T, v0, e, dt)
        if re(fo) < re(f):
            f, fg, fv, fl, ref = fo, fog, fov, fol, j
    s, sg, sv, sl = krauss.finalize(f, fg, fv, fl, v[i], aa, bb, v0, e, dt, sigma, r)
    return s, sg, sv, sl, ref


@njit(inline="always")
def step_vjp(flavour, form, v, a, dt):
    """The step's transposed Jacobian (dynamics.vjp_coeffs: dx'/dv, dv'/dv, dx'/da, dv'/da); with Krauss
    humans a is the next speed itself (x' = x + dt a, v' = a), with humans with an action step the next speed
    before the ballistic step's stop (action_step.vjp_coeffs)."""
    if form == KRAUSS:
        return 0.0, 0.0, dt, 1.0
    if form == ACTION:
        return action_step.vjp_coeffs(v, a, dt)
    return vjp_coeffs(flavour, v, a, dt)


@specialise(check_choice, what="the step (inlined)", inline="always")
def advance(flavour, form, geo):
    def advance(rings, b, x, v, a):
        """One step of ring b from accelerations a, in place; then the geometry's shift (see the module docstring).
        Krauss humans (``form``) plan speeds: then a holds every vehicle's next speed, and the step is SUMO's
        x' = x + dt v'. So do humans with an action step, under the ballistic step; a then receives the accelerations
        SUMO holds for the next step (action_step.advance). So do EIDM humans, under either step, their memory's
        lanes and accelerations updated (eidm.moved)."""
        n = x.shape[0]
        dt, L, lane = rings.dt, rings.L[b], rings.lane[b]
        if form == KRAUSS:
            for i in range(n):
                v[i] = a[i]
                x[i] = x[i] + dt * a[i]
        elif form == ACTION:
            for i in range(n):
                x[i], v[i], a[i] = action_step.advance(x[i], v[i], a[i], dt)
        elif form == EIDM:  # every vehicle to its next speed, the AVs' their commands: state and lanes updated
            S, hp = rings.eidm[b], rings.hp[b]
            for i in range(n):
                eidm.moved(x, v, S, i, a[i], dt, lane, flavour == SUMO_BALLISTIC, hp[i, 3])
        # the codes as module globals, not module attributes: numba prunes a branch on a global constant before it
        # types anything, but not one on an attribute of a module (it typed every flavour's step)
        elif flavour == FORWARD_EULER:
            for i in range(n):
                x[i], v[i] = forward_euler.step(x[i], v[i], a[i], dt)
        elif flavour == SUMO_EULER:
            for i in range(n):
                x[i], v[i] = sumo_euler.step(x[i], v[i], a[i], dt)
        elif flavour == SUMO_BALLISTIC:
            for i in range(n):
                x[i], v[i] = sumo_ballistic.step(x[i], v[i], a[i], dt)
        else:
            raise ValueError("a flavour code with no branch in ringsumo.kernels.advance")
        if geo == RING:
            if re(x[n - 1]) >= L:
                for i in range(n):
                    x[i] = x[i] - L
        elif geo == LANES:
            for i in range(n):
                x[i] = lanes.wrap(x[i], lane)

    return advance


@specialise(
    check_choice,
    calls={"accelerations": accelerations, "advance": advance},
    what="the commanded step (inlined)",
    inline="always",
)
def commanded_ring(flavour, form, geo):
    def commanded_ring(rings, b, x, v, av, u, t, a, g, far, G):
        """One step of ring b (x[b], v[b] in place) with the AVs av[b] driven by the accelerations u[b] [m/s^2], at
        step t[b] of the record's leader profile; G[b] receives the new state's gaps."""
        n = x.shape[1]
        xb, vb = x[b], v[b]
        # the gap's fields read here, once, not by leader_gap in the loop below (see the comment above lead_accel)
        length, L, lane, hp = rings.length, rings.L[b], rings.lane[b], rings.hp[b]
        # every vehicle as a human first (the record carries no AVs), then the commanded AVs: the same arithmetic as
        # a controller's AV in :func:`accelerations`, with the controller's value replaced by the command
        accelerations(rings, b, xb, vb, a, g, far, lead_accel(geo, rings, t[b], vb[0]), t[b])
        for q in range(av.shape[1]):
            i = av[b, q]
            # the step takes speeds for Krauss, action-step and EIDM humans: the command's, as for a controller's AV
            # (an environment keeps the held accelerations in a between its steps: ringsumo.envs)
            if form == KRAUSS or form == ACTION or form == EIDM:
                a[i] = sumo_euler.command_speed(vb[i], u[b, q], rings.dt)
            else:
                a[i] = u[b, q]
        advance(rings, b, xb, vb, a)
        for i in range(n):
            G[b, i] = _gap(geo, xb, i, L, lane, length, hp[i, 2])

    return commanded_ring


@njit(inline="always")
def cut_in_at(ev, t):
    """The row of the cut-in at the record's step t among a ring's events ev (Rings.cut_ins[b], taken once before
    the steps: a view a step costs its reference counts), or -1 (a scan: a horizon has a few)."""
    for e in range(ev.shape[0]):
        if int(re(ev[e, 0])) == t:
            return e
    return -1


@njit(inline="always")
def cut_in(geo, rings, b, x, v, e):
    """Ring b's cut-in e, on the state (x, v) after its step, in place: a vehicle changes into the gap ahead of
    AV q. The ring keeps its vehicles, so the AV's leader j is the one that moves: to the event's gap ahead of
    the AV, at the AV's speed plus the event's difference (at least 0). Where the AV's gap is already at most
    that gap, nothing happens (there is no room to cut into). Returns j, or -1. The geometry's own arithmetic is
    a plain compiled function (:func:`cut_in_ring`, :func:`cut_in_lanes`): compiled once, not into every
    kernel that steps, which it made compile much longer."""
    ev = rings.cut_ins[b]
    return cut_in_ahead(geo, rings, b, x, v, rings.av[int(re(ev[e, 1]))], ev[e, 2], ev[e, 3])


@njit(inline="always")
def cut_in_ahead(geo, rings, b, x, v, i, gap, dv):
    """:func:`cut_in` ahead of vehicle i (an AV), with the event's gap [m] and speed difference [m/s]: what the
    environments call, whose AVs are theirs, not the record's."""
    if geo == LANES:
        return cut_in_lanes(x, v, i, rings.lane[b], rings.length, rings.hp[b, i, 2], gap, dv)
    if geo == RING:
        return cut_in_ring(x, v, i, rings.L[b], rings.length, gap, dv)
    raise ValueError("cut-ins run on the ring only (ringsumo.scenario refuses the road)")


@njit
def _moved(x, v, i, j, p, dv):
    x[j] = p
    u = v[i] + dv
    v[j] = u if re(u) > 0.0 else 0.0 * u
    return j


@njit
def cut_in_ring(x, v, i, L, length, gap, dv):
    """:func:`cut_in` on the RING geometry (unwrapped coordinates; vehicle 0's leader is across the seam)."""
    n = x.shape[0]
    j = i - 1 if i > 0 else n - 1
    if re(ring_gap(x, i, L, length)) <= re(gap):
        return -1
    p = x[i] + length + gap
    return _moved(x, v, i, j, p - L if i == 0 else p, dv)


@njit
def cut_in_lanes(x, v, i, lane, length, s0, gap, dv):
    """:func:`cut_in` on SUMO's lanes (positions on lanes: the moved leader may land on the next one)."""
    n = x.shape[0]
    j = i - 1 if i > 0 else n - 1
    if re(lanes.leader_gap(x[i], x[j], lane, length, s0)) <= re(gap):
        return -1
    return _moved(x, v, i, j, lanes.wrap(x[i] + length + gap, lane), dv)


# -- the kernels, one per choice -------------------------------------------------------------------------------
@specialise(check_choice, calls={"advance": advance}, what="the warm-up's first step")
def advance_with(flavour, form, geo):
    def advance_with(rings, b, x, v, a):
        """(x, v) of ring b one step on under given accelerations a, as new arrays."""
        x1, v1 = x.copy(), v.copy()
        advance(rings, b, x1, v1, a)
        return x1, v1

    return advance_with


@specialise(check_choice, calls={"accelerations": accelerations, "advance": advance}, what="the rollout")
def rollout(flavour, form, geo):
    def rollout(rings, x0, v0, steps, X, V):
        """``steps`` steps of the B rings from (x0, v0) (B, n). X, V (steps+1, B, n) receive every state; with
        X.shape[0] == 1 only the final one."""
        B, n = x0.shape
        record = X.shape[0] > 1
        for b in range(B):
            x, v = x0[b].copy(), v0[b].copy()
            a = np.empty_like(x)
            start_held(form, rings, b, a)
            g = np.empty_like(x)
            far = np.empty(n, np.int64)
            if record:
                put_rows3(X, V, 0, b, x, v)
            # the steps in stretches that each end with a cut-in's step (events sorted, inside the horizon: Horizon),
            # the last with the horizon's: the cut-in's code kept out of the steps' loop, which it made slower
            cuts = rings.cut_ins[b]
            E = cuts.shape[0]
            t1 = 0
            for e in range(E + 1):
                t0, t1 = t1, (int(re(cuts[e, 0])) + 1 if e < E else steps)
                for t in range(t0, t1):
                    accelerations(rings, b, x, v, a, g, far, lead_accel(geo, rings, t, v[0]), t)
                    advance(rings, b, x, v, a)
                    if record:
                        put_rows3(X, V, t + 1, b, x, v)
                if e < E:  # the cut-in after its step, over the state just recorded
                    cut_in(geo, rings, b, x, v, e)
                    if record:
                        put_rows3(X, V, t1, b, x, v)
            if not record:
                put_rows3(X, V, 0, b, x, v)

    return rollout


@specialise(check_choice, calls={"accelerations": accelerations}, what="the accelerations")
def accelerations_at(flavour, form, geo):
    def accelerations_at(rings, x, v, t, a, g):
        """a[b], g[b]: every vehicle's acceleration and gap at the states (x, v) (B, n), at step t of the record's
        leader profile (RingSystem.accel)."""
        n = x.shape[1]
        far = np.empty(n, np.int64)
        for b in range(x.shape[0]):
            start_held(form, rings, b, a[b])
            accelerations(rings, b, x[b], v[b], a[b], g[b], far, lead_accel(geo, rings, t, v[b, 0]), t)

    return accelerations_at


@specialise(check_choice, calls={"accel_partials": accel_partials}, what="the partials")
def partials_at(flavour, form, geo):
    def partials_at(rings, b, x, v, a, g, dg, dv, dvl, ref, dP):
        """:func:`accel_partials` of ring b at state (x, v), the road's leader unaccelerated (the stability
        analysis linearises at an equilibrium)."""
        far = np.empty(x.shape[0], np.int64)
        start_held(form, rings, b, a)
        accel_partials(rings, b, x, v, a, g, dg, dv, dvl, ref, dP, far, 0.0 * v[0], 0)

    return partials_at


@specialise(check_choice, what="the gaps")
def gaps(flavour, form, geo):
    def gaps(rings, X, G):
        """G[t, b, i]: the leader gap of every recorded state X (T, B, n)."""
        T, B, n = X.shape
        for t in range(T):
            for b in range(B):
                for i in range(n):
                    G[t, b, i] = leader_gap(geo, rings, b, X[t, b], i)

    return gaps


@specialise(check_choice, what="the SUMO coupling's command speeds")
def command_speeds(flavour, form, geo):
    def command_speeds(rings, v, a):
        """The speeds the flavour's step gives for accelerations a: what the SUMO coupling hands to setSpeed."""
        out = np.empty_like(v)
        for i in range(v.shape[0]):
            out[i] = command_speed(flavour, v[i], a[i], rings.dt)
        return out

    return command_speeds


@specialise(check_choice, what="the road leader's command")
def lead_accel_at(flavour, form, geo):
    def lead_accel_at(rings, t, v0):
        """:func:`lead_accel`, for the SUMO coupling (the road's leader's command in the internal arithmetic)."""
        return lead_accel(geo, rings, t, v0)

    return lead_accel_at


@njit
def controller_accel(rings, gap, v, vl):
    """The AVs' accelerations on ring 0 from the gap, own and leader speed given from outside (the SUMO
    coupling): the record's controller function, whatever the choice."""
    out = np.empty_like(gap)
    P, ctrl_a = rings.P[0], rings.ctrl_a
    for q in range(rings.av.shape[0]):
        out[q] = ctrl_a(gap[q], v[q], vl[q], P[q])
    return out


check_cache()  # every kernel of ringsumo is defined by now (see ringsumo._jit)
