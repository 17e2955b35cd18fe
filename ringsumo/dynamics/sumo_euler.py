"""SUMO's default step (semi-implicit Euler, MSVehicle::executeMove with gSemiImplicitEulerUpdate):

    v' = max(0, v + dt a)   (MSCFModel_IDM::_v with one iteration, then finalizeSpeed: every other bound is
                             inactive for this ring, see ringsumo.sumo.vtypes)
    x' = x + dt v'          (the position advances with the *new* speed)
"""

from ..models._piecewise import greater, maximum

NAME = "sumo"
IDM_FORM = "sumo"


def step(x, v, a, dt):
    v1 = maximum(v + dt * a, 0.0)
    return x + dt * v1, v1


def step_vjp(v, a, dt, lx1, lv1):
    lvm = (lv1 + dt * lx1) * greater(v + dt * a, 0.0)
    return lx1, lvm, dt * lvm
