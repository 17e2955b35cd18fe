"""The safety layer (``safety = true`` in a scenario): any controller's command capped by a safe speed.

The AV may not ask for more than the acceleration that brings it, within the time tau, to the speed from which
it still stops behind its leader when both brake at the stated deceleration b, keeping s (the safe speed of
Gipps 1981; SUMO's Krauss model rests on the same idea):

    d   = max(gap - s, 0)                               the room beyond the distance kept [m]
    v_s = -b tau + sqrt((b tau)^2 + vl^2 + 2 b d)       the safe speed [m/s]
    a   = min(a_ctrl, (v_s - v) / tau)                  the command [m/s^2]

It is a controller wrapped round the controller, compiled once per controller: the SUMO coupling calls the
kernels' controller, so the same function runs in both simulators and the twin stays bit-equal. Its partials
are the active branch's: the controller's where it is obeyed, the cap's (which no controller parameter moves)
where the cap binds. The layer's three numbers (b, s, tau) are appended to each AV's parameter row by the
record (ringsumo.ring.RingSystem.rings), after the controller's own inputs, and are not tuned.
"""

from __future__ import annotations

import re as _re
import types

import numba
import numpy as np

from .._jit import njit
from ._piecewise import maximum, re

N_PARAMS = 3  # (b [m/s^2], s [m], tau [s]), at the end of the row


@njit
def cap(gap, v, vl, b, s, tau):
    """The largest acceleration [m/s^2] the layer lets through: to the safe speed within tau."""
    bt = b * tau
    return (-bt + (bt * bt + vl * vl + 2.0 * b * maximum(gap - s, 0.0 * gap)) ** 0.5 - v) / tau


@njit
def cap_partials(gap, v, vl, b, s, tau):
    """(cap, d/dgap, d/dv, d/dvl); the root is at least b tau > 0, so every derivative is finite."""
    bt = b * tau
    d = gap - s
    room = re(d) > 0.0
    root = (bt * bt + vl * vl + 2.0 * b * (d if room else 0.0 * d)) ** 0.5
    dg = (b / root) / tau if room else 0.0 * gap
    return (-bt + root - v) / tau, dg, -1.0 / tau + 0.0 * v, (vl / root) / tau


def cap_numpy(gap, v, vl, b: float, s: float, tau: float):
    """:func:`cap` on arrays, for the reports (how often the layer binds): the same arithmetic."""
    bt = b * tau
    return (-bt + np.sqrt(bt * bt + vl * vl + 2.0 * b * np.maximum(gap - s, 0.0)) - v) / tau


def _build(n: int):
    """The wrapper of a controller with n inputs in its row (the layer's three follow them); ``base_accel`` and
    ``base_partials`` are bound per controller by :func:`wrap`."""

    def safe_accel(gap, v, vl, p):
        a = base_accel(gap, v, vl, p[:n])  # type: ignore[name-defined]  # noqa: F821
        c = cap(gap, v, vl, p[n], p[n + 1], p[n + 2])
        return a if re(a) <= re(c) else c

    def safe_partials(gap, v, vl, p, dp):
        a, dg, dv, dvl = base_partials(gap, v, vl, p[:n], dp[:n])  # type: ignore[name-defined]  # noqa: F821
        for j in range(n, n + N_PARAMS):
            dp[j] = 0.0 * dp[j]
        c, cg, cv, cvl = cap_partials(gap, v, vl, p[n], p[n + 1], p[n + 2])
        if re(a) <= re(c):
            return a, dg, dv, dvl
        for j in range(n):  # the cap binds: the command no longer depends on the controller's parameters
            dp[j] = 0.0 * dp[j]
        return c, cg, cv, cvl

    return safe_accel, safe_partials


_WRAPPED: dict = {}


def wrap(accel, partials, n: int, name: str, cache: bool = True) -> tuple:
    """The safe controller (two njit dispatchers) round a controller's njit dispatchers ``accel`` and
    ``partials`` of n inputs, named ``name`` (one name per controller: it names the cache entries).

    The controller's functions are bound as the wrapper's globals, not closed over: numba keys its disk cache
    on a closure's contents, and a dispatcher's key is new in every process (ringsumo._jit.Specialised). So the
    name must tell the controllers apart; ``cache=False`` for a controller whose code is not ringsumo's (an
    external one: a change of it would not reach the cache's key)."""
    key = (name, n, accel, partials)
    if key not in _WRAPPED:
        made = []
        tag = _re.sub(r"\W+", "_", name)
        for f in _build(n):
            glob = dict(f.__globals__, base_accel=accel, base_partials=partials)
            g = types.FunctionType(f.__code__, glob, f.__name__, f.__defaults__, f.__closure__)
            g.__qualname__ = f"{f.__name__}__{tag}"  # its own entry in the disk cache
            made.append(njit(g) if cache else numba.njit(error_model="numpy", nogil=True)(g))
        _WRAPPED[key] = tuple(made)
    return _WRAPPED[key]
