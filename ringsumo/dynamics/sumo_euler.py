"""SUMO's default step (semi-implicit Euler; MSVehicle::executeMove with gSemiImplicitEulerUpdate):

v' = max(0, v + dt a), and 0 where it is below NUMERICAL_EPS_SPEED = 0.1 NUMERICAL_EPS dt
     (MSCFModel_IDM::_v with one sub-step, then executeMove's zeroing of tiny speeds; every other bound in
     MSCFModel::finalizeSpeed is inactive on this ring -- see ringsumo.sumo.vtypes)
x' = x + dt v'   (the position advances with the *new* speed)
"""

from .._jit import njit
from ..models._piecewise import re
from ..models.idm import sumo_speed_floor as speed_floor  # speeds below it become 0 (NUMERICAL_EPS_SPEED)

NAME = "sumo"
CODE = 1
IDM_FORM = "sumo"
# positions are lane positions and SUMO's gap arithmetic applies, next lane's last car included (ringsumo.lanes)
LANES = True
MATCHES_SUMO = True
BALLISTIC = False


@njit
def command_speed(v, a, dt):
    """The next speed for acceleration a; for an AV it is the value handed to SUMO's vehicle.setSpeed."""
    v1 = v + dt * a
    return 0.0 * v1 if re(v1) < speed_floor(dt) else v1


@njit
def step(x, v, a, dt):
    v1 = command_speed(v, a, dt)
    return x + dt * v1, v1


@njit
def vjp_coeffs(v, a, dt):
    """See forward_euler.vjp_coeffs. Here v' feeds x', so dF/dv' picks up dt dF/dx'."""
    m = 1.0 if re(v + dt * a) >= speed_floor(dt) else 0.0
    return dt * m, m, dt * dt * m, dt * m
