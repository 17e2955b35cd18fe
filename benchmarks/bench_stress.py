"""The pipeline's stress stage (ringsumo.pipeline.STRESS_SETTINGS) timed two ways side by side, setting by
setting, in one run (compare the ratios; the machine is noisy):

    python benchmarks/bench_stress.py [--params-from RUN] [--seeds 3] [--workers 2] [--no-safety]
    python benchmarks/bench_stress.py --against OTHER/venv/bin/python [--repeat 2] [--params-from RUN] ...

Each setting's replication as the stage runs it (full horizons; no control, every controller as tuned and
inside the safety layer). By default: once with SUMO's emissions device on every vehicle (how every SUMO
session ran before issue 29: the .sumocfg's option), once without (the coupling's sessions now:
ringsumo.sumo.runner). ``--against PYTHON``: once under this interpreter's ringsumo and once under PYTHON's
(another build, e.g. another checkout's venv), each setting in a fresh process of either, alternating which
goes first; only the replication is timed, not the interpreter's start. Wall and CPU time are given (this
process's and its pool's CPU seconds: on a shared machine they vary far less than the wall time).
``--repeat R``: each setting R times each way (alternating), the least kept. ``--params-from``: a pipeline
run's directory (its stress parameters, the twin-tuned ones); by default the controllers' own defaults. The
two must give the same runs: the script checks every mean speed.
"""

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.pipeline import STRESS_CONTROLLERS, STRESS_SETTINGS, PipelineConfig, stress_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SAFETY_SUFFIX, replicate

DEVICE = ("--device.emissions.probability", "1")


def cpu_s() -> float:
    """CPU seconds of this process and of its children that ended (the pool's workers, once shut down)."""
    me, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime


def one_setting(i: int, controllers: dict, seeds: int, workers: int, options, tmp: Path):
    """(wall [s], CPU [s], every run's (seed, controller, mean speed)) of setting i's replication."""
    label, overrides = STRESS_SETTINGS[i]
    sc = stress_scenario(PipelineConfig(), overrides).replace(name=f"stress{i}")
    d = netgen.write_scenario_files(sc, tmp, f"stress{i}")["sumocfg"].parent
    t, c = time.perf_counter(), cpu_s()
    rep = replicate(sc, controllers, d, range(seeds), workers=workers, sumo_options=options)
    wall, cpu = time.perf_counter() - t, cpu_s() - c
    return wall, cpu, sorted((r.seed, r.controller, r.mean_speed) for r in rep.runs)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--params-from", help="a pipeline run's directory: its stress stage's parameters")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-safety", action="store_true", help="leave out the controllers inside the safety layer")
    ap.add_argument("--against", metavar="PYTHON", help="time this build against PYTHON's (another ringsumo)")
    ap.add_argument("--repeat", type=int, default=1, help="time each setting R times each way, keep the least")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)  # one setting, its figures as JSON on stdout
    a = ap.parse_args()
    if a.params_from:
        params = json.loads((Path(a.params_from) / "results.json").read_text())["stress"]["params"]
    else:
        params = {c: list(CONTROLLERS[c].default_params) for c in STRESS_CONTROLLERS}
    controllers = dict(params)
    if not a.no_safety:
        controllers |= {f"{c}{SAFETY_SUFFIX}": p for c, p in params.items()}
    if a.child is not None:
        with tempfile.TemporaryDirectory() as tmp:
            wall, cpu, speeds = one_setting(a.child, controllers, a.seeds, a.workers, (), Path(tmp))
        print(json.dumps({"wall": wall, "cpu": cpu, "speeds": speeds}))
        return
    if a.against:
        names = (f"{a.against}", "this build")  # before, after: the ratio is this build's time over the other's
        argv = ["--seeds", str(a.seeds), "--workers", str(a.workers)]
        argv += (["--params-from", a.params_from] if a.params_from else []) + (["--no-safety"] if a.no_safety else [])

        def run(name, i, tmp):
            py = sys.executable if name == "this build" else a.against
            cmd = [py, str(Path(__file__).resolve()), *argv, "--child", str(i)]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            return r["wall"], r["cpu"], [tuple(x) for x in r["speeds"]]
    else:
        names = ("with device", "without")

        def run(name, i, tmp):
            opts = DEVICE if name == "with device" else ()
            return one_setting(i, controllers, a.seeds, a.workers, opts, tmp)

    total = {k: [0.0, 0.0] for k in names}  # wall, CPU
    print(
        f"| setting | {names[0]}: wall [s] | {names[1]}: wall [s] | ratio | {names[0]}: CPU [s] | "
        f"{names[1]}: CPU [s] | ratio |\n|---|---|---|---|---|---|---|"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, _) in enumerate(STRESS_SETTINGS):
            best, speeds = {k: [float("inf")] * 2 for k in names}, {}
            for r in range(a.repeat):
                for name in names if (i + r) % 2 == 0 else names[::-1]:
                    wall, cpu, speeds[name] = run(name, i, Path(tmp))
                    best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
            if speeds[names[0]] != speeds[names[1]]:
                raise SystemExit(f"{label}: the runs differ between {names[0]} and {names[1]}")
            for k in names:
                total[k] = [total[k][0] + best[k][0], total[k][1] + best[k][1]]
            print(row(label, best[names[0]], best[names[1]]), flush=True)
    print(row("**all six**", total[names[0]], total[names[1]]))
    against = f"; against: {a.against}" if a.against else ""
    print(
        f"\n{len(controllers)} controllers and no control, {a.seeds} seed(s) where SUMO is random, "
        f"{a.workers} workers{against}; the least of {a.repeat} time(s) each way"
    )


def row(label: str, before, after) -> str:
    (w0, c0), (w1, c1) = before, after
    return f"| {label} | {w0:.1f} | {w1:.1f} | {w1 / w0:.2f} | {c0:.1f} | {c1:.1f} | {c1 / c0:.2f} |"


if __name__ == "__main__":
    main()
