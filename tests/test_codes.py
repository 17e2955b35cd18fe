"""A code the kernels have no branch for (a controller, flavour, IDM form or geometry added to a registry but
not to the compiled dispatch) fails in every kernel that reads it, instead of running another model."""

import dataclasses
import types

import numpy as np
import pytest

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.loss import PARALLEL_MIN_BATCH, loss
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS

UNKNOWN = 7  # no controller, flavour, IDM form or geometry has this code

P = np.array(CONTROLLERS["fs"].x0)
BATCH = np.tile(P, (PARALLEL_MIN_BATCH, 1))  # large enough for the parallel kernels
ONE = np.ones(1)
KERNELS = {
    "rollout": lambda q: q.rollout(P),
    "complex rollout": lambda q: q.rollout(P.astype(complex)),
    "loss": lambda q: loss(q, P),
    "batched loss": lambda q: loss(q, BATCH),
    "gradient": lambda q: loss_and_grad(q, P),
    "batched gradient": lambda q: loss_and_grad(q, BATCH),
    "gaps": lambda q: q.system.gaps(q.x0),
    "SUMO coupling: controller": lambda q: q.system.controller_accel(ONE, ONE, ONE, P),
    "SUMO coupling: command speed": lambda q: q.system.command_speed(ONE, ONE),
}
STEPPING = ["rollout", "complex rollout", "loss", "batched loss", "gradient", "batched gradient"]
READERS = {
    "controller": STEPPING + ["SUMO coupling: controller"],
    "flavour": STEPPING + ["SUMO coupling: command speed"],
    "form": STEPPING,
    "geometry": STEPPING + ["gaps"],
}


def _problem():
    return horizon_problem(BUILTINS["paper"].replace(warmup_steps=20, horizon_steps=20), "fs")


def _unknown(field):
    problem = _problem()
    system = problem.system
    if field == "controller":
        system.controller = dataclasses.replace(system.controller, code=UNKNOWN)
    elif field == "flavour":
        system.flavour = types.SimpleNamespace(CODE=UNKNOWN)
    elif field == "form":
        system.form = UNKNOWN
    else:
        system.geometry.code = UNKNOWN
    return problem


@pytest.mark.parametrize("field, kernel", [(f, k) for f, ks in READERS.items() for k in ks])
def test_an_unknown_code_fails_in_every_kernel_that_reads_it(field, kernel):
    with pytest.raises(ValueError, match="no branch"):
        KERNELS[kernel](_unknown(field))


def test_the_known_codes_run_in_every_kernel():
    problem = _problem()
    for run in KERNELS.values():
        run(problem)
