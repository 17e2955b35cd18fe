"""SUMO replications (ringsumo.sumo.replicate), measured side by side in one run (compare the ratios; the machine
is noisy).

    python benchmarks/bench_replicate.py [--setting krauss] [--controllers 4] [--repeat 3]

1. SUMO's warm-up of sumo-twin (25,000 steps): stepped in one simulationStep call, against stepped one step at a
   time with every vehicle read (what a straight-through run does);
2. one seed of a setting with no control and ``--controllers`` controllers (fs, linear, idm, pi at their defaults):
   the warm-up run once and its saved state loaded by a fresh session per controller (what `replicate`
   does), against every run straight through from the inserted state.
Best of --repeat.
"""

import argparse
import tempfile
import time

from ringsumo.ring import RingSystem, resolve_params
from ringsumo.scenario import load_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SeedTask, run_seed
from ringsumo.sumo.runner import Recorder, SumoRing

SETTINGS = {"twin": {}, "krauss": {"human_model": "krauss", "sigma": 0.5}, "eidm": {"human_model": "eidm"}}


def best(f, repeat):
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return min(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--setting", choices=SETTINGS, default="krauss")
    ap.add_argument("--controllers", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    sc = load_scenario("sumo-twin", {"sumo": SETTINGS[a.setting]} if SETTINGS[a.setting] else None)
    w, h = sc.warmup_steps, sc.horizon_steps
    with tempfile.TemporaryDirectory() as d:
        files = netgen.write_scenario_files(sc, d, "net")["sumocfg"].parent

        def warm(one_call):
            with SumoRing(sc, files) as ring:
                rec = Recorder(ring, w + h)
                ring.insert(rec)
                if one_call:
                    ring.skip(w)
                else:
                    ring.drive(rec, 0, w)

        t_skip = best(lambda: warm(True), a.repeat)
        t_read = best(lambda: warm(False), a.repeat)
        print(
            f"warm-up of {w} steps: one call {t_skip:.2f} s ({1e6 * t_skip / w:.0f} us/step), stepped and read "
            f"{t_read:.2f} s ({1e6 * t_read / w:.0f} us/step): x{t_read / t_skip:.2f}"
        )
        names = ["fs", "linear", "idm", "pi"][: a.controllers]
        ctrl = tuple((c, tuple(resolve_params(sc, c))) for c in names)

        def straight():  # no control and every controller, each a whole run from the inserted state
            for c in ["none", *names]:
                with SumoRing(sc, files) as ring:
                    ring.run(RingSystem.from_scenario(sc, c), resolve_params(sc, c), None, w, h)

        t_shared = best(lambda: run_seed(SeedTask(sc, 0, ctrl, str(files))), a.repeat)
        t_straight = best(straight, a.repeat)
        print(
            f"one seed, no control and {len(names)} controller(s) ({a.setting}): warm-up run once and loaded "
            f"{t_shared:.2f} s, every run straight through {t_straight:.2f} s: x{t_straight / t_shared:.2f}"
        )


if __name__ == "__main__":
    main()
