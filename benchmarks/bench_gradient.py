"""Cost of one adjoint gradient against one forward rollout (states recorded, as `simulate` runs it) and
against the loss alone (one forward pass, nothing stored), side by side; stored-state memory; a long
horizon in checkpointed segments. Kernels are compiled (or loaded) before anything is timed.

    python benchmarks/bench_gradient.py [--repeat 5]
"""

import argparse
import time
import timeit

import numpy as np

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.loss import loss
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS


def best(f, repeat):
    """Best wall time of ``repeat`` calls: the least disturbed by the rest of the machine."""
    f()
    return min(timeit.repeat(f, number=1, repeat=repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=9)
    a = ap.parse_args()
    print(
        f"{'scenario':10s} {'controller':10s} {'rollout [ms]':>12s} {'loss [ms]':>10s} {'gradient [ms]':>14s} "
        f"{'/rollout':>9s} {'/loss':>6s} {'stored MB':>10s}"
    )
    for name in ("paper", "sumo-twin"):
        sc = BUILTINS[name]
        for c in ("fs", "linear", "idm"):
            problem = horizon_problem(sc, c)
            p = np.array(CONTROLLERS[c].x0)
            tf = best(lambda problem=problem, p=p: problem.rollout(p), a.repeat)
            tl = best(lambda problem=problem, p=p: loss(problem, p), a.repeat)
            tg = best(lambda problem=problem, p=p: loss_and_grad(problem, p), a.repeat)
            mb = loss_and_grad(problem, p).stored_mb
            print(
                f"{name:10s} {c:10s} {1e3 * tf:12.2f} {1e3 * tl:10.2f} {1e3 * tg:14.2f} {tg / tf:9.2f} "
                f"{tg / tl:6.2f} {mb:10.2f}"
            )
    sc = BUILTINS["paper"].replace(horizon_steps=100_000)
    problem = horizon_problem(sc, "fs")
    p = np.array(CONTROLLERS["fs"].x0)
    t = time.perf_counter()
    r = loss_and_grad(problem, p, memory_budget_mb=0.5)
    print(
        f"100,000-step horizon with a 0.5 MB budget: segments of {r.segment_steps} steps, "
        f"{r.stored_mb:.1f} MB stored, {time.perf_counter() - t:.1f} s"
    )


if __name__ == "__main__":
    main()
