"""Helpers shared by the controllers.

The models use plain np.maximum / np.minimum / np.clip and comparisons: on complex arrays NumPy orders
lexicographically (real part first), so the complex-step derivative check runs the very same code and takes
the same branches.
"""


def col(p, j):
    """Parameter j of a parameter array of shape (P,) or (B, P), shaped to broadcast over the AVs axis."""
    return p[..., j, None]
