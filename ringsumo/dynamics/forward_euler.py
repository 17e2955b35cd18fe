"""The paper's integrator: explicit (forward) Euler with a speed floor.

    x' = x + dt v,   v' = v + dt a,   with a replaced by -v/dt where the speed would go negative,
i.e. v' = max(v + dt a, 0) while the position still advances with the old speed.
"""

from .._jit import njit
from ..models._piecewise import maximum, re

NAME = "forward-euler"
CODE = 0
IDM_FORM = "paper"
LANES = False  # ring coordinates; humans react to their leader only
MATCHES_SUMO = False  # its step is not SUMO's: its runs are not expected to agree with SUMO's
BALLISTIC = False


@njit
def command_speed(v, a, dt):
    """The next speed for acceleration a (for an AV in SUMO, the value handed to vehicle.setSpeed)."""
    return maximum(v + dt * a, 0.0)


@njit
def step(x, v, a, dt):
    return x + dt * v, command_speed(v, a, dt)


@njit
def vjp_coeffs(v, a, dt):
    """(alpha, beta, gamma, eps) with dF/dx = dF/dx', dF/dv = alpha dF/dx' + beta dF/dv',
    dF/da = gamma dF/dx' + eps dF/dv' -- the transposed Jacobian of one step (active branch of the floor)."""
    m = 1.0 if re(v + dt * a) > 0.0 else 0.0
    return dt, m, 0.0, dt * m
