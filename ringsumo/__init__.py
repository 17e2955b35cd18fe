"""ringsumo: optimise an autonomous-vehicle controller on a ring road with a global search and an exact adjoint
gradient, then validate it in SUMO through libsumo.

    import ringsumo
    sc = ringsumo.load_scenario("paper", horizon_steps=300)
    r = ringsumo.simulate(sc, "fs")
    o = ringsumo.optimize(sc, "idm", maxiter=5)
    v = ringsumo.validate(sc, "fs")

See ringsumo.api for the functions and what they return.
"""

import logging as _logging
import sys as _sys
from importlib import util as _util
from pathlib import Path as _Path

from .version import VERSION as __version__


def _mount_optimizer() -> None:
    """The optimiser is the repository's top-level ``optimizer/`` folder, installed as ``ringsumo/optimizer``
    (pyproject's package-dir) so that nothing generic lands in site-packages. Run from a source checkout, the
    folder sits beside this package instead: mount it under the same name, so one import works in both."""
    here = _Path(__file__).resolve().parent
    src = here.parent / "optimizer"
    if (here / "optimizer").is_dir() or not (src / "__init__.py").is_file() or __name__ + ".optimizer" in _sys.modules:
        return
    spec = _util.spec_from_file_location(
        __name__ + ".optimizer", src / "__init__.py", submodule_search_locations=[str(src)]
    )
    assert spec is not None and spec.loader is not None
    module = _util.module_from_spec(spec)
    _sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    globals()["optimizer"] = module  # what the import system does for a subpackage it finds itself


_mount_optimizer()

# a library says nothing unless the program configures logging or asks (progress=True; ringsumo.progress)
_logging.getLogger(__name__).addHandler(_logging.NullHandler())

__all__ = [
    "__version__",
    "load_scenario",
    "load_ensemble",
    "simulate",
    "gradient",
    "optimize",
    "validate",
    "stability",
    "calibrate",
]


def __getattr__(name):  # the API is imported when first used: `import ringsumo` loads nothing heavy
    if name in __all__:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'ringsumo' has no attribute {name!r}")
