"""The predicates the configuration's validators share (the scenario and its geometry, the ``[sumo]`` table,
sweep files). A leaf: it imports nothing of ringsumo, so that every validator can import it."""

from __future__ import annotations

import math


def integer(x) -> bool:
    """An int that is not a bool (TOML's ``true`` is no count)."""
    return isinstance(x, int) and not isinstance(x, bool)


def number(x) -> bool:
    """A finite int or float that is not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def positive(x) -> bool:
    """A :func:`number` > 0."""
    return number(x) and x > 0
