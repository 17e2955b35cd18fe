"""How smooth is the paper's loss in each controller's parameters? Scans along short segments, one batched run.

    python benchmarks/loss_landscape.py [--scenario paper] [--points 101]

For each controller and segment length h (in unit-box coordinates, a seeded random direction), F is evaluated
at evenly spaced points and two figures are printed:
  spread      (max F - min F) / |mean F| along the segment
  sign flips  the fraction of consecutive differences that change sign: near 0 for a function that is smooth at
              that scale, about 2/3 for noise.
A local optimiser sees a landscape like the one at the scale of its steps. Where the sign flips stay near 2/3
down to tiny h, the value a local run ends at is set by which point it happens to stop on, not by its gradient.

Points: each controller's x0; for FollowerStopper also where bench_optimizer.py's runs from the paper's x0
end (adjoint and finite differences, to 4 decimals), and the box corner both runs reached from its second
perturbed start (dx1 = dx2 = 3 m with d1 = d2: the slow-down region shrinks to nothing and the speed command
jumps from 0 to the leader's speed).
"""

import argparse

import numpy as np

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.loss import loss
from ringsumo.optimizer.optimize import UnitBox, check_start
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS

FS_CORNER = (0.4, 0.4, 0.4, 3.0, 3.0, 7.0, 15.0, 2.0)
FS_ADJOINT_END = (1.3853, 0.4, 0.4, 4.1658, 5.5979, 6.2243, 15.0, 0.8824)
FS_FD_END = (1.4656, 0.4, 0.4, 3.7656, 4.006, 6.7724, 15.0, 0.9031)


def scan(problem, unit, p, h, points, rng):
    d = rng.normal(size=len(p))
    d /= np.linalg.norm(d)
    u0 = unit.to_unit(p)
    # a segment that starts at the point and stays inside the box
    d = np.where((u0 >= 1.0) & (d > 0) | (u0 <= 0.0) & (d < 0), -d, d)
    U = np.clip(u0[None] + h * np.linspace(0.0, 1.0, points)[:, None] * d[None], 0.0, 1.0)
    F = loss(problem, unit.from_unit(U)).loss
    dF = np.diff(F)
    nz = dF[dF != 0.0]
    flips = float(np.mean(np.sign(nz[1:]) != np.sign(nz[:-1]))) if nz.size > 2 else 0.0
    return (F.max() - F.min()) / abs(F.mean()), flips


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--points", type=int, default=101)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    sc = BUILTINS[a.scenario]
    cases = [(c, "x0", np.array(CONTROLLERS[c].x0, dtype=float)) for c in ("fs", "linear", "idm")]
    cases[1:1] = [
        ("fs", "adjoint end", np.array(FS_ADJOINT_END)),
        ("fs", "FD end", np.array(FS_FD_END)),
        ("fs", "box corner", np.array(FS_CORNER)),
    ]
    print(f"{'controller':10s} {'point':11s} {'h':>8s} {'spread':>10s} {'sign flips':>11s}")
    for c, where, p in cases:
        problem = horizon_problem(sc, c)
        unit = UnitBox(check_start(problem.spec, p)[1])
        rng = np.random.default_rng(a.seed)
        for h in (1e-6, 1e-4, 1e-2):
            spread, flips = scan(problem, unit, p, h, a.points, rng)
            print(f"{c:10s} {where:11s} {h:8.0e} {spread:10.2e} {flips:11.2f}", flush=True)


if __name__ == "__main__":
    main()
