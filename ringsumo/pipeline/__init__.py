"""``ringsumo pipeline``: reproduce Table 1, validate in SUMO on sumo-twin, transfer and integrator sensitivity,
the ring-road transfer, the stress matrix and the linear stability of the paper ring.

Part of the CLI layer. Every stage records whether it passed and why not; the command exits 0 only when all did.

A stage is a module: a function from its inputs to a frozen result (ringsumo.pipeline.stage.StageResult) with
``to_json()`` (its section of results.json) and the rows of its table, and a ``STAGE`` entry for the registry
(ringsumo.pipeline.run.REGISTRY: a new stage is one module and one line there). report.py writes report.md
from the results; run.py runs the stages' tasks, in a process pool or in turn.
"""

from __future__ import annotations

from .animation import PIPELINE_GIF_FRAMES, Animation, animate_twin_fs
from .config import (
    FIXED_TOL,
    OPTIMISED,
    OPTIMISED_SLACK,
    PAPER_TABLE1,
    QUICK,
    SENSITIVITY_DT,
    TWIN_FS_SUMO_MIN,
    TWIN_MEAN_SPEED_TOL,
    PipelineConfig,
)
from .report import report_md
from .reproduce import Reproduce, Table1Row, stage_reproduce
from .road import Road, RoadPart, road_to_twin, road_train, stage_road, twin_to_road
from .run import REGISTRY, STAGES, TASKS, run_pipeline, run_stages
from .sensitivity import Sensitivity, stage_sensitivity
from .stability import Stability, stage_stability
from .stage import PipelineRun, StageResult, StageSpec
from .stress import (
    STRESS_CONTROLLERS,
    STRESS_SEEDS,
    STRESS_SETTINGS,
    Stress,
    StressSetting,
    stage_stress,
    stress_scenario,
    stress_setting,
)
from .transfer import Transfer, stage_transfer
from .validate import TwinOptimum, Validate, stage_validate, twin_optimise

__all__ = [
    "FIXED_TOL",
    "OPTIMISED",
    "OPTIMISED_SLACK",
    "PAPER_TABLE1",
    "PIPELINE_GIF_FRAMES",
    "QUICK",
    "REGISTRY",
    "SENSITIVITY_DT",
    "STAGES",
    "STRESS_CONTROLLERS",
    "STRESS_SEEDS",
    "STRESS_SETTINGS",
    "TASKS",
    "TWIN_FS_SUMO_MIN",
    "TWIN_MEAN_SPEED_TOL",
    "Animation",
    "PipelineConfig",
    "PipelineRun",
    "Reproduce",
    "Road",
    "RoadPart",
    "Sensitivity",
    "Stability",
    "StageResult",
    "StageSpec",
    "Stress",
    "StressSetting",
    "Table1Row",
    "Transfer",
    "TwinOptimum",
    "Validate",
    "animate_twin_fs",
    "report_md",
    "road_to_twin",
    "road_train",
    "run_pipeline",
    "run_stages",
    "stage_reproduce",
    "stage_road",
    "stage_sensitivity",
    "stage_stability",
    "stage_stress",
    "stage_transfer",
    "stage_validate",
    "stress_scenario",
    "stress_setting",
    "twin_optimise",
    "twin_to_road",
]
