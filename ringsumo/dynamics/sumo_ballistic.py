"""SUMO's ballistic step (--step-method.ballistic; MSVehicle::executeMove / updateState):

    v' = max(0, v + dt a), 0 below NUMERICAL_EPS_SPEED, as in the `sumo` flavour
    x' = x + dt (v + v')/2   (constant acceleration over the step)

SUMO's stop-within-the-step branch (x' = x - v^2/(2a)) needs v' < 0, which the IDM's max(0, .) and the AV's
command speed never produce, so it is not modelled.
"""


from .sumo_euler import command_speed, speed_floor  # the same speed law: only the position update differs

NAME = "sumo-ballistic"
IDM_FORM = "sumo"
# positions are lane positions and SUMO's gap arithmetic applies, next lane's last car included (ringsumo.lanes)
NEXT_EDGE_ANTICIPATION = True


def step(x, v, a, dt):
    v1 = command_speed(v, a, dt)
    acc = (v1 - v) / dt  # SUMO's order of operations (MSVehicle::executeMove), for rounding-level agreement
    return x + (v + 0.5 * (acc * dt)) * dt, v1


def vjp_coeffs(v, a, dt):
    """dx'/dv = dt/2 (1 + m), dx'/da = dt^2 m / 2, dv'/dv = m, dv'/da = dt m."""
    m = (v + dt * a >= speed_floor(dt)) * 1.0
    return 0.5 * dt * (1.0 + m), m, 0.5 * dt * dt * m, dt * m


__all__ = ["NAME", "IDM_FORM", "NEXT_EDGE_ANTICIPATION", "step", "vjp_coeffs", "command_speed"]
