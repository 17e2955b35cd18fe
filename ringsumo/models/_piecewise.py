"""Piecewise primitives that also run on complex arrays.

The complex-step derivative check (tests) pushes complex numbers through the very same model code, so
every branch decision is taken on the real part; on real arrays these are the plain NumPy ufuncs.
"""

import numpy as np


def _re(z):
    return z.real if np.iscomplexobj(z) else z


def maximum(a, b):
    if np.iscomplexobj(a) or np.iscomplexobj(b):
        return np.where(_re(a) >= _re(b), a, b)
    return np.maximum(a, b)


def minimum(a, b):
    if np.iscomplexobj(a) or np.iscomplexobj(b):
        return np.where(_re(a) <= _re(b), a, b)
    return np.minimum(a, b)


def clip(z, lo, hi):
    return minimum(maximum(z, lo), hi)


def greater(a, b):
    """a > b on the real parts: the mask of a branch."""
    return _re(a) > _re(b)


def col(p, j):
    """Parameter j of a parameter array of shape (P,) or (B, P), shaped to broadcast over the AVs axis."""
    return p[..., j, None]
