"""Adjoint L-BFGS-B against scipy's finite-difference L-BFGS-B (jac=None), same start, same problem, one run.

    python benchmarks/bench_optimizer.py [--controller fs] [--scenario paper]

(The finite-difference run takes minutes: that is the point.)
"""

import argparse

import numpy as np

from optimizer.optimize import optimize
from ringsumo.scenario import BUILTINS
from ringsumo.simulate import RingSystem, warmup


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--controller", default="fs")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--restarts", type=int, default=5)
    a = ap.parse_args()
    sc = BUILTINS[a.scenario]
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, a.controller, w.av_idx)
    rows = []
    runs = (("adjoint (jac=True)", True, 0), ("finite differences (jac=None)", False, 0),
            (f"adjoint + {a.restarts} batched-probe restarts", True, a.restarts))
    for label, jac, restarts in runs:
        r = optimize(system, w.x, w.v, sc.horizon_steps, jac=jac, restarts=restarts)
        rows.append((label, r))
        print(f"{label:32s} wall {r.wall_s:8.1f} s  evaluations {r.n_evals:5d}  objective {r.objective:.8e}  "
              f"mean speed {r.mean_speed:.4f} m/s  ({r.message})\n    params {np.round(r.params, 4).tolist()}", flush=True)
    (_, ad), (_, fd), (_, ar) = rows
    for name, r in (("adjoint", ad), ("adjoint + restarts", ar)):
        print(f"{name}: speed-up {fd.wall_s / r.wall_s:.1f}x over finite differences; objective difference "
              f"{r.objective - fd.objective:+.6e} ({'at least as good' if r.objective <= fd.objective else 'worse'})")


if __name__ == "__main__":
    main()
