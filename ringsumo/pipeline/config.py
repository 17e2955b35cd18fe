"""What the pipeline runs: the paper's figures it checks against, its tolerances and its configuration."""

from __future__ import annotations

from dataclasses import dataclass

from .. import jobs
from ..scenario import BUILTINS, Scenario

# Keane & Gao, Table 1 and text: average speed [m/s]
PAPER_TABLE1 = {
    "no control": 11.38,
    "FS optimised": 14.52,
    "linear optimised": 14.41,
    "IDM optimised": 14.47,
    "FS default": 14.06,
}
FIXED_TOL = 0.005  # the fixed rows must match to +-0.005 m/s
OPTIMISED_SLACK = 0.01  # an optimised row must reach at least the paper's value minus this
TWIN_FS_SUMO_MIN = 14.0  # FS optimised on sumo-twin must give at least this in SUMO [m/s]
TWIN_MEAN_SPEED_TOL = 0.01  # [m/s] internal (flavour sumo) and SUMO must agree on the mean speed
OPTIMISED = ("fs", "linear", "idm")
# Table 1's row of each optimised controller
OPTIMISED_ROW = {"fs": "FS optimised", "linear": "linear optimised", "idm": "IDM optimised"}
SENSITIVITY_DT = (0.05, 0.1, 0.25)


# --quick: each geometry's short run. A ring's is long enough for a wave to form, short enough for a smoke run;
# a road's holds one slow-down of the leader.
QUICK: dict[str, dict[str, float]] = {
    "ring": {"warmup_steps": 8000, "horizon_steps": 800},
    "road": {"horizon_steps": 480, "leader_cruise_s": 20.0},
}


@dataclass(frozen=True)
class PipelineConfig:
    quick: bool = False
    maxiter: int = 200
    method: str = jobs.DEFAULT_METHOD  # how every controller is optimised (jobs.METHODS)
    budget: int | None = None  # rollouts of the global search
    seed: int = 0

    def optimize(self, sc: Scenario, controller: str):
        budget = min(self.budget or 10**9, 120) if self.quick else self.budget  # quick: 5 generations
        opts = jobs.OptimizeOptions(method=self.method, budget=budget, seed=self.seed, maxiter=self.iterations)
        return jobs.optimize_scenario(sc, controller, opts)

    def scenario(self, name: str) -> Scenario:
        sc = BUILTINS[name]
        return sc.replace(**QUICK[sc.geometry]) if self.quick else sc

    @property
    def sensitivity_dts(self):
        return (0.25,) if self.quick else SENSITIVITY_DT

    @property
    def iterations(self) -> int:
        return 3 if self.quick else self.maxiter
