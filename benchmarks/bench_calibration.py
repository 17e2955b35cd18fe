"""Cost of the calibration's gradient (optimizer/calibration.py) against its loss alone, side by side, and of a
whole leader-replay fit: 41 vehicles (40 followers fitted and one more), five parameters, 1,000 s of data.

    python benchmarks/bench_calibration.py [--repeat 5]

The loss is one forward pass of every fitted vehicle (nothing stored but a segment); the gradient stores the
segment's states and partials and runs the adjoint back through it. Per vehicle (200 parameters) the gradient
is the same kernel call as shared (5): the adjoint gives every vehicle's partials at once.
"""

import argparse
import time
import timeit

from ringsumo.optimizer.calibration import CalibrationProblem, Observed, calibrate
from ringsumo.ring import run
from ringsumo.scenario import BUILTINS


def best(f, repeat):
    f()
    return min(timeit.repeat(f, number=1, repeat=repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    spread = tuple((f, 0.1) for f in ("v0", "T", "s0", "a", "b"))
    sc = BUILTINS["paper"].replace(horizon_steps=4000, human_variation=spread)  # 1,000 s at 0.25 s
    r = run(sc)
    obs = Observed.from_positions(r.ring_x, r.v, sc.dt, sc.vehicle_length, sc.length)
    start = BUILTINS["paper"].human_table()
    print(f"{'mode':14s} {'segment':>8s} {'params':>6s} {'loss [ms]':>10s} {'gradient [ms]':>14s} {'/loss':>6s}")
    for K in (None, 40):  # one segment of 1,000 s; segments of 10 s
        for mode in ("leader-replay", "platoon"):
            for pv in (False, True):
                q = CalibrationProblem(
                    obs, r.system.flavour.CODE, r.system.form, start, mode, per_vehicle=pv, segment_steps=K
                )
                p = q.spec.x0
                tl = best(lambda q=q, p=p: q.fit_loss(p), a.repeat)
                tg = best(lambda q=q, p=p: q.fit_loss_and_grad(p), a.repeat)
                seg = f"{q.K * sc.dt:g} s"
                print(f"{mode:14s} {seg:>8s} {len(p):6d} {1e3 * tl:10.2f} {1e3 * tg:14.2f} {tg / tl:6.2f}")
    for method, opts in (("local", {}), ("global", {"budget": 48})):
        q = CalibrationProblem(obs, r.system.flavour.CODE, r.system.form, start, per_vehicle=True, segment_steps=40)
        t0 = time.perf_counter()
        res = calibrate(q, method, **opts)
        print(
            f"leader-replay per vehicle, {method}: {res.fits} fits, {res.n_evals} evaluations, "
            f"{time.perf_counter() - t0:.2f} s, speed RMSE {res.overall_rmse_speed_mps:.2e} m/s"
        )


if __name__ == "__main__":
    main()
