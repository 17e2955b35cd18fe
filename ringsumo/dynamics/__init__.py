"""Dynamics flavours: an integrator step, its exact adjoint, and the IDM form the humans use under it.

Each flavour lives in its own module: NAME, IDM_FORM, LANES (whether positions are SUMO lane positions, with
SUMO's gap arithmetic: ringsumo.lanes), MATCHES_SUMO (whether it reproduces SUMO's step, so that its runs are
checked against SUMO's), BALLISTIC (SUMO runs it with --step-method.ballistic), and compiled scalar functions
command_speed(v, a, dt) -> v', step(x, v, a, dt) -> (x', v') and vjp_coeffs(v, a, dt), the transposed step
Jacobian as four coefficients.

The flavour is a compile-time choice of the kernels (ringsumo.kernels.Choice): ringsumo.kernels.advance and
the dispatches here (:func:`command_speed`, what the SUMO coupling commands; :func:`vjp_coeffs`, the adjoint)
compare the flavour's CODE, which in a specialised kernel is a constant, so numba keeps the chosen flavour's
functions and prunes the others before it types anything. The scalar functions are plain compiled functions
(not inlined by numba: each is compiled once and shared by every kernel; LLVM inlines them where they run).
"""

from types import ModuleType

from .._jit import njit
from ..errors import ConfigError
from . import forward_euler, sumo_ballistic, sumo_euler

# the one registry of the flavours, by name (the scenario's choices, the SUMO checks' matching flavours)
FLAVOURS: dict[str, ModuleType] = {m.NAME: m for m in (forward_euler, sumo_euler, sumo_ballistic)}
FORWARD_EULER, SUMO_EULER, SUMO_BALLISTIC = forward_euler.CODE, sumo_euler.CODE, sumo_ballistic.CODE


def get_flavour(name: str) -> ModuleType:
    if name not in FLAVOURS:
        raise ConfigError("flavour", f"must be one of {', '.join(FLAVOURS)} (got {name!r})")
    return FLAVOURS[name]


# A code without a branch raises: it must not run another integrator.
@njit(inline="always")
def command_speed(code, v, a, dt):
    if code == FORWARD_EULER:
        return forward_euler.command_speed(v, a, dt)
    if code == SUMO_EULER or code == SUMO_BALLISTIC:
        return sumo_euler.command_speed(v, a, dt)  # the ballistic step has the same speed law
    raise ValueError("a flavour code with no branch in ringsumo.dynamics.command_speed")


@njit(inline="always")
def vjp_coeffs(code, v, a, dt):
    if code == FORWARD_EULER:
        return forward_euler.vjp_coeffs(v, a, dt)
    if code == SUMO_EULER:
        return sumo_euler.vjp_coeffs(v, a, dt)
    if code == SUMO_BALLISTIC:
        return sumo_ballistic.vjp_coeffs(v, a, dt)
    raise ValueError("a flavour code with no branch in ringsumo.dynamics.vjp_coeffs")
