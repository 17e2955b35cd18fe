"""A constant time-gap (CTG) controller, the adaptive-cruise-control law most production systems start from,
as a ringsumo controller defined outside ringsumo.

    a = clip(k_gap (gap - s0 - h v) + k_speed (v_l - v), A_MIN, A_MAX)

Parameters, in this order:
    s0       [m]      standstill gap
    h        [s]      time gap
    k_gap    [1/s^2]  gain on the gap error
    k_speed  [1/s]    gain on the speed difference to the leader

The functions follow ringsumo's contract (ringsumo.models.external): plain functions numba compiles for real
and for complex numbers, comparisons on real parts (re, minimum, maximum), the partials beside the model.
"""

from ringsumo.models.external import ExternalController, maximum, minimum, re

A_MIN, A_MAX = -5.0, 2.0  # acceleration clamp [m/s^2]


def accel(gap, v, vl, p):
    s0, h, k_gap, k_speed = p[0], p[1], p[2], p[3]
    raw = k_gap * (gap - s0 - h * v) + k_speed * (vl - v)
    return minimum(maximum(raw, A_MIN), A_MAX)


def partials(gap, v, vl, p, dp):
    s0, h, k_gap, k_speed = p[0], p[1], p[2], p[3]
    e = gap - s0 - h * v
    raw = k_gap * e + k_speed * (vl - v)
    m = 1.0 if (re(raw) > A_MIN and A_MAX > re(raw)) else 0.0  # 1 where the clamp is inactive
    dp[0] = -m * k_gap
    dp[1] = -m * k_gap * v
    dp[2] = m * e
    dp[3] = m * (vl - v)
    return minimum(maximum(raw, A_MIN), A_MAX), m * k_gap, m * (-k_gap * h - k_speed), m * k_speed


CONTROLLER = ExternalController(
    "ctg",
    accel,
    partials,
    param_names=("s0", "h", "k_gap", "k_speed"),
    param_units=("m", "s", "1/s^2", "1/s"),
    default_params=(4.0, 1.2, 0.2, 0.6),
    bounds=((1.0, 10.0), (0.5, 3.0), (0.02, 1.0), (0.1, 2.0)),
    positive=("h", "k_gap"),
    description="constant time-gap controller (example package examples/my_controller)",
)
