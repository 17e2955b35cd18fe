"""``mlp``: a small neural controller, one hidden layer of H tanh units, whose weights are its parameters (so the
adjoint gives the gradient with respect to every weight, at the cost of a few rollouts, and the global search
and RL policies of the same shape can tune it).

    x = (gap / GAP_SCALE, v / SPEED_SCALE, vl / SPEED_SCALE)          inputs, of order 1 on the built-in rings
    h_j = tanh(sum_k W1[j, k] x_k + b1[j]),  j = 0 .. H-1
    a = A_MAX tanh(sum_j w2[j] h_j + b2)                              [m/s^2], within (-A_MAX, A_MAX)

Parameters, in this order (P = 5 H + 1, all dimensionless; H is read from P): W1 row by row (3 H), b1 (H),
w2 (H), b2. ``mlp`` has H = DEFAULT_HIDDEN; ``mlp-H`` any other H (ringsumo.models.controllers.get_controller).

Analytic partials: with s = A_MAX (1 - tanh(z)^2) and c_j = 1 - h_j^2,
da/db2 = s, da/dw2_j = s h_j, da/db1_j = s w2_j c_j, da/dW1[j, k] = s w2_j c_j x_k, and
da/dx_k = sum_j s w2_j c_j W1[j, k] (divided by the input's scale for da/dgap, da/dv, da/dvl). Smooth
everywhere: no branch, so complex step and the adjoint see the same function.

Weights are saved and loaded as npz (:func:`save`, :func:`load`): arrays W1 (H, 3), b1 (H,), w2 (H,), b2 (1,).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._jit import njit
from ..errors import ConfigError

GAP_SCALE = 20.0  # [m] the gap input's scale
SPEED_SCALE = 20.0  # [m/s] the speed inputs' scale
A_MAX = 3.0  # [m/s^2] the output's bound: a in (-A_MAX, A_MAX)
DEFAULT_HIDDEN = 8  # hidden units of ``mlp``
N_INPUTS = 3


def n_params(hidden: int) -> int:
    return (N_INPUTS + 2) * hidden + 1


def hidden_of(n: int) -> int:
    return (n - 1) // (N_INPUTS + 2)


def param_names(hidden: int) -> tuple[str, ...]:
    names = [f"W1_{j}_{k}" for j in range(hidden) for k in range(N_INPUTS)]
    return tuple(names + [f"b1_{j}" for j in range(hidden)] + [f"w2_{j}" for j in range(hidden)] + ["b2"])


def start_weights(hidden: int) -> tuple[float, ...]:
    """The default and the optimiser's start: a network that drives, safely. Unit 0 a headway term,
    tanh((gap - 2 s v - 10 m) / 20 m), weighted 1 in the output; unit 1 a closing-speed term,
    tanh(4 (vl - v) / 20 m/s), weighted 2 (it brakes early: the output's bound leaves 3 m/s^2 of braking);
    every other weight a fixed small draw (seed 0, N(0, 0.1^2)), so that no weight's gradient is zero by
    symmetry. A random network brakes the AV to a stop or drives it into its leader; this one drives the
    `paper` and `sumo-twin` horizons without a collision (tests/test_mlp.py)."""
    rng = np.random.default_rng(0)
    W1 = rng.normal(0.0, 0.1, (hidden, N_INPUTS))
    b1 = rng.normal(0.0, 0.1, hidden)
    w2 = rng.normal(0.0, 0.1, hidden)
    W1[0], b1[0], w2[0] = (1.0, -2.0, 0.0), -0.5, 1.0
    if hidden > 1:
        W1[1], b1[1], w2[1] = (0.0, -4.0, 4.0), 0.0, 2.0
    return tuple(float(x) for x in np.concatenate([W1.ravel(), b1, w2, [0.0]]))


@njit
def accel(gap, v, vl, p):
    H = (p.shape[0] - 1) // 5
    x0, x1, x2 = gap / GAP_SCALE, v / SPEED_SCALE, vl / SPEED_SCALE
    z = p[5 * H] + 0.0 * gap
    for j in range(H):
        h = np.tanh(p[3 * j] * x0 + p[3 * j + 1] * x1 + p[3 * j + 2] * x2 + p[3 * H + j])
        z = z + p[4 * H + j] * h
    return A_MAX * np.tanh(z)


@njit
def partials(gap, v, vl, p, dp):
    H = (p.shape[0] - 1) // 5
    x0, x1, x2 = gap / GAP_SCALE, v / SPEED_SCALE, vl / SPEED_SCALE
    z = p[5 * H] + 0.0 * gap
    for j in range(H):  # the hidden layer, kept in dp's b1 slots until s is known
        h = np.tanh(p[3 * j] * x0 + p[3 * j + 1] * x1 + p[3 * j + 2] * x2 + p[3 * H + j])
        dp[3 * H + j] = h
        z = z + p[4 * H + j] * h
    t = np.tanh(z)
    s = A_MAX * (1.0 - t * t)
    dx0, dx1, dx2 = 0.0 * z, 0.0 * z, 0.0 * z
    for j in range(H):
        h = dp[3 * H + j]
        dp[4 * H + j] = s * h
        e = s * p[4 * H + j] * (1.0 - h * h)  # da / d(pre-activation of unit j)
        dp[3 * H + j] = e
        dp[3 * j], dp[3 * j + 1], dp[3 * j + 2] = e * x0, e * x1, e * x2
        dx0 = dx0 + e * p[3 * j]
        dx1 = dx1 + e * p[3 * j + 1]
        dx2 = dx2 + e * p[3 * j + 2]
    dp[5 * H] = s
    return A_MAX * t, dx0 / GAP_SCALE, dx1 / SPEED_SCALE, dx2 / SPEED_SCALE


def save(path, params) -> Path:
    """The weights of an ``mlp`` parameter vector as an npz of W1, b1, w2, b2."""
    p = np.asarray(params, dtype=float)
    H = hidden_of(p.size)
    if H < 1 or p.size != n_params(H):
        raise ConfigError("params", f"an mlp takes 5 H + 1 values (got {p.size})")
    path = Path(path)
    np.savez(path, W1=p[: 3 * H].reshape(H, 3), b1=p[3 * H : 4 * H], w2=p[4 * H : 5 * H], b2=p[5 * H :])
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def load(path) -> np.ndarray:
    """An ``mlp`` parameter vector from an npz of W1 (H, 3), b1 (H,), w2 (H,), b2 (1,); one-line ConfigError."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            W1, b1, w2, b2 = (np.asarray(z[k], dtype=float) for k in ("W1", "b1", "w2", "b2"))
    except (OSError, KeyError, ValueError) as e:
        raise ConfigError("params", f"cannot read mlp weights from {path}: {str(e).splitlines()[0]}") from None
    H = W1.shape[0] if W1.ndim == 2 else 0
    if H < 1 or W1.shape != (H, 3) or b1.shape != (H,) or w2.shape != (H,) or b2.shape != (1,):
        raise ConfigError("params", f"{path}: need W1 (H, 3), b1 (H,), w2 (H,), b2 (1,), got W1 {W1.shape}")
    return np.concatenate([W1.ravel(), b1, w2, b2])
