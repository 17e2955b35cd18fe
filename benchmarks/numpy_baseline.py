"""The speed baseline: the `paper` step (forward Euler, the paper's IDM, one FollowerStopper AV) as a plain
NumPy vectorised implementation, the way a Python simulator of this ring is usually written. Not used by
ringsumo; bench_simulator.py checks that it gives the compiled core's mean speed before timing both."""

import numpy as np


def paper_rollout(x0, v0, steps, L, length, human, av, p, dt):
    """Recorded (steps+1, n) positions and speeds; ``human`` = (v0, T, s0, a, b, delta), ``p`` FS's 8 values."""
    v0_, T, s0, a, b, delta = human
    sab = 2.0 * np.sqrt(a * b)
    n = x0.size
    lead = np.roll(np.arange(n), 1)
    seam = np.zeros(n)
    seam[0] = L
    X = np.empty((steps + 1, n))
    V = np.empty_like(X)
    x, v = x0.copy(), v0.copy()
    X[0], V[0] = x, v
    d1, d2, d3, x1, x2, x3, U, k = p
    for t in range(steps):
        vl = v[lead]
        g = x[lead] - x - length + seam
        s = s0 + v * T + v * (v - vl) / sab
        acc = a * (1.0 - (v / v0_) ** delta - (s / g) ** 2)
        # FollowerStopper on the AV (scalars)
        dvm = min(vl[av] - v[av], 0.0)
        w = 0.5 * dvm * dvm
        dx1, dx2, dx3 = x1 + w / d1, x2 + w / d2, x3 + w / d3
        vbar = min(max(vl[av], 0.0), U)
        ga = g[av]
        if ga < dx1:
            cmd = 0.0
        elif ga < dx2:
            cmd = vbar * (ga - dx1) / max(dx2 - dx1, 1e-12)
        elif ga < dx3:
            cmd = vbar + (U - vbar) * (ga - dx2) / max(dx3 - dx2, 1e-12)
        else:
            cmd = U
        acc[av] = min(max(k * (cmd - v[av]), -5.0), 2.0)
        x = x + dt * v
        v = np.maximum(v + dt * acc, 0.0)
        if x[-1] >= L:
            x = x - L
        X[t + 1], V[t + 1] = x, v
    return X, V
