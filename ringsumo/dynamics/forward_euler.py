"""The paper's integrator: explicit (forward) Euler with a speed floor.

    x' = x + dt v,   v' = v + dt a,   with a replaced by -v/dt where the speed would go negative,
i.e. v' = max(v + dt a, 0) while the position still advances with the old speed.
"""

import numpy as np

NAME = "forward-euler"
IDM_FORM = "paper"
NEXT_EDGE_ANTICIPATION = False  # humans react to their leader only


def command_speed(v, a, dt):
    """The next speed for acceleration a (for an AV in SUMO, the value handed to vehicle.setSpeed)."""
    return np.maximum(v + dt * a, 0.0)


def step(x, v, a, dt):
    return x + dt * v, command_speed(v, a, dt)


def vjp_coeffs(v, a, dt):
    """(alpha, beta, gamma, eps) with dF/dx = dF/dx', dF/dv = alpha dF/dx' + beta dF/dv',
    dF/da = gamma dF/dx' + eps dF/dv' -- the transposed Jacobian of one step (active branch of the floor)."""
    m = (v + dt * a > 0.0) * 1.0
    return dt + 0.0 * m, m, 0.0 * m, dt * m
