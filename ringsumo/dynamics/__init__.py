"""Dynamics flavours: an integrator step, its exact adjoint, and the IDM form the humans use under it.

Each flavour lives in its own module exposing NAME, IDM_FORM, command_speed(v, a, dt) -> v',
step(x, v, a, dt) -> (x', v') and
vjp_coeffs(v, a, dt), the transposed step Jacobian as four coefficient arrays.
"""

from types import ModuleType

from ..errors import ConfigError
from . import forward_euler, sumo_ballistic, sumo_euler

FLAVOURS: dict[str, ModuleType] = {m.NAME: m for m in (forward_euler, sumo_euler, sumo_ballistic)}


def get_flavour(name: str) -> ModuleType:
    if name not in FLAVOURS:
        raise ConfigError("flavour", f"must be one of {', '.join(FLAVOURS)} (got {name!r})")
    return FLAVOURS[name]
