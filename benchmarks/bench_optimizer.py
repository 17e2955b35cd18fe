"""Adjoint L-BFGS-B against scipy's finite-difference L-BFGS-B (jac=None), same start, same problem, one run.

    python benchmarks/bench_optimizer.py [--controller fs] [--scenario paper] [--starts 1] [--restarts 0]
                                         [--n-av 1] [--per-av]

Start 0 is the paper's x0; further starts are x0 moved by a seeded normal step (0.1 of each range) in the
unit box, to show how much the final objective depends on where a local method happens to land.

First the cost of one gradient, side by side: the adjoint (one forward and one backward pass) against
scipy's two-point differences (P + 1 forward rollouts). When both optimisers take the same path, their
wall-time ratio is this per-gradient ratio; a larger speed-up needs the adjoint run to take fewer steps.
Where the runs part ways, the time the adjoint run took to first reach the finite-difference run's final
objective is printed too (an iteration's objective, timed from the run's start).
The adjoint's cost does not grow with P, the differences' does: with ``--n-av K --per-av`` every AV has its
own parameters, P is K times the controller's, and the per-gradient ratio grows about K-fold.

(The finite-difference runs take a minute or more each: that is the point.)
"""

import argparse
import timeit

import numpy as np

from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.optimize import UnitBox, check_start, make_loss, optimize
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS

# Objectives within this relative difference count as the same optimum: the two runs stop at points a
# finite-difference step apart.
TIE = 1e-8


def best_of(f, repeat=5):
    return min(timeit.repeat(f, number=1, repeat=repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--controller", default="fs")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--restarts", type=int, default=0, help="> 0 adds an adjoint run with that many restarts")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n-av", type=int, default=1, help="AVs, evenly placed when more than one")
    ap.add_argument("--per-av", action="store_true", help="each AV its own parameters (av_policy per-av)")
    a = ap.parse_args()
    sc = BUILTINS[a.scenario]
    if a.n_av > 1:
        sc = sc.replace(n_av=a.n_av, av_placement="even")
    if a.per_av:
        sc = sc.replace(av_policy="per-av")
    problem = horizon_problem(sc, a.controller)
    x0, box = check_start(problem.spec)
    P = len(x0)

    loss = make_loss(problem)
    t_roll = best_of(lambda: loss(x0))
    t_grad = best_of(lambda: loss_and_grad(problem, x0))
    print(
        f"one forward rollout {t_roll * 1e3:.1f} ms; one adjoint gradient {t_grad * 1e3:.1f} ms "
        f"({t_grad / t_roll:.2f} rollouts); one finite-difference gradient = {P + 1} rollouts "
        f"= {(P + 1) * t_roll * 1e3:.0f} ms"
    )
    print(
        f"per-gradient speed-up of the adjoint: {(P + 1) * t_roll / t_grad:.1f}x "
        f"(the wall-time ratio when both take the same path)\n",
        flush=True,
    )

    unit = UnitBox(box)
    rng = np.random.default_rng(a.seed)
    starts = [x0] + [
        unit.from_unit(np.clip(unit.to_unit(x0) + rng.normal(0.0, 0.1, P), 0.0, 1.0)) for _ in range(a.starts - 1)
    ]
    runs = [("adjoint (jac=True)", True, 0), ("finite differences (jac=None)", False, 0)]
    if a.restarts:
        runs.append((f"adjoint + {a.restarts} batched-probe restarts", True, a.restarts))
    summary = []
    for s, start in enumerate(starts):
        print(f"start {s}: {np.round(start, 4).tolist()}")
        rows = {}
        for label, jac, restarts in runs:
            r = optimize(problem, x0=start, jac=jac, restarts=restarts)
            rows[label] = r
            print(
                f"  {label:40s} wall {r.wall_s:7.1f} s  evaluations {r.n_evals:5d}  iterations {r.n_iter:3d}  "
                f"objective {r.objective:.6e}  mean speed {r.mean_speed:.4f} m/s  ({r.message})\n"
                f"      params {np.round(r.params, 4).tolist()}",
                flush=True,
            )
        fd = rows[runs[1][0]]
        for label, _, _ in runs[:1] + runs[2:]:
            r = rows[label]
            diff = r.objective - fd.objective
            tie = abs(diff) <= TIE * abs(fd.objective)
            good = diff <= 0.0 or tie
            summary.append((s, label, fd.wall_s / r.wall_s, diff, good))
            verdict = "the same to rounding" if tie else ("better" if diff < 0 else "worse")
            print(
                f"  {label}: {fd.wall_s / r.wall_s:.1f}x faster than finite differences; objective "
                f"{diff:+.4e} ({verdict})"
            )
            t_hit = r.time_to(fd.objective + TIE * abs(fd.objective))
            print(
                "    time to reach the finite-difference run's final objective: "
                + (f"{t_hit:.1f} s, {fd.wall_s / t_hit:.1f}x faster" if t_hit else "never reached")
            )
        print(flush=True)
    if len(starts) > 1:
        for label, _, _ in runs[:1] + runs[2:]:
            rs = [x for x in summary if x[1] == label]
            print(
                f"{label}: speed-up median {np.median([x[2] for x in rs]):.1f}x "
                f"(range {min(x[2] for x in rs):.1f}-{max(x[2] for x in rs):.1f}); at least as good "
                f"on {sum(x[4] for x in rs)} of {len(rs)} starts"
            )


if __name__ == "__main__":
    main()
