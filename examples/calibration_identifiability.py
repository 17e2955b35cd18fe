"""Identifiability of the humans' IDM from trajectories: the internal simulator writes a ring of drivers whose
five parameters differ by up to 10 % from vehicle to vehicle (the scenario's heterogeneous-driver table,
human_variation); per-vehicle calibration from the scenario's base values recovers them, without noise and
with Gaussian speed noise of 0.1 m/s on the observed speeds (positions as recorded).

    python examples/calibration_identifiability.py            # the table in docs/results/calibration.md

For each mode and noise level: the largest and the median relative error of each parameter over the 41
vehicles, the speed RMSE after the fit, and the wall time (the machine is shared: noisy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ringsumo.optimizer.calibration import FIT_NAMES, CalibrationProblem, Observed, calibrate
from ringsumo.ring import run
from ringsumo.scenario import BUILTINS

SPREAD = tuple((f, 0.1) for f in FIT_NAMES)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--horizon-steps", type=int, default=2000, help="observed steps of 0.25 s (default 2000)")
    ap.add_argument("--noise", type=float, default=0.1, help="speed noise [m/s] (default 0.1)")
    ap.add_argument("--segment-s", type=float, default=10.0, help="segments restarted from the data [s]")
    a = ap.parse_args(argv)
    sc = BUILTINS["paper"].replace(horizon_steps=a.horizon_steps, human_variation=SPREAD)
    r = run(sc)
    truth = sc.human_table()[:, :5]
    start = BUILTINS["paper"].human_table()
    rng = np.random.default_rng(0)
    noisy = r.v + rng.normal(0.0, a.noise, r.v.shape)
    K = round(a.segment_s / sc.dt)
    print(
        f"paper ring, {sc.n_vehicles} vehicles, every IDM parameter spread +-10 %, {a.horizon_steps} steps "
        f"({a.horizon_steps * sc.dt:g} s) after the warm-up, segments of {a.segment_s:g} s, per-vehicle fits "
        "from the base values (global search and L-BFGS-B polish)\n"
    )
    print("| mode | speed noise [m/s] | max rel. error v0 / T / s0 / a / b | median | speed RMSE [m/s] | wall [s] |")
    print("|---|---|---|---|---|---|")
    for mode in ("leader-replay", "platoon"):
        for sigma, V in ((0.0, r.v), (a.noise, noisy)):
            obs = Observed.from_positions(r.ring_x, V, sc.dt, sc.vehicle_length, sc.length)
            problem = CalibrationProblem(
                obs, r.system.flavour.CODE, r.system.form, start, mode=mode, per_vehicle=True, segment_steps=K
            )
            t0 = time.perf_counter()
            res = calibrate(problem, "global", budget=48)
            wall = time.perf_counter() - t0
            err = np.abs(res.humans[:, :5] / truth - 1.0)
            mx = " / ".join(f"{e:.1e}" for e in err.max(axis=0))
            md = " / ".join(f"{e:.1e}" for e in np.median(err, axis=0))
            print(f"| {mode} | {sigma:g} | {mx} | {md} | {res.overall_rmse_speed_mps:.3g} | {wall:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
