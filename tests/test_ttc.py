"""The loss's time-to-collision term (ttc_weight, ttc_min): its adjoint against the complex step through the same
kernels, and its bad input."""

import numpy as np
import pytest

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import check_gradient
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS


@pytest.mark.parametrize("name, controller", [("sumo-twin", "fs"), ("sumo-twin", "linear"), ("paper", "fs")])
def test_ttc_term_adjoint_equals_complex_step(name, controller):
    # the loss's time-to-collision term (ttc_weight, ttc_min) with a threshold the wave's vehicles cross, on
    # both IDM forms (a term of the states: the gap, the own and the leader's speed)
    sc = BUILTINS[name].replace(warmup_steps=2000, horizon_steps=400, ttc_weight=100.0, ttc_min=40.0)
    p = np.array(CONTROLLERS[controller].default_params, dtype=float)
    g = check_gradient(horizon_problem(sc, controller), p, "cs")
    off = check_gradient(horizon_problem(sc.replace(ttc_weight=0.0), controller), p, "cs")
    assert g.loss > off.loss  # the term is active
    assert not np.allclose(g.grad, off.grad)
    assert g.check.relative_error_norm < 1e-10, g.check.relative_error


def test_ttc_weight_below_zero_is_refused(cli, tmp_path):
    r = cli("simulate", "--scenario", "paper", "--set", "ttc_weight=-1", "--out", str(tmp_path / "s"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "ringsumo simulate: error: scenario.ttc_weight: must be a number >= 0 [m^2/s^4] (got -1)"
    ]
    assert not (tmp_path / "s").exists()
