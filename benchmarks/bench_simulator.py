"""Simulator speed, measured side by side in one run (compare the ratios; the machine is noisy).

    python benchmarks/bench_simulator.py [--steps 5000] [--batch 256] [--repeat 3]

1. internal: a `paper` horizon rollout (FS default on one AV) with every state recorded;
2. libsumo: the same ring stepped in SUMO, the state of every vehicle read each step (getters and
   subscriptions);
3. internal batched: B parameter sets advanced in one set of arrays.
Figures are vehicle-steps per second (vehicles x steps / wall time), best of --repeat.
"""

import argparse
import tempfile
import timeit

import numpy as np

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.scenario import BUILTINS
from ringsumo.simulate import RingSystem, initial_state, rollout, warmup
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing


def best(f, repeat):
    """Best wall time of ``repeat`` calls: the least disturbed by the rest of the machine."""
    return min(timeit.repeat(f, number=1, repeat=repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    sc = BUILTINS["paper"]
    n = sc.n_vehicles
    w = warmup(sc)
    p = np.array(CONTROLLERS["fs"].default_params)
    system = RingSystem.from_scenario(sc, "fs", w.av_idx)
    t_int = best(lambda: rollout(system, w.x, w.v, a.steps, p), a.repeat)

    twin = BUILTINS["sumo-twin"].replace(warmup_steps=a.steps, horizon_steps=0 + 1)
    human = RingSystem.from_scenario(twin)
    t_int_sumo = best(lambda: rollout(human, *initial_state(twin), a.steps), a.repeat)
    with tempfile.TemporaryDirectory() as d:
        files = netgen.write_scenario_files(twin, d)
        t_sumo = {}
        for reader in ("getters", "subscriptions"):
            def go():
                with SumoRing(twin, files["sumocfg"].parent, reader) as ring:
                    ring.run(human, None, [], a.steps, 0)
            t_sumo[reader] = best(go, a.repeat)

    P = np.tile(p, (a.batch, 1)) * np.linspace(0.9, 1.1, a.batch)[:, None]
    t_batch = best(lambda: rollout(system, w.x, w.v, a.steps, P), max(1, a.repeat - 1))

    vs = n * a.steps
    print(f"vehicle-steps per second ({n} vehicles, {a.steps} steps, best of {a.repeat}):")
    print(f"  internal, paper + FS, states recorded      {vs / t_int:12.0f}   ({1e6 * t_int / a.steps:6.1f} us/step)")
    print(f"  internal, sumo flavour, humans only        {vs / t_int_sumo:12.0f}   ({1e6 * t_int_sumo / a.steps:6.1f} us/step)")
    for r, t in t_sumo.items():
        print(f"  libsumo, state read by {r:13s}      {vs / t:12.0f}   ({1e6 * t / a.steps:6.1f} us/step)")
    t_s = min(t_sumo.values())
    print(f"  internal batched, B={a.batch:<4d} parameter sets   {a.batch * vs / t_batch:12.0f}   "
          f"({1e6 * t_batch / a.steps / a.batch:6.2f} us/step per scenario)")
    print("ratios (higher: internal faster):")
    print(f"  internal single / libsumo (faster reader)       {t_s / t_int:6.1f}x   (target >= 3x)")
    print(f"  internal sumo flavour / libsumo (same dynamics) {t_s / t_int_sumo:6.1f}x")
    print(f"  internal batched per scenario / libsumo         {t_s * a.batch / t_batch:6.1f}x   (target >= 50x)")
    print(f"  subscriptions vs getters: {t_sumo['getters'] / t_sumo['subscriptions']:.2f}x")


if __name__ == "__main__":
    main()
