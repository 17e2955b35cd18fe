"""ringsumo: optimise an autonomous-vehicle controller on a ring road with a global search and an exact adjoint
gradient, then validate it in SUMO through libsumo.

    import ringsumo
    sc = ringsumo.load_scenario("paper", horizon_steps=300)
    r = ringsumo.simulate(sc, "fs")
    o = ringsumo.optimize(sc, "idm", maxiter=5)
    v = ringsumo.validate(sc, "fs")

See ringsumo.api for the functions and what they return.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("ringsumo")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"

__all__ = ["__version__", "load_scenario", "simulate", "gradient", "optimize", "validate"]


def __getattr__(name):  # the API is imported when first used: `import ringsumo` loads nothing heavy
    if name in __all__:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'ringsumo' has no attribute {name!r}")
