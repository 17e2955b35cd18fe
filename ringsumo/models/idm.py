"""Intelligent Driver Model (Treiber, Hennecke, Helbing 2000): the paper's form (eq. 1) and SUMO's form, each
beside its analytic partial derivatives. Compiled scalar functions (numba).

Both give the acceleration [m/s^2] of a follower with bumper-to-bumper gap ``gap`` [m], own speed ``v`` and
leader speed ``vl`` [m/s], for parameters

    v0    [m/s]    desired (free-road) speed
    T     [s]      desired time headway
    s0    [m]      jam distance (SUMO's minGap)
    a     [m/s^2]  maximum acceleration
    b     [m/s^2]  comfortable deceleration
    delta [-]      free-road exponent

The partials come back as ``(acc, d/dgap, d/dv, d/dvl, d/dv0, d/dT, d/ds0, d/da, d/db)``: the order of the IDM
controller's parameter vector. ``x ** y`` on floats is C's ``pow`` here (the libm call SUMO makes), the same on
every machine; NumPy's vectorised power differs from it in the last bit for about 1 input in 20.
"""

import numpy as np

from .._jit import PerChoice, njit
from ._piecewise import maximum, re

#: SUMO's NUMERICAL_EPS guard against a zero gap (MSCFModel_IDM::_v).
SUMO_NUMERICAL_EPS = 0.001


@njit
def sumo_speed_floor(dt):
    """SUMO's NUMERICAL_EPS_SPEED = 0.1 NUMERICAL_EPS dt: MSVehicle::executeMove sets a next speed of smaller
    magnitude to 0 (ringsumo.dynamics.sumo_euler, ringsumo.models.action_step)."""
    return 0.1 * SUMO_NUMERICAL_EPS * dt


@njit
def free_term(v, v0, delta):
    """(v / v0)^delta, with C's pow: what SUMO computes."""
    return (v / v0) ** delta


@njit
def _two_product(a, b):
    """(p, e) with p + e = a b exactly (Dekker's product with Veltkamp's split; no FMA needed)."""
    p = a * b
    c = 134217729.0 * a  # 2^27 + 1
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit
def pow4(u):
    """u^4 evaluated in double-double and rounded once (correctly rounded: closer than libm's pow, which
    misrounds about 1 input in 1,200). Pure IEEE arithmetic without a call, the same on every machine, and
    vectorisable across rings (ringsumo.soa)."""
    p, e = _two_product(u, u)
    q, f = _two_product(p, p)
    return q + (f + (2.0 * p * e + e * e))


@njit
def free_term_paper(v, v0, delta):
    """(v / v0)^delta for the paper's form: for delta = 4, :func:`pow4` (faster than pow, which is most of a
    step's cost); C's pow otherwise."""
    u = v / v0
    if delta == 4.0 and re(u) == u:
        return pow4(u)
    return u**delta


@njit
def free_term_dv(v, v0, delta, free):
    """d/dv of (v/v0)^delta = delta (v/v0)^(delta-1) / v0 = delta free / v, from the free term already computed."""
    if re(v) != 0.0:
        return delta * free / v
    return delta * (v / v0) ** (delta - 1.0) / v0


@njit
def idm_paper_given(gap, v, vl, T, s0, a, sab, free):
    """:func:`idm_paper` with 2 sqrt(a b) and the free term (v/v0)^delta given: what the SIMD batches
    (ringsumo.soa) call, with sab computed once per driver and :func:`pow4`."""
    s_star = s0 + v * T + v * (v - vl) / sab
    r = s_star / gap
    return a * (1.0 - free - r * r)


@njit
def idm_paper(gap, v, vl, v0, T, s0, a, b, delta):
    """Keane & Gao eq. (1): s* = s0 + v T + v (v - vl) / (2 sqrt(a b)); a (1 - (v/v0)^delta - (s*/gap)^2)."""
    return idm_paper_given(gap, v, vl, T, s0, a, 2.0 * np.sqrt(a * b), free_term_paper(v, v0, delta))


# The partials are inlined where they are used: the kernels use the parameter partials of the IDM controller
# only, and the compiler drops them for the humans. acc is computed with the very operations of the forward
# step (the adjoint's branch choices must see the same acceleration); the derivatives multiply by reciprocals.
@njit
def idm_paper_partials(gap, v, vl, v0, T, s0, a, b, delta):
    sab = 2.0 * np.sqrt(a * b)
    inter = v * (v - vl) / sab
    s_star = s0 + v * T + inter
    r = s_star / gap
    free = free_term_paper(v, v0, delta)
    acc = a * (1.0 - free - r * r)
    i_sab = 1.0 / sab
    d_sstar = -2.0 * a * r * (1.0 / gap)  # d acc / d s*
    d_gap = -d_sstar * r
    d_v = -a * free_term_dv(v, v0, delta, free) + d_sstar * (T + (2.0 * v - vl) * i_sab)
    d_vl = d_sstar * (-v * i_sab)
    return (
        acc,
        d_gap,
        d_v,
        d_vl,
        a * delta * free / v0,  # v0
        d_sstar * v,  # T
        d_sstar,  # s0
        (acc - 0.5 * d_sstar * inter) / a,  # a (also inside sqrt(a b))
        d_sstar * (-0.5 * inter / b),
    )  # b


@njit
def idm_sumo(gap, v, vl, v0, T, s0, a, b, free):
    """SUMO's MSCFModel_IDM::_v with one iteration (stepping = dt): s* = s0 + max(0, v T + v (v - vl)/(2 sqrt(a b))).

    The gap is guarded by max(NUMERICAL_EPS, gap) as SUMO does; ``v0`` is SUMO's desired speed
    min(vType maxSpeed, lane speed), which the scenario makes equal to v0; ``free`` is (v/v0)^delta
    (:func:`free_term`), which a vehicle with two candidate leaders computes once. Same operations in the same
    order as SUMO, so the result agrees with SUMO to the bit.
    """
    dyn = v * T + v * (v - vl) / (2.0 * np.sqrt(a * b))
    s = maximum(dyn, 0.0) + s0
    g = maximum(gap, SUMO_NUMERICAL_EPS)
    return a * (1.0 - free - (s * s) / (g * g))


@njit
def idm_sumo_partials(gap, v, vl, v0, T, s0, a, b, free, delta):
    sab = 2.0 * np.sqrt(a * b)
    inter = v * (v - vl) / sab
    dyn = v * T + inter
    on = re(dyn) > 0.0  # the max(0, .) branch that is active
    s = (dyn if on else 0.0 * dyn) + s0
    gap_on = re(gap) > SUMO_NUMERICAL_EPS
    g = gap if gap_on else SUMO_NUMERICAL_EPS + 0.0 * gap
    acc = a * (1.0 - free - (s * s) / (g * g))
    i_g = 1.0 / g
    i_sab = 1.0 / sab
    r = s * i_g
    d_s = -2.0 * a * r * i_g
    d_dyn = d_s if on else 0.0 * d_s
    d_gap = -d_s * r if gap_on else 0.0 * g
    d_v = -a * free_term_dv(v, v0, delta, free) + d_dyn * (T + (2.0 * v - vl) * i_sab)
    d_vl = d_dyn * (-v * i_sab)
    return (
        acc,
        d_gap,
        d_v,
        d_vl,
        a * delta * free / v0,
        d_dyn * v,
        d_s,
        (acc - 0.5 * d_dyn * inter) / a,
        d_dyn * (-0.5 * inter / b),
    )


# numba-inlined twins of the four models (the same source, inlined into the kernel's IR), for the partials
# (idm_partials: the adjoint's forward pass and the calibration's kernel) and the calibration's accelerations
# (idm_inline): as plain calls, LLVM kept the partials (a 9-tuple) out of line there, and the paper's
# gradient was slower (docs/benchmarks.md). The accelerations call the plain compiled functions, shared by
# every kernel, which LLVM inlines: inlined by numba, each kernel compiled longer.
idm_paper_inline = njit(inline="always")(idm_paper.py_func)
idm_paper_partials_inline = njit(inline="always")(idm_paper_partials.py_func)
idm_sumo_inline = njit(inline="always")(idm_sumo.py_func)
idm_sumo_partials_inline = njit(inline="always")(idm_sumo_partials.py_func)

PAPER, SUMO, KRAUSS, ACTION, EIDM = 0, 1, 2, 3, 4  # the humans' model, as the kernels know it: the IDM's two
# forms, SUMO's Krauss (ringsumo.models.krauss: a speed, not an acceleration; on SUMO's Euler step and lanes only,
# kernels.check_choice), SUMO's IDM deciding every k steps (ringsumo.models.action_step: a speed too; on the
# ballistic step and lanes only), or SUMO's EIDM (ringsumo.models.eidm: a speed, and a memory of its own; on SUMO's
# steps and lanes)
FORMS = {"paper": PAPER, "sumo": SUMO, "krauss": KRAUSS, "idm-action": ACTION, "eidm": EIDM}


@njit
def idm_paper_value(gap, v, vl, v0, T, s0, a, b, delta):
    """:func:`idm_paper`, to call from Python."""
    return idm_paper(gap, v, vl, v0, T, s0, a, b, delta)


@njit
def idm_sumo_value(gap, v, vl, v0, T, s0, a, b, delta):
    """:func:`idm_sumo` of the parameters (delta, not the free term), to call from Python."""
    return idm_sumo(gap, v, vl, v0, T, s0, a, b, free_term(v, v0, delta))


def human_accel(form: int):
    """The compiled IDM of ``form`` (PAPER or SUMO), (gap, v, vl, v0, T, s0, a, b, delta) -> acceleration, to call
    from Python (one vehicle at a time: the warm-up's first step)."""
    return {PAPER: idm_paper_value, SUMO: idm_sumo_value}[form]


# A form's IDM of the parameters (gap, v, vl, v0, T, s0, a, b, delta), chosen in Python when a kernel for that
# form is built (ringsumo.kernels, the calibration's kernel), not by a branch on the form's code inside it: numba
# inlines an inlined function's every branch before it prunes the dead ones, so a dispatch on the code in a
# helper made every kernel inline both forms' partials, and compile for them (docs/benchmarks.md).
@njit(inline="always")
def _idm_sumo_of_delta(gap, v, vl, v0, T, s0, a, b, delta):
    return idm_sumo(gap, v, vl, v0, T, s0, a, b, free_term(v, v0, delta))


@njit(inline="always")
def _idm_sumo_inline_of_delta(gap, v, vl, v0, T, s0, a, b, delta):
    return idm_sumo_inline(gap, v, vl, v0, T, s0, a, b, free_term(v, v0, delta))


@njit(inline="always")
def _idm_sumo_partials_of_delta(gap, v, vl, v0, T, s0, a, b, delta):
    return idm_sumo_partials_inline(gap, v, vl, v0, T, s0, a, b, free_term(v, v0, delta), delta)


def _of(form: int, table: dict):
    # the forms without an IDM of their own (Krauss, the action step: speeds, on lanes) get the paper's: a kernel
    # of theirs never reaches the call, its branch pruned (ringsumo.kernels.check_choice allows them lanes only)
    return table.get(form, table[PAPER])


def idm_of(form: int):
    """The IDM of ``form`` (PAPER or SUMO): the plain compiled function, which LLVM inlines."""
    return _of(form, {PAPER: idm_paper, SUMO: _idm_sumo_of_delta})


def idm_inline_of(form: int):
    """The IDM of ``form`` through the numba-inlined twins (the calibration's kernel)."""
    return _of(form, {PAPER: idm_paper_inline, SUMO: _idm_sumo_inline_of_delta})


def idm_partials_of(form: int):
    """The IDM of ``form`` and its partials (the 9-tuple of :func:`idm_paper_partials`), numba-inlined: every
    kernel that takes partials wants them inline (see above)."""
    return _of(form, {PAPER: idm_paper_partials_inline, SUMO: _idm_sumo_partials_of_delta})


# what a specialised kernel calls, by these names, each bound to its form's pick (the choice's second code: the
# core's (flavour, form, geometry) and the calibration's (flavour, form); ringsumo._jit.PerChoice)
idm = PerChoice(lambda choice: idm_of(choice[1]), "idm")
idm_inline = PerChoice(lambda choice: idm_inline_of(choice[1]), "idm_inline")
idm_partials = PerChoice(lambda choice: idm_partials_of(choice[1]), "idm_partials")
