"""A coupled SUMO step with and without reading SUMO's own fuel and CO2 of every vehicle (two getters a vehicle
and step: what only validate's energy block reports; ringsumo.sumo.runner.SumoRing's ``energy``).

    python benchmarks/bench_fuel_read.py [--repeat 6]

sumo-twin, FollowerStopper at its defaults, the full 5,000-step horizon after SUMO's warm-up, in one process:
the horizon's microseconds a step each way, alternated (the first pair also loads the kernels: drop it).
"""

import argparse
import tempfile
import time
from pathlib import Path

from ringsumo.ring import RingSystem, place_avs, resolve_params
from ringsumo.scenario import BUILTINS
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import Recorder, SumoRing


def horizon_us(sc, d, p, energy: bool) -> float:
    with SumoRing(sc, d, energy=energy) as ring:
        rec = Recorder(ring, sc.warmup_steps + sc.horizon_steps)
        ring.insert(rec)
        ring.skip(sc.warmup_steps)
        rec.record(sc.warmup_steps)
        av = place_avs(sc, rec.V[sc.warmup_steps])
        system = RingSystem.from_scenario(sc, "fs", av)
        t = time.perf_counter()
        ring.drive(rec, sc.warmup_steps, sc.horizon_steps, system, p, av)
        return 1e6 * (time.perf_counter() - t) / sc.horizon_steps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=6)
    a = ap.parse_args()
    sc = BUILTINS["sumo-twin"]
    p = resolve_params(sc, "fs", None)
    with tempfile.TemporaryDirectory() as tmp:
        d = netgen.write_scenario_files(sc, Path(tmp))["sumocfg"].parent
        for _ in range(a.repeat):
            for energy in (True, False):
                print(
                    f"{'reading the fuel' if energy else 'without':16s} {horizon_us(sc, d, p, energy):6.1f} us a step"
                )


if __name__ == "__main__":
    main()
