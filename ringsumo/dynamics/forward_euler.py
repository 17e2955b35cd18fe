"""The paper's integrator: explicit (forward) Euler with a speed floor.

    x' = x + dt v,   v' = v + dt a,   with a replaced by -v/dt where the speed would go negative,
i.e. v' = max(v + dt a, 0) while the position still advances with the old speed.
"""

from ..models._piecewise import greater, maximum

NAME = "forward-euler"
IDM_FORM = "paper"


def step(x, v, a, dt):
    return x + dt * v, maximum(v + dt * a, 0.0)


def step_vjp(v, a, dt, lx1, lv1):
    """Adjoint of one step: given dF/dx', dF/dv', return (dF/dx, dF/dv, dF/da) through this step."""
    lvm = lv1 * greater(v + dt * a, 0.0)
    return lx1, dt * lx1 + lvm, dt * lvm
