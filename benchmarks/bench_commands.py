"""Whole commands as a user runs them, measured side by side in one run (the machine is noisy: compare the
ratios), with the compilation counted.

    python benchmarks/bench_commands.py [--repeat 3] [--pipeline]

1. compilation: `ringsumo warm` into an empty numba cache (NUMBA_CACHE_DIR set to a fresh folder: the cold
   compile a user pays once after installing), then again from that cache (a cached start);
2. `ringsumo optimize --scenario paper --controller fs --method local` (the issue's figure) and with the
   default global method: the whole process, and the optimisation itself
   (results.json wall_s);
3. `ringsumo validate --scenario sumo-twin --controller fs`: the whole process, against SUMO alone stepping the
   same 30,000 steps through libsumo in this process (nothing read, nothing controlled);
4. with --pipeline: `ringsumo pipeline` (about half a minute).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def command(args, env=None):
    """Wall time [s] of one `python -m ringsumo ...` process."""
    e = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT), **(env or {}))
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "ringsumo", *args], capture_output=True, text=True, env=e, cwd=ROOT)
    wall = time.perf_counter() - t
    if p.returncode:
        raise SystemExit(f"ringsumo {' '.join(args)} failed: {p.stderr.strip().splitlines()[-1]}")
    return wall


def sumo_alone(steps):
    import libsumo

    from ringsumo.scenario import BUILTINS
    from ringsumo.sumo import netgen

    sc = BUILTINS["sumo-twin"]
    with tempfile.TemporaryDirectory() as d:
        f = netgen.write_scenario_files(sc, d)
        opts = [o for k, v in netgen.sumo_options(sc) for o in (f"--{k}", v)]
        libsumo.start(["sumo", "-c", str(f["sumocfg"]), "--no-warnings", "true", *opts])
        t = time.perf_counter()
        for _ in range(steps + 1):
            libsumo.simulationStep()
        wall = time.perf_counter() - t
        libsumo.close()
    return wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pipeline", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        cold = command(["warm"], {"NUMBA_CACHE_DIR": cache})
        cached = min(command(["warm"], {"NUMBA_CACHE_DIR": cache}) for _ in range(a.repeat))
    version = min(command(["scenarios"]) for _ in range(a.repeat))
    opt, opt_inner, val, val_sumo, val_int, alone = [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(a.repeat):
            out = Path(d) / f"o{k}"
            opt.append(
                command(
                    ["optimize", "--scenario", "paper", "--controller", "fs", "--method", "local", "--out", str(out)]
                )
            )
            opt_inner.append(json.loads((out / "results.json").read_text())["wall_s"])
            out = Path(d) / f"v{k}"
            val.append(command(["validate", "--scenario", "sumo-twin", "--controller", "fs", "--out", str(out)]))
            r = json.loads((out / "results.json").read_text())
            val_sumo.append(r["sumo_wall_s"])
            val_int.append(r["internal_wall_s"])
            alone.append(sumo_alone(30_000))
        out = Path(d) / "g"
        glob_wall = command(["optimize", "--scenario", "paper", "--controller", "fs", "--out", str(out)])
        glob = json.loads((out / "results.json").read_text())
        pipe = command(["pipeline", "--out", str(Path(d) / "p")]) if a.pipeline else None
    print(f"best of {a.repeat}; seconds")
    print(f"  cold compile (ringsumo warm, empty cache)             {cold:7.2f}")
    print(f"  cached start (ringsumo warm, every kernel loaded)     {cached:7.2f}")
    print(f"  a process that runs no kernel (ringsumo scenarios)    {version:7.2f}")
    print(f"  optimize paper fs: whole process                      {min(opt):7.2f}   (target <= 4 s)")
    print(f"  optimize paper fs: the optimisation (wall_s)          {min(opt_inner):7.2f}   (target <= 0.5 s)")
    print(
        f"  optimize paper fs, global (default): whole process    {glob_wall:7.2f}   (target <= 20 s; objective "
        f"{glob['objective']:.6e}, target <= -1.415e6)"
    )
    print(f"  validate sumo-twin fs: whole process                  {min(val):7.2f}")
    print(f"    of which the SUMO run (stepping, reading, control)  {min(val_sumo):7.2f}")
    print(
        f"    of which the internal run (warm-up and horizon)     {min(val_int):7.2f}   "
        f"({100 * min(val_int) / min(val):.0f} % of the process; target <= 10 %)"
    )
    print(f"  SUMO alone, 30,000 steps                              {min(alone):7.2f}")
    print(f"  validate / SUMO alone                                 {min(val) / min(alone):7.2f}x  (target <= 3x)")
    if pipe is not None:
        print(f"  pipeline                                              {pipe:7.2f}   (target <= 45 s)")


if __name__ == "__main__":
    main()
