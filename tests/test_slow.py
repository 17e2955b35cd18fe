"""Full-horizon runs: Table 1, the sumo-twin validation in SUMO, full-length trajectory agreement."""

from pathlib import Path

import numpy as np
import pytest

from ringsumo import jobs
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.pipeline import OPTIMISED_SLACK, PAPER_TABLE1, TWIN_FS_SUMO_MIN
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS
from ringsumo.sumo import netgen
from ringsumo.sumo.validate import validate

pytestmark = pytest.mark.slow
ROOT_NETS = Path(__file__).resolve().parents[1] / "sumo_nets"


@pytest.mark.parametrize(
    "controller, row", [("fs", "FS optimised"), ("linear", "linear optimised"), ("idm", "IDM optimised")]
)
def test_table1_optimised_rows(controller, row):
    """Table 1's optimised rows by the default (global) method. On the paper's FS problem it reaches -1.415e6
    without a crash, where local L-BFGS-B from x0 stops far above."""
    from ringsumo.ring import run

    sc = BUILTINS["paper"]
    o = jobs.optimize_scenario(sc, controller)
    assert o.method == "global" and o.mean_speed >= PAPER_TABLE1[row] - OPTIMISED_SLACK
    start = loss_and_grad(horizon_problem(sc, controller), np.array(CONTROLLERS[controller].x0))
    assert o.objective < start.loss
    if controller == "fs":
        assert o.objective <= -1.415e6 and run(sc, "fs", o.params).gaps.min() > 0


def test_sumo_twin_fs_optimised_holds_in_sumo(tmp_path):
    """FS optimised on sumo-twin as the pipeline does it (its budget: the main job's claim) holds in SUMO. (The
    default budget's optimum: Table 1's rows on the paper's ring.)"""
    from ringsumo.cli.pipeline import PIPELINE_BUDGET

    sc = BUILTINS["sumo-twin"]
    o = jobs.optimize_scenario(sc, "fs", budget=PIPELINE_BUDGET)
    d = netgen.write_scenario_files(sc, tmp_path)["sumocfg"].parent
    res = validate(sc, "fs", o.params, d)
    assert res.safe, res.failures
    assert res.sumo["mean_speed"] >= TWIN_FS_SUMO_MIN
    assert res.collisions == 0 and res.teleports == 0


@pytest.mark.parametrize("controller", ["none", "linear", "idm"])
def test_full_run_agreement_sumo_flavour(controller, tmp_path):
    sc = BUILTINS["sumo-twin"]
    res = validate(sc, controller, np.array(CONTROLLERS[controller].default_params), ROOT_NETS / sc.name)
    assert res.max_position_diff_m <= 1e-6 and res.max_speed_diff_mps <= 1e-6


def test_global_default_is_never_worse_than_local():
    """For the smooth controllers the default (global) method is never worse than local L-BFGS-B from x0 (the
    FS problem, where it is far better: test_table1_optimised_rows)."""
    sc = BUILTINS["paper"]
    for c in ("linear", "idm"):
        g = jobs.optimize_scenario(sc, c, budget=1200)
        loc = jobs.optimize_scenario(sc, c, method="local")
        assert g.objective <= loc.objective
