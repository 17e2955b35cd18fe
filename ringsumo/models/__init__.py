"""Model layer: human IDM forms and AV controllers, compiled scalar functions (numba), each beside its analytic
partials.

This is the only part of ringsumo that ``optimizer`` may import.
"""

from .controllers import CONTROLLERS, ControllerSpec, get_controller
from .idm import idm_paper, idm_paper_partials, idm_sumo, idm_sumo_partials

__all__ = [
    "CONTROLLERS",
    "ControllerSpec",
    "get_controller",
    "idm_paper",
    "idm_paper_partials",
    "idm_sumo",
    "idm_sumo_partials",
]
