"""The cost of a step with EIDM humans (ringsumo.models.eidm) beside the IDM twin's, in the internal simulator and
in SUMO, side by side in one process.

    python benchmarks/bench_eidm.py [--steps 5000] [--repeat 3]

On the sumo-twin ring (41 cars, the `sumo` flavour), humans only from their insertion: the internal simulator's
rollout (ringsumo.ring.warmup_rollout, the kernels cached: its first call here compiles, untimed) and libsumo's
simulationStep over the same steps (the scenario's SUMO files: EIDM with its random terms off, EIDM with SUMO's
default sigmas (the internal one drawing its own), or the twin's IDM). Each figure is the best of ``--repeat``,
all of them alternated round by round (the machine is noisy).
"""

import argparse
import tempfile
import time
from pathlib import Path

from ringsumo.ring import warmup_rollout
from ringsumo.scenario import BUILTINS, scenario_from_dict
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing

EIDM = {"human_model": "eidm", "eidm_sigma_leader": 0.0, "eidm_sigma_gap": 0.0, "eidm_sigma_error": 0.0}


def sumo_us(sc, d) -> float:
    with SumoRing(sc, d) as ring:
        ls = ring.ls
        ls.simulationStep()  # the insertion
        t = time.perf_counter()
        for _ in range(sc.warmup_steps):
            ls.simulationStep()
        return 1e6 * (time.perf_counter() - t) / sc.warmup_steps


def internal_us(sc) -> float:
    t = time.perf_counter()
    warmup_rollout(sc)
    return 1e6 * (time.perf_counter() - t) / sc.warmup_steps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    twin = BUILTINS["sumo-twin"]
    models = {
        name: scenario_from_dict({"sumo": s, "warmup_steps": a.steps}, twin)
        for name, s in (("EIDM", EIDM), ("EIDM, SUMO's sigmas", {"human_model": "eidm"}), ("IDM", {}))
    }
    best: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        files = {  # (folders by number: SUMO reads no configuration from a path with a comma)
            name: netgen.write_scenario_files(sc, Path(tmp) / str(k))["sumocfg"].parent
            for k, (name, sc) in enumerate(models.items())
        }
        for sc in models.values():
            warmup_rollout(sc.replace(warmup_steps=10))  # (the kernels: compiled or loaded, untimed)
        for _ in range(a.repeat):
            for name, sc in models.items():
                for where, us in (("internal", internal_us(sc)), ("SUMO", sumo_us(sc, files[name]))):
                    best[name, where] = min(best.get((name, where), float("inf")), us)
    print(f"sumo-twin ring, 41 humans from their insertion, {a.steps} steps, best of {a.repeat} (us a step)")
    print("| humans | internal rollout | SUMO simulationStep | SUMO / internal |")
    print("|---|---|---|---|")
    for name in models:
        i, s = best[name, "internal"], best[name, "SUMO"]
        print(f"| {name} | {i:.2f} | {s:.1f} | {s / i:.1f}x |")
    print(f"EIDM / IDM, internal: {best['EIDM', 'internal'] / best['IDM', 'internal']:.1f}x")


if __name__ == "__main__":
    main()
