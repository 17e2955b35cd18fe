"""The pipeline's stress stage (ringsumo.pipeline.STRESS_SETTINGS) with and without SUMO's emissions device,
measured side by side, setting by setting, in one run (compare the ratios; the machine is noisy).

    python benchmarks/bench_stress.py [--params-from RUN] [--seeds 3] [--workers 2] [--no-safety]

Each setting's replication as the stage runs it (full horizons; no control, every controller as tuned and
inside the safety layer): once with the emissions device on every vehicle (how every SUMO session ran before:
the .sumocfg's option), once without (the coupling's sessions now: ringsumo.sumo.runner), alternating which goes
first. ``--params-from``: a pipeline run's directory (its stress parameters, the twin-tuned ones); by default the
controllers' own defaults. The two must give the same runs: the script checks every mean speed.
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.pipeline import STRESS_CONTROLLERS, STRESS_SETTINGS, PipelineConfig, stress_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SAFETY_SUFFIX, replicate

DEVICE = ("--device.emissions.probability", "1")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--params-from", help="a pipeline run's directory: its stress stage's parameters")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-safety", action="store_true", help="leave out the controllers inside the safety layer")
    a = ap.parse_args()
    if a.params_from:
        params = json.loads((Path(a.params_from) / "results.json").read_text())["stress"]["params"]
    else:
        params = {c: list(CONTROLLERS[c].default_params) for c in STRESS_CONTROLLERS}
    controllers = dict(params)
    if not a.no_safety:
        controllers |= {f"{c}{SAFETY_SUFFIX}": p for c, p in params.items()}
    cfg = PipelineConfig()
    total = {"with device": 0.0, "without": 0.0}
    print("| setting | with the device [s] | without [s] | ratio |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, overrides) in enumerate(STRESS_SETTINGS):
            sc = stress_scenario(cfg, overrides).replace(name=f"stress{i}")
            d = netgen.write_scenario_files(sc, Path(tmp), f"stress{i}")["sumocfg"].parent
            walls, speeds = {}, {}
            for name, opts in sorted((("with device", DEVICE), ("without", ())), reverse=bool(i % 2)):
                t = time.perf_counter()
                rep = replicate(sc, controllers, d, range(a.seeds), workers=a.workers, sumo_options=opts)
                walls[name] = time.perf_counter() - t
                speeds[name] = sorted((r.seed, r.controller, r.mean_speed) for r in rep.runs)
            if speeds["with device"] != speeds["without"]:
                raise SystemExit(f"{label}: the runs differ with and without the device")
            for k in walls:
                total[k] += walls[k]
            w, wo = walls["with device"], walls["without"]
            print(f"| {label} | {w:.1f} | {wo:.1f} | {wo / w:.2f} |", flush=True)
    w, wo = total["with device"], total["without"]
    print(f"| **all six** | **{w:.1f}** | **{wo:.1f}** | **{wo / w:.2f}** |")
    print(
        f"\n{len(controllers)} controllers and no control, {a.seeds} seed(s) where SUMO is random, {a.workers} workers"
    )


if __name__ == "__main__":
    main()
