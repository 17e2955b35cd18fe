"""A controller's uniform-flow equilibrium, as the stability analysis (ringsumo.linear_stability) asks it.

It is carried on the controller's spec (``ControllerSpec.equilibria``): the built-ins' beside their laws
(``follower_stopper.EQUILIBRIA``, ...), an external controller's given to its ExternalController
(``equilibria=``). A controller without one is refused by the analysis in one line. This module is a leaf
below the controllers' modules (plain Python: nothing here is compiled).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# what Equilibria.gaps returns where an AV holds no gap at the speed asked
SLOWER = (math.inf, math.inf)  # none at this speed: the speed must fall
FASTER = (-math.inf, -math.inf)  # none at this speed: the speed must rise


def no_breakpoints(p: np.ndarray) -> tuple[float, ...]:
    return ()


def unbounded(p: np.ndarray) -> float:
    return math.inf


def no_reason(p: np.ndarray, v: float) -> str | None:
    return None


@dataclass(frozen=True)
class Equilibria:
    """Where an AV of one controller is at rest relative to a leader at its own speed.

    ``gaps(p, delta, v)``: (lo, hi) [m], the gaps at which an AV with parameters p (the humans' IDM exponent
    delta beside them) holds a leader's speed v [m/s]; lo == hi one gap, lo < hi an interval, SLOWER or FASTER
    none. ``definition``: how the equilibrium is defined, one sentence (the analysis records it).
    ``breakpoints(p)``: speeds [m/s] at which its gaps open to an interval (the ring's solver tries them
    exactly). ``top_speed(p)``: the speed its equilibria lie below [m/s] (the solver's ceiling, the IDM's v0).
    ``why_not(p, v)``: why it holds no gap near speed v, for the refusal's one line (None: say it by the
    definition). ``from_above``: its gap lies on a boundary of its piecewise law, met from above (the region
    whose partials are linearised): the analysis nudges the computed gaps onto that side by ulps."""

    gaps: Callable[[np.ndarray, float, float], tuple[float, float]]
    definition: str
    breakpoints: Callable[[np.ndarray], tuple[float, ...]] = no_breakpoints
    top_speed: Callable[[np.ndarray], float] = unbounded
    why_not: Callable[[np.ndarray, float], str | None] = no_reason
    from_above: bool = False
