"""Stage 4: beyond the ring. Each controller optimised on `sumo-twin` deployed on the open road `road` and the
other way round, in both simulators: three pieces that run as soon as what each needs exists, and their table."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import jobs
from ..io import atomic_write_text
from .config import OPTIMISED, PipelineConfig
from .stage import Checks, Row, StageResult, StageSpec, md_table
from .validate import Validate


@dataclass(frozen=True)
class RoadPart(StageResult):
    """Runs in both simulators, by label; ``road_params``: the road's own optima (the piece that trained them)."""

    runs: dict
    road_params: dict[str, list[float]] | None = None


def road_deploy(cfg: PipelineConfig, out: Path, jobs_list) -> RoadPart:
    """Run (scenario, controller, params, trained_on, stem) in both simulators; the simulators must agree (the
    sumo flavour is SUMO's step); what a transfer does to safety is a finding for the table, not a failure."""
    from ..sumo import netgen

    st = Checks(f"road transfer: {len(jobs_list)} run(s) in both simulators")
    runs = {}
    for sc, c, params, trained_on, stem in jobs_list:
        sumo_dir = out / "sumo" / f"road_stage_{sc.name}"
        if not (sumo_dir / f"{netgen.NET_NAME}.sumocfg").exists():
            netgen.write_scenario_files(sc, out / "sumo", f"road_stage_{sc.name}")
        res = jobs.validate_scenario(sc, c, params, out, figures=stem == "road_fs_", stem=stem, sumo_dir=sumo_dir)
        st.check(res.compared and bool(res.agree), f"{sc.name} {c} ({trained_on}): simulators disagree")
        record = {k: v for k, v in res.to_json().items() if k != "table_md"}
        runs[f"{c}, trained on {trained_on}, on {sc.name}"] = {**record, "trained_on": trained_on}
    return RoadPart(**st.status(), runs=runs)


def road_train(cfg: PipelineConfig, out: Path) -> RoadPart:
    """Optimise every controller on the open road; run no control and the road's own optima there."""
    road = cfg.scenario("road")
    params = {c: cfg.optimize(road, c).params for c in OPTIMISED}
    part = road_deploy(
        cfg,
        out,
        [(road, "none", np.zeros(0), "-", "road_none_")]
        + [(road, c, params[c], road.name, f"road_{c}_own_") for c in OPTIMISED],
    )
    trained = {c: [float(x) for x in p] for c, p in params.items()}
    return RoadPart(part.passed, part.failures, part.wall_s, part.runs, road_params=trained)


def road_to_twin(cfg: PipelineConfig, out: Path, trained: RoadPart) -> RoadPart:
    """The road's optima deployed on sumo-twin."""
    twin = cfg.scenario("sumo-twin")
    jobs_list = [(twin, c, np.asarray(p), "road", f"road_{c}_to_twin_") for c, p in (trained.road_params or {}).items()]
    return road_deploy(cfg, out, jobs_list)


def twin_to_road(cfg: PipelineConfig, out: Path, validate: Validate) -> RoadPart:
    """sumo-twin's optima (the validate stage's) deployed on the open road."""
    road = cfg.scenario("road")
    jobs_list = [(road, c, np.asarray(p), "sumo-twin", f"road_{c}_") for c, p in validate.twin_params().items()]
    return road_deploy(cfg, out, jobs_list)


@dataclass(frozen=True)
class Road(StageResult):
    rows: tuple[Row, ...]
    road_params: dict[str, list[float]]
    runs: dict

    HEADER = (
        "controller",
        "internal [m/s]",
        "SUMO [m/s]",
        "gain in SUMO",
        "amplification internal / SUMO",
        "SUMO min gap [m]",
        "collisions",
    )

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, self.rows)

    def to_json(self) -> dict:
        return {**self.status_json(), "road_md": self.table_md, "road_params": self.road_params, "runs": self.runs}


def _rank(label: str):
    """No control first, then the controllers in their usual order."""
    c = label.split(",")[0]
    return (c != "none", OPTIMISED.index(c) if c in OPTIMISED else -1, label)


def _row(label: str, res: dict, base: float | None) -> Row:
    on_road = bool(res["internal"].get("platoon"))
    amp = [res[k].get("platoon", {}).get("amplification") for k in ("internal", "sumo")]
    return (
        label.replace(", on", "; on"),
        f"{res['internal']['mean_speed']:.4f}",
        f"{res['sumo']['mean_speed']:.4f}",
        "-" if base is None else f"{res['sumo']['mean_speed'] - base:+.3f}",
        " / ".join("-" if a is None else f"{a:.3f}" for a in amp) if on_road else "-",
        f"{res['sumo']['min_gap']:.2f}",
        res["collisions"],
    )


def stage_road(out: Path, parts: list[RoadPart], validate: Validate | None) -> Road:
    """The road stage's record and table from its pieces (sumo-twin's no-control run is the validate stage's)."""
    runs: dict = {}
    for part in parts:
        runs.update(part.runs)
    if validate is not None and "none" in validate.results:
        runs["none, trained on -, on sumo-twin"] = {**validate.results["none"], "trained_on": "-"}
    base = {
        r["scenario"]: r["sumo"]["mean_speed"]
        for k, r in runs.items()
        if k.startswith("none,") and r.get("sumo") is not None
    }
    rows = tuple(
        _row(label, runs[label], base.get(runs[label]["scenario"]))
        for label in sorted(runs, key=_rank)
        if runs[label].get("internal") is not None
    )
    failures = [f for p in parts for f in p.failures]
    road = Road(
        passed=not failures,
        failures=tuple(failures),
        wall_s=sum(p.wall_s for p in parts),
        rows=rows,
        road_params=next((p.road_params for p in parts if p.road_params is not None), {}),
        runs=runs,
    )
    atomic_write_text(out / "road_transfer.md", road.table_md + "\n")
    return road


ROAD_TASKS = ("road_train", "road_to_twin", "twin_to_road")


def _assemble(cfg: PipelineConfig, out: Path, done: Mapping[str, Any]) -> Road:
    return stage_road(out, [done[k] for k in ROAD_TASKS], done.get("validate"))


STAGE = StageSpec(
    "road",
    tasks={
        "road_train": (road_train, ()),
        "road_to_twin": (road_to_twin, ("road_train",)),
        "twin_to_road": (twin_to_road, ("validate",)),
    },
    assemble=_assemble,
)
