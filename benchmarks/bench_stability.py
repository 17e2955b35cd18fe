"""`ringsumo stability`'s analysis (ringsumo.linear_stability.analyse), measured after the numba cache is warm
(`ringsumo warm`; the analysis compiles nothing of its own). The machine is noisy: quote two runs.

    python benchmarks/bench_stability.py [--repeat 5] [--skip-dense-1000]

1. the paper ring (41 vehicles) without control (circulant: 2x2 blocks per Fourier mode) and with
   FollowerStopper (dense: one AV breaks the symmetry), and the road (41 vehicles, dense, with |G| at 400
   frequencies): the first call in a fresh process (loading the cached partials kernel, and for the AV the
   tail-of-jam warm-up that places it), then the median of --repeat calls in that process;
2. a 1,000-vehicle ring (same density, v_eq 15 m/s) without control (circulant), with one FollowerStopper
   (the loop-transfer solver), and unless --skip-dense-1000 the same through the dense (2n - 1)-square
   eigenvalues (O(n^3); minutes on a loaded machine) for comparison.
"""

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "paper41-none": ("paper", "none", {}),
    "paper41-fs": ("paper", "fs", {}),
    "road41-fs": ("road", "fs", {}),
    "ring1000-none": ("paper", "none", {"n_vehicles": 1000, "stale_initial_headway": False}),
    "ring1000-fs": ("paper", "fs", {"n_vehicles": 1000, "stale_initial_headway": False, "av_placement": "even"}),
    "ring1000-fs-dense": ("paper", "fs", {"n_vehicles": 1000, "stale_initial_headway": False, "av_placement": "even"}),
}


def one(case: str, repeat: int) -> tuple[float, float, str]:
    """(first call [s], median of the repeats [s], method) of a case, in this process."""
    import ringsumo
    from ringsumo import linear_stability
    from ringsumo.linear_stability import analyse

    if case.endswith("-dense"):
        linear_stability.LOOP_MIN_N = 10**9  # the dense path, for comparison

    name, controller, overrides = CASES[case]
    sc = ringsumo.load_scenario(name, **overrides)
    t = time.perf_counter()
    r = analyse(sc, controller)
    first = time.perf_counter() - t
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        analyse(sc, controller)
        times.append(time.perf_counter() - t)
    return first, statistics.median(times) if times else float("nan"), r.method


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-dense-1000", action="store_true")
    ap.add_argument("--case", help=argparse.SUPPRESS)  # the child process: one case
    args = ap.parse_args()
    if args.case:
        first, median, method = one(args.case, args.repeat)
        print(f"{first!r} {median!r} {method}")
        return
    print(f"{'case':16s} {'method':10s} {'first call [s]':>15s} {'repeat (median) [s]':>20s}")
    for case in CASES:
        if case.endswith("-dense") and args.skip_dense_1000:
            continue
        repeat = 1 if case.endswith("-dense") else args.repeat
        env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
        p = subprocess.run(
            [sys.executable, __file__, "--case", case, "--repeat", str(repeat)],
            capture_output=True, text=True, env=env, cwd=ROOT, check=True,
        )  # fmt: skip
        first, median, method = p.stdout.split()
        print(f"{case:16s} {method:10s} {float(first):15.3f} {float(median):20.3f}")


if __name__ == "__main__":
    main()
