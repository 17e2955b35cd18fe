"""SUMO's default step (semi-implicit Euler, MSVehicle::executeMove with gSemiImplicitEulerUpdate):

    v' = max(0, v + dt a)   (MSCFModel_IDM::_v with one iteration, then finalizeSpeed: every other bound is
                             inactive for this ring, see ringsumo.sumo.vtypes)
    x' = x + dt v'          (the position advances with the *new* speed)
"""

import numpy as np

NAME = "sumo"
IDM_FORM = "sumo"


def step(x, v, a, dt):
    v1 = np.maximum(v + dt * a, 0.0)
    return x + dt * v1, v1


def vjp_coeffs(v, a, dt):
    """See forward_euler.vjp_coeffs. Here v' feeds x', so dF/dv' picks up dt dF/dx'."""
    m = (v + dt * a > 0.0) * 1.0
    return dt * m, m, dt * dt * m, dt * m
