"""report.md: the pipeline's Markdown report, built from the stage results (ringsumo.pipeline.stage.PipelineRun).

One function a section, each from its stage's result; SECTIONS puts them in the report's order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .stability import Stability
    from .stage import PipelineRun


def _reproduce(res: Any, run: PipelineRun) -> list[str]:
    return [
        "## 1. Reproduce: Table 1 of Keane & Gao on `paper` (forward Euler, dt 0.25 s)",
        "",
        res.table_md,
        "",
        "![Fig. 1](fig1_no_control.png)",
        "",
        "![Fig. 2](fig2_fs_default.png)",
        "",
        "![Fig. 3](fig3_fs_optimised.png)",
        "",
    ]


def _validate(res: Any, run: PipelineRun) -> list[str]:
    return [
        "## 2. Validate: `sumo-twin` (human a = 0.8 m/s^2, SUMO's own IDM step) in SUMO through libsumo",
        "",
        "Controllers optimised in the internal simulator (flavour `sumo`), then deployed in SUMO. Gains are over"
        " each simulator's own no-control run.",
        "",
        res.table_md,
        "",
        "![FS on sumo-twin](twin_fs_spacetime_internal_vs_sumo.png)",
        "",
        "![The ring under FS optimised on sumo-twin](twin_fs.gif)",
        "",
    ]


def _transfer_header() -> list[str]:
    """Section 3 holds two stages: its header comes with whichever finished."""
    return ["## 3. Transfer and integrator sensitivity", ""]


def _transfer(res: Any, run: PipelineRun) -> list[str]:
    return [
        "Parameters optimised on `paper` (forward Euler) deployed in SUMO on the paper ring, where SUMO's IDM"
        " step gives no stop-and-go wave of its own:",
        "",
        res.table_md,
        "",
    ]


def _sensitivity(res: Any, run: PipelineRun) -> list[str]:
    return [
        "No-control mean speed of `paper` under each dynamics flavour and step (same physical warm-up and horizon):",
        "",
        res.table_md,
        "",
    ]


def _road(res: Any, run: PipelineRun) -> list[str]:
    return [
        "## 4. Beyond the ring: `sumo-twin` and the open road `road`, both ways, in both simulators",
        "",
        "The road: 41 vehicles with sumo-twin's drivers behind a first car that slows from 15 to 4 m/s and"
        " recovers, every 103 s. Each controller optimised on one geometry is deployed on the other (and on"
        " its own); gains are over each scenario's no-control run in SUMO; amplification is the last car's"
        " speed standard deviation over the leader's (below 1: the platoon damps the wave).",
        "",
        res.table_md,
        "",
        "![FS optimised on sumo-twin, on the road](road_fs_spacetime_internal_vs_sumo.png)",
        "",
    ]


def _stress(res: Any, run: PipelineRun) -> list[str]:
    lines = [
        "## 5. Stress: SUMO's drivers are not the model the controllers were optimised on",
        "",
        "The controllers optimised on `sumo-twin` (fs, linear, idm from stage 2, pi), deployed in SUMO under"
        " other driver settings, each over seeds, every controller paired with no control on the same seed"
        " and the same saved warm-up. Gain: mean over seeds of (controller minus no control) [m/s], with its"
        " 95 % interval (Student's t). A deterministic setting (SUMO draws no random number) runs once."
        " Verdict: `gain` (interval above 0), `no clear gain` (interval includes 0), `LOSS`, or `FAILS`"
        " (collisions).",
        "",
        res.table_md,
        "",
        "![gains under each setting](stress_gains.png)",
        "",
    ]
    if res.errors:
        lines += ["SUMO runs that did not finish: " + "; ".join(res.errors), ""]
    return lines


def stability_section(res: Stability) -> list[str]:
    """Section 6, also kept in results.json (the stability stage's report_md)."""
    ode = res.integrator[0]["continuous_growth_rate_per_s"]
    return [
        "## 6. Linear stability of the paper ring",
        "",
        "The uniform flow at equilibrium linearised through the simulator's own partials (`ringsumo stability`):"
        " the growth rate of the least stable mode of one step (above 0: a small perturbation grows) and the"
        " number of waves around the ring of that mode; the controllers are the reproduce stage's optima.",
        "",
        res.table_md,
        "",
        f"No control under each flavour and step: growth rate [1/s] of the least stable mode (the ODE's"
        f" {ode:+.3e}; every flavour tends to it as dt -> 0):",
        "",
        res.integrator_md,
        "",
        "![eigenvalues, paper, no control](stability_eigenvalues.png)",
        "",
    ]


def _stability(res: Any, run: PipelineRun) -> list[str]:
    return ["\n".join(stability_section(res))]


# (stage, its section) in the report's order
SECTIONS: tuple[tuple[str, Callable[[Any, PipelineRun], list[str]]], ...] = (
    ("reproduce", _reproduce),
    ("validate", _validate),
    ("transfer", _transfer),
    ("sensitivity", _sensitivity),
    ("road", _road),
    ("stress", _stress),
    ("stability", _stability),
)


def _head(run: PipelineRun) -> list[str]:
    status = "PASSED" if run.passed else "FAILED"
    if run.interrupted:
        status = f"INTERRUPTED by {run.interrupted_by}"
    lines = [
        "# ringsumo pipeline report",
        "",
        f"{'quick smoke run (short horizons: numbers are not the paper result)' if run.quick else 'full run'}; "
        f"wall time {run.wall_s:.1f} s; overall: **{status}**",
        "",
    ]
    if run.interrupted:
        missing = [k for k in run.judged if k not in run.stages]
        lines += [f"Interrupted before these stages finished: {', '.join(missing)}.", ""]
    return lines


def report_md(run: PipelineRun) -> str:
    """The report of the stages that finished (all of them, unless the run was interrupted)."""
    lines = _head(run)
    for name, section in SECTIONS:
        if name == "transfer" and {"transfer", "sensitivity"} & set(run.stages):
            lines += _transfer_header()
        if name in run.stages:
            lines += section(run.stages[name], run)
    for name in run.judged:
        if name in run.stages and run.stages[name].failures:
            lines += [f"**Stage {name} failed:** " + "; ".join(run.stages[name].failures), ""]
    return "\n".join(lines)
