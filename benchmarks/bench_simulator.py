"""Simulator speed, measured side by side in one run (compare the ratios; the machine is noisy).

    python benchmarks/bench_simulator.py [--steps 5000] [--batch 256] [--repeat 5]

1. compiled core: a `paper` horizon rollout (FS default on one AV) with every state recorded;
2. the same rollout in plain vectorised NumPy (benchmarks/numpy_baseline.py), checked to agree first;
3. libsumo: the same ring stepped in SUMO, alone and with the state of every vehicle read each step;
4. the compiled core on the bit-exact `sumo` flavour; the loss alone, for one and for B parameter sets;
5. the B parameter sets' loss and final state (a rollout recording nothing) by the batches laid out for SIMD
   (ringsumo.soa, what loss() and Horizon.rollout run for them) against the per-ring kernels, both serial.
Best of --repeat; the kernels are compiled (or loaded from the cache) before anything is timed.
"""

import argparse
import tempfile
import timeit

import numpy as np
from numpy_baseline import paper_rollout

from ringsumo import kernels
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.loss import horizon_loss, loss, soa_loss
from ringsumo.ring import Horizon, RingSystem, horizon_problem, initial_state, warmup
from ringsumo.scenario import BUILTINS
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing


def best(f, repeat):
    """Best wall time of ``repeat`` calls: the least disturbed by the rest of the machine."""
    f()
    return min(timeit.repeat(f, number=1, repeat=repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    sc = BUILTINS["paper"].replace(horizon_steps=a.steps)
    n = sc.n_vehicles
    w = warmup(sc)
    p = np.array(CONTROLLERS["fs"].default_params)
    problem = horizon_problem(sc, "fs")
    h = sc.human
    human = (h.v0, h.T, h.s0, h.a, h.b, h.delta)
    Xn, Vn = paper_rollout(w.x, w.v, a.steps, sc.length, sc.vehicle_length, human, int(w.av_idx[0]), p, sc.dt)
    Xc, Vc = problem.rollout(p)
    print(
        f"mean speed: compiled {Vc.mean():.10f}, NumPy baseline {Vn.mean():.10f} m/s "
        f"(max |dv| {np.abs(Vc - Vn).max():.2g} m/s: NumPy's vectorised pow rounds differently)"
    )

    t_int = best(lambda: problem.rollout(p), a.repeat)
    t_np = best(
        lambda: paper_rollout(w.x, w.v, a.steps, sc.length, sc.vehicle_length, human, int(w.av_idx[0]), p, sc.dt),
        max(1, a.repeat // 2),
    )
    twin = BUILTINS["sumo-twin"].replace(warmup_steps=a.steps, horizon_steps=1)
    humans_only = Horizon(RingSystem.from_scenario(twin), *initial_state(twin), a.steps)
    t_int_sumo = best(lambda: humans_only.rollout(), a.repeat)
    P = np.tile(p, (a.batch, 1)) * np.linspace(0.9, 1.1, a.batch)[:, None]
    t_loss = best(lambda: loss(problem, p), a.repeat)
    t_batch = best(lambda: loss(problem, P), max(1, a.repeat // 2))  # what a population method calls
    rings, x0, v0 = problem.kernel_input(P)
    B, choice = a.batch, problem.system.choice
    F, ms, mg = np.empty(B), np.empty(B), np.empty(B)
    XR, VR = np.empty((1, B, n)), np.empty((1, B, n))
    t_loss_simd = best(lambda: soa_loss[choice](rings, x0, v0, a.steps, F, ms, mg, 0, B), a.repeat)
    t_loss_rings = best(lambda: horizon_loss[choice](rings, x0, v0, a.steps, F, ms, mg, 0, B), a.repeat)
    t_roll_simd = best(lambda: problem.rollout(P, record=False), a.repeat)
    t_roll_rings = best(lambda: kernels.rollout[choice](rings, x0, v0, a.steps, XR, VR), a.repeat)

    import libsumo

    with tempfile.TemporaryDirectory() as d:
        files = netgen.write_scenario_files(twin, d)
        opts = [o for k, v in netgen.sumo_options(twin) for o in (f"--{k}", v)]

        def step_only():
            libsumo.start(["sumo", "-c", str(files["sumocfg"]), "--no-warnings", "true", *opts])
            libsumo.simulationStep()
            t = timeit.default_timer()
            for _ in range(a.steps):
                libsumo.simulationStep()
            dt = timeit.default_timer() - t
            libsumo.close()
            return dt

        t_sumo_step = min(step_only() for _ in range(a.repeat))
        system = RingSystem.from_scenario(twin)

        def with_reads():
            with SumoRing(twin, files["sumocfg"].parent) as ring:
                return ring.run(system, None, [], a.steps, 0).wall_s

        t_sumo_read = min(with_reads() for _ in range(max(1, a.repeat // 2)))

    def us(t, k=1):
        return 1e6 * t / a.steps / k

    print(f"{n} vehicles, {a.steps} steps, best of {a.repeat}:")
    print(f"  compiled core, paper + FS, recorded        {t_int * 1e3:8.2f} ms   ({us(t_int):7.2f} us/step)")
    print(f"  plain NumPy, same step (baseline)          {t_np * 1e3:8.2f} ms   ({us(t_np):7.2f} us/step)")
    print(f"  compiled core, sumo flavour, humans only   {t_int_sumo * 1e3:8.2f} ms   ({us(t_int_sumo):7.2f} us/step)")
    print(f"  compiled core, loss only (nothing recorded) {t_loss * 1e3:7.2f} ms   ({us(t_loss):7.2f} us/step)")
    print(
        f"  the same, B={a.batch} parameter sets            {t_batch * 1e3:8.2f} ms   "
        f"({us(t_batch, a.batch):7.2f} us/step per set)"
    )
    print(
        f"  libsumo, simulationStep only               {t_sumo_step * 1e3:8.2f} ms   ({us(t_sumo_step):7.2f} us/step)"
    )
    print(
        f"  libsumo, every vehicle's state read        {t_sumo_read * 1e3:8.2f} ms   ({us(t_sumo_read):7.2f} us/step)"
    )
    for what, t in (
        ("losses, SIMD batch, serial", t_loss_simd),
        ("losses, per-ring kernel, serial", t_loss_rings),
        ("rollouts, SIMD batch, serial", t_roll_simd),
        ("rollouts, per-ring kernel, serial", t_roll_rings),
    ):
        print(f"  B={B} {what:34s} {t * 1e3:8.2f} ms   ({us(t, B):7.3f} us a ring step)")
    print("ratios (higher: the compiled core faster):")
    print(f"  paper rollout vs plain NumPy                    {t_np / t_int:7.1f}x   (target >= 25x)")
    print(f"  paper rollout vs libsumo stepping               {t_sumo_step / t_int:7.1f}x   (target >= 100x)")
    print(f"  paper rollout vs libsumo with state read        {t_sumo_read / t_int:7.1f}x")
    print(f"  sumo flavour vs libsumo stepping (same dynamics) {t_sumo_step / t_int_sumo:6.1f}x")
    print(f"  batched loss per parameter set vs single loss   {t_loss * a.batch / t_batch:7.2f}x")
    print(f"  SIMD batch vs per-ring kernel, loss             {t_loss_rings / t_loss_simd:7.2f}x")
    print(f"  SIMD batch vs per-ring kernel, rollout          {t_roll_rings / t_roll_simd:7.2f}x")


if __name__ == "__main__":
    main()
