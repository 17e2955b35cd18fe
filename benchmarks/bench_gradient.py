"""Cost of one adjoint gradient against one forward rollout, side by side; stored-state memory.

    python benchmarks/bench_gradient.py [--repeat 5]
"""

import argparse
import time
import timeit

import numpy as np

from optimizer.adjoint import loss_and_grad
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.scenario import BUILTINS
from ringsumo.simulate import RingSystem, rollout, warmup


def best(f, repeat):
    """Best wall time of ``repeat`` calls: the least disturbed by the rest of the machine."""
    return min(timeit.repeat(f, number=1, repeat=repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    print(f"{'scenario':10s} {'controller':10s} {'forward [s]':>12s} {'gradient [s]':>13s} {'ratio':>6s} {'stored MB':>10s}")
    for name in ("paper", "sumo-twin"):
        sc = BUILTINS[name]
        w = warmup(sc)
        for c in ("fs", "linear", "idm"):
            system = RingSystem.from_scenario(sc, c, w.av_idx)
            p = np.array(CONTROLLERS[c].x0)
            tf = best(lambda: rollout(system, w.x, w.v, sc.horizon_steps, p), a.repeat)
            tg = best(lambda: loss_and_grad(system, w.x, w.v, p, sc.horizon_steps), a.repeat)
            mb = loss_and_grad(system, w.x, w.v, p, sc.horizon_steps).stored_mb
            print(f"{name:10s} {c:10s} {tf:12.3f} {tg:13.3f} {tg / tf:6.2f} {mb:10.1f}")
    sc = BUILTINS["paper"].replace(horizon_steps=100_000)
    w = warmup(sc)
    system = RingSystem.from_scenario(sc, "fs", w.av_idx)
    p = np.array(CONTROLLERS["fs"].x0)
    t = time.perf_counter()
    r = loss_and_grad(system, w.x, w.v, p, sc.horizon_steps, memory_budget_mb=64)
    print(f"100,000-step horizon with a 64 MB budget: segments of {r.segment_steps} steps, "
          f"{r.stored_mb:.1f} MB stored, {time.perf_counter() - t:.1f} s")


if __name__ == "__main__":
    main()
