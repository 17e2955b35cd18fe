"""Stage 5: the controllers optimised on `sumo-twin` under SUMO drivers that are not the twin, over seeds."""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import plots
from ..io import atomic_write_text
from ..scenario import Scenario
from .config import PipelineConfig
from .stage import Row, StageResult, StageSpec, md_table, status
from .validate import TWIN_CONTROLLERS, TwinOptimum, twin_task

# (label, overrides of sumo-twin). The two-lane ring holds 82 vehicles on sumo-twin's ring length: 41 a lane,
# the twin's density on each lane.
STRESS_SETTINGS: tuple[tuple[str, dict], ...] = (
    ("twin", {}),
    ("IDM, speed_dev 0.1", {"sumo": {"speed_dev": 0.1}}),
    ("IDM, reaction 0.5 s", {"sumo": {"action_step_length": 0.5}}),
    ("EIDM", {"sumo": {"human_model": "eidm"}}),
    ("Krauss, sigma 0.5", {"sumo": {"human_model": "krauss", "sigma": 0.5}}),
    ("2 lanes, LC2013", {"sumo": {"lanes": 2, "lc_model": "LC2013"}, "n_vehicles": 82}),
)
STRESS_CONTROLLERS = TWIN_CONTROLLERS
STRESS_SEEDS = {False: 3, True: 2}  # seeds a stochastic setting runs (full run, quick run)


def stress_scenario(cfg: PipelineConfig, overrides: dict) -> Scenario:
    from ..scenario import scenario_from_dict

    twin = cfg.scenario("sumo-twin")
    if "n_vehicles" in overrides:  # the same ring length, more vehicles
        overrides = {**overrides, "ring_length": twin.length}
    return scenario_from_dict(overrides, twin)


@dataclass(frozen=True)
class StressSetting(StageResult):
    """One setting of the stress matrix; ``errors``: the SUMO runs that did not finish."""

    errors: tuple[str, ...]
    label: str
    replication: dict
    params: dict[str, list[float]]
    cells: list  # its points of the gains figure (ringsumo.sumo.replicate.figure_cells)


def stress_setting(index: int, cfg: PipelineConfig, out: Path, *optimised: TwinOptimum) -> StressSetting:
    """One setting of the stress matrix: every twin-optimised controller and no control over its seeds."""
    from ..sumo import netgen
    from ..sumo.replicate import SAFETY_SUFFIX, figure_cells, replicate, write_seed_configs

    t0 = time.perf_counter()
    label, overrides = STRESS_SETTINGS[index]
    sc = stress_scenario(cfg, overrides).replace(name=f"stress{index}")
    params = {o.controller: o.params for o in optimised}
    # every controller as tuned, and the same parameters inside the safety layer (ringsumo.models.safety): the
    # layer must not be the only thing that keeps a controller safe, so both are reported
    controllers = {c: params[c] for c in STRESS_CONTROLLERS if c in params}
    controllers |= {f"{c}{SAFETY_SUFFIX}": p for c, p in list(controllers.items())}
    sumo_dir = netgen.write_scenario_files(sc, out / "sumo", f"stress{index}")["sumocfg"].parent
    seeds = list(range(STRESS_SEEDS[cfg.quick]))
    write_seed_configs(sc, sumo_dir, seeds)
    rep = replicate(sc, controllers, sumo_dir, seeds)
    # a controller failing under a setting is a finding of the table, not a failure of the stage; a SUMO run
    # that did not finish is recorded and the others go on
    return StressSetting(
        **status(wall_s=time.perf_counter() - t0),
        errors=tuple(f"{label}, seed {r.seed}, {r.controller}: {r.error}" for r in rep.runs if not r.ok),
        label=label,
        replication=rep.to_json(),
        params={c: [float(x) for x in p] for c, p in controllers.items()},
        cells=figure_cells(rep, label),
    )


def _num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _rows(part: StressSetting):
    for c, s in part.replication["summary"].items():
        interval = "-" if s["ci_low"] is None else f"[{s['ci_low']:+.3f}, {s['ci_high']:+.3f}]"
        safety_binds = s.get("safety_binds")
        yield (
            part.label,
            c,
            f"{s['n_seeds']}" + (" (det.)" if s["deterministic"] else ""),
            _num(s["baseline_mean_speed"], ".3f"),
            _num(s["mean_gain"], "+.3f"),
            interval,
            _num(s["min_gap"], ".2f"),
            _num(s["min_ttc_s"], ".2f"),
            s["collisions"],
            s["hard_brakings"],
            s["lane_changes"],
            "-" if safety_binds is None else f"{100 * safety_binds:.1f}",
            s["verdict"],
        )


@dataclass(frozen=True)
class Stress(StageResult):
    errors: tuple[str, ...]
    settings: tuple[StressSetting, ...]

    HEADER = (
        "SUMO drivers",
        "controller",
        "seeds",
        "no control [m/s]",
        "gain [m/s]",
        "95 % interval",
        "min gap [m]",
        "min TTC [s]",
        "collisions",
        "hard brakings",
        "lane changes",
        "cap held [% AV steps]",
        "verdict",
    )

    @property
    def rows(self) -> tuple[Row, ...]:
        return tuple(r for part in self.settings for r in _rows(part))

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, self.rows)

    def to_json(self) -> dict:
        return {
            "passed": self.passed,
            "failures": list(self.failures),
            "errors": list(self.errors),
            "stress_md": self.table_md,
            "settings": [{"label": p.label, **p.replication} for p in self.settings],
            "params": self.settings[0].params if self.settings else {},
            "wall_s": self.wall_s,
        }


def stage_stress(out: Path, parts: list[StressSetting]) -> Stress:
    """The stress matrix's table, figure and record from its settings."""
    res = Stress(
        **status(wall_s=sum(p.wall_s for p in parts)),
        errors=tuple(e for p in parts for e in p.errors),
        settings=tuple(parts),
    )
    atomic_write_text(out / "stress.md", res.table_md + "\n")
    cells = [c for p in parts for c in p.cells]
    plots.gain_intervals(out / "stress_gains.png", cells, "controllers optimised on sumo-twin, SUMO's drivers varied")
    return res


STRESS_TASKS = tuple(f"stress_{i}" for i in range(len(STRESS_SETTINGS)))
_TWIN_TASKS = tuple(twin_task(c) for c in STRESS_CONTROLLERS)


def _assemble(cfg: PipelineConfig, out: Path, done: Mapping[str, Any]) -> Stress:
    return stage_stress(out, [done[k] for k in STRESS_TASKS])


STAGE = StageSpec(
    "stress",
    tasks={t: (functools.partial(stress_setting, i), _TWIN_TASKS) for i, t in enumerate(STRESS_TASKS)},
    assemble=_assemble,
)
