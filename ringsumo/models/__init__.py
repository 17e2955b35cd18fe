"""Human IDM forms and AV controllers: compiled scalar functions (numba), each beside its analytic partials.

Part of the model layer, with ringsumo.scenario, dynamics, ring, kernels, lanes, metrics, errors and _jit
(``MODEL_LAYER`` in tests/test_layering.py, which checks both rules): the only part of ringsumo that
``optimizer`` may import, and it imports nothing of SUMO, the optimiser or the command line.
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
