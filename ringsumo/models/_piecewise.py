"""The few primitives the compiled models share, written so one source serves float64 and complex128.

The kernels compile for complex128 as well as float64 so that the complex-step check differentiates the very
code that runs (``tests/test_adjoint.py``). numba has no ordering of complex numbers, so every comparison goes
through the real part, as NumPy's lexicographic order of complex numbers would: the complex run takes the same
branches as the real one.
"""

from .._jit import njit


@njit
def re(z):
    """The real part (a float is its own)."""
    return z.real


@njit
def minimum(a, b):
    return a if re(a) <= re(b) else b


@njit
def maximum(a, b):
    return a if re(a) >= re(b) else b
