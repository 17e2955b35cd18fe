"""The few primitives the controllers share.

Piecewise parts use ``minimum``, ``maximum`` and ``where`` from here: on arrays they are the NumPy ufuncs (on
complex arrays NumPy orders lexicographically, real part first, so the complex-step check runs the very same
code and branches); on plain scalars -- one AV, one parameter set, the hot path of a rollout -- they are Python
comparisons, a tenth of the cost of a ufunc call on a 1-element array. Same code, same values.
"""

import numpy as np

_nd = np.ndarray


def minimum(a, b):
    if type(a) is _nd or type(b) is _nd:
        return np.minimum(a, b)
    return a if a <= b else b


def maximum(a, b):
    if type(a) is _nd or type(b) is _nd:
        return np.maximum(a, b)
    return a if a >= b else b


def where(cond, a, b):
    if type(cond) is _nd:
        return np.where(cond, a, b)
    return a if cond else b


def columns(p):
    """The parameters, each shaped to broadcast over the AVs axis: of a vector (P,) as scalars, of a batch
    (B, P) as (B, 1) columns, of per-AV parameters (1 or B, k, P) as (1 or B, k) arrays."""
    if p.ndim >= 3:
        return np.moveaxis(p, -1, 0)
    return p.T[..., None] if p.ndim > 1 else p


def col(p, j):
    """Parameter j of (P,), (B, P) or per-AV (1 or B, k, P), shaped as in :func:`columns`."""
    if p.ndim >= 3:
        return p[..., j]
    return p[..., j, None] if p.ndim > 1 else p[j]
