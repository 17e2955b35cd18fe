"""Compile every kernel of the core into numba's disk cache: each flavour and controller, forward, loss and
adjoint, float64 and the complex128 forward of the complex-step checks. ``ringsumo warm`` runs it;
docker/install.sh and .ci/run call it once after installing, so that no command pays the compilation.
Part of the CLI layer: it drives the optimizer's kernels too."""

from __future__ import annotations

import time

import numpy as np


def warm() -> float:
    """Run each kernel once on a tiny ring; returns the wall time [s] (the cold compile when the cache was empty)."""
    from ringsumo.optimizer.adjoint import loss_and_grad
    from ringsumo.optimizer.calibration import CalibrationProblem, Observed
    from ringsumo.optimizer.loss import loss, objective

    from .models.controllers import CONTROLLERS
    from .ring import horizon_problem, run
    from .scenario import BUILTINS

    t0 = time.perf_counter()
    for flavour in ("forward-euler", "sumo", "sumo-ballistic"):
        base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
        sc = base.replace(flavour=flavour, n_vehicles=6, warmup_steps=3, horizon_steps=3)
        for c in ("none", "fs", "linear", "idm"):
            r = run(sc, c)
            objective(r.v, r.gaps, r.system)
            r.ring_x  # noqa: B018  (lane positions to ring coordinates)
            if c == "none":  # the calibration's kernel: loss, gradient and the complex-step forward
                obs = Observed.from_positions(r.ring_x, r.v, sc.dt, sc.vehicle_length, sc.length)
                cp = CalibrationProblem(obs, r.system.flavour.CODE, r.system.form, sc.human_table(), "platoon")
                cp.fit_loss_and_grad(cp.spec.x0)
                cp.fit_loss(cp.spec.x0 + 0j)
                continue
            problem = horizon_problem(sc, c)
            p = np.array(CONTROLLERS[c].x0)
            loss(problem, p)
            loss_and_grad(problem, p)
            loss(problem, np.tile(p, (4, 1)))  # batches: the parallel kernels
            loss_and_grad(problem, np.tile(p, (4, 1)))
            X, V = problem.rollout(p.astype(complex))  # the complex-step checks' forward
            objective(V, problem.system.gaps(X), problem.system)
            problem.system.controller_accel(np.ones(1), np.ones(1), np.ones(1), p)
            problem.system.command_speed(np.ones(1), np.ones(1))
        # the environments' steps (ringsumo.envs): serial and parallel, on the flavour's geometry
        from .envs import make_vec

        for parallel in (False, True):
            vec = make_vec(sc, num_envs=2, parallel=parallel)
            vec.reset(seed=0)
            vec.step(np.zeros((2, 1), np.float32))
    from .linear_stability import analyse  # `ringsumo stability` calls the partials kernel from Python

    analyse(BUILTINS["paper"].replace(n_vehicles=6, warmup_steps=3, horizon_steps=3), "idm")
    return time.perf_counter() - t0
