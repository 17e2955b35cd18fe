"""The optimiser layer: the loss, its exact adjoint gradient and the optimisers over a controller's parameters.

It never imports SUMO or the command line. One entry point, :func:`minimize` (``_minimize.py``), dispatches
on ``METHODS`` and returns one ``OptimizeResult``. Imported on first use: scipy and pycma load only for the
commands that optimise, not for every command that imports the loss or the adjoint."""

from typing import Any

__all__ = ["minimize", "METHODS", "DEFAULT_METHOD", "options_of", "OptimizeResult"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import _minimize

        return getattr(_minimize, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
