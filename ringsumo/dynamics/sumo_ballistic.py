"""SUMO's ballistic step (--step-method.ballistic; MSVehicle::executeMove / updateState):

    v' = max(0, v + dt a), 0 below NUMERICAL_EPS_SPEED, as in the `sumo` flavour
    x' = x + dt (v + v')/2   (constant acceleration over the step)

SUMO's stop-within-the-step branch (x' = x - v^2/(2a)) needs v' < 0, which the IDM's max(0, .) and the AV's
command speed never produce, so it is not modelled.
"""

from .._jit import njit
from ..models._piecewise import re
from .sumo_euler import command_speed, speed_floor  # the same speed law: only the position update differs

NAME = "sumo-ballistic"
CODE = 2
IDM_FORM = "sumo"
# positions are lane positions and SUMO's gap arithmetic applies, next lane's last car included (ringsumo.lanes)
LANES = True
MATCHES_SUMO = True
BALLISTIC = True


@njit
def step(x, v, a, dt):
    v1 = command_speed(v, a, dt)
    acc = (v1 - v) / dt  # SUMO's order of operations (MSVehicle::executeMove), for rounding-level agreement
    return x + (v + 0.5 * (acc * dt)) * dt, v1


@njit
def vjp_coeffs(v, a, dt):
    """dx'/dv = dt/2 (1 + m), dx'/da = dt^2 m / 2, dv'/dv = m, dv'/da = dt m."""
    m = 1.0 if re(v + dt * a) >= speed_floor(dt) else 0.0
    return 0.5 * dt * (1.0 + m), m, 0.5 * dt * dt * m, dt * m


__all__ = ["NAME", "CODE", "IDM_FORM", "LANES", "MATCHES_SUMO", "BALLISTIC", "step", "vjp_coeffs", "command_speed"]
