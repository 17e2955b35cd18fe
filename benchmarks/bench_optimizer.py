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
    a = ap.parse_args()
    sc = BUILTINS[a.scenario]
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, a.controller, w.av_idx)
    rows = []
    for label, jac in (("adjoint (jac=True)", True), ("finite differences (jac=None)", False)):
        r = optimize(system, w.x, w.v, sc.horizon_steps, jac=jac)
        rows.append((label, r))
        print(f"{label:32s} wall {r.wall_s:8.1f} s  evaluations {r.n_evals:5d}  objective {r.objective:.8e}  "
              f"mean speed {r.mean_speed:.4f} m/s  ({r.message})\n    params {np.round(r.params, 4).tolist()}", flush=True)
    (_, ad), (_, fd) = rows
    print(f"speed-up {fd.wall_s / ad.wall_s:.1f}x; objective adjoint - finite differences = {ad.objective - fd.objective:+.6e} "
          f"({'adjoint at least as good' if ad.objective <= fd.objective else 'finite differences better'})")


if __name__ == "__main__":
    main()
