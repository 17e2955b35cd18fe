"""Stage 2: the controllers optimised on `sumo-twin` in the internal simulator (flavour sumo), run in SUMO."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import jobs
from ..io import atomic_write_text
from .config import OPTIMISED, TWIN_FS_SUMO_MIN, TWIN_MEAN_SPEED_TOL, PipelineConfig
from .stage import Checks, Row, StageResult, StageSpec, md_table, status

TWIN_CONTROLLERS = ("fs", "linear", "idm", "pi")  # optimised on sumo-twin: OPTIMISED's, then pi (stress only)


@dataclass(frozen=True)
class TwinOptimum(StageResult):
    """One controller optimised on sumo-twin."""

    controller: str
    params: list[float]
    optimisation: dict

    def to_json(self) -> dict:
        return {
            **self.status_json(),
            "controller": self.controller,
            "params": self.params,
            "optimisation": self.optimisation,
        }


def twin_optimise(controller: str, cfg: PipelineConfig, out: Path) -> TwinOptimum:
    """One controller optimised on sumo-twin: a task of its own, so that the validate stage and the stress
    settings start as soon as the optimisations they need are done (and the two workers share them)."""
    t0 = time.perf_counter()
    o = cfg.optimize(cfg.scenario("sumo-twin"), controller)
    return TwinOptimum(
        **status(wall_s=time.perf_counter() - t0),
        controller=controller,
        params=[float(x) for x in o.params],
        optimisation=o.to_json(),
    )


@dataclass(frozen=True)
class Validate(StageResult):
    rows: tuple[Row, ...]
    results: dict  # controller -> its validation record (with its optimisation, but none's)

    HEADER = (
        "controller",
        "internal [m/s]",
        "SUMO [m/s]",
        "gain internal",
        "gain SUMO",
        "SUMO fuel [l/100 km]",
        "fuel saving SUMO",
        "max |dx| [m]",
        "max |dv| [m/s]",
        "collisions",
        "teleports",
    )

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, self.rows)

    def to_json(self) -> dict:
        return {**self.status_json(), "table_md": self.table_md, "results": self.results}

    def twin_params(self) -> dict:
        """The parameters each controller was optimised to on sumo-twin."""
        return {c: r["params"] for c, r in self.results.items() if c != "none" and "params" in r}


def _fuel(res) -> float:
    """SUMO's own fuel of a validation (issue 23)."""
    return res.energy["sumo"]["fuel_l_per_100km"]["all"] if res.energy else float("nan")


def stage_validate(cfg: PipelineConfig, out: Path, *optimised: TwinOptimum) -> Validate:
    """The controllers optimised on sumo-twin (``optimised``) in both simulators."""
    from ..sumo import netgen

    st = Checks("validate on `sumo-twin` in SUMO (flavour sumo)")
    sc = cfg.scenario("sumo-twin")
    sumo_dir = out / "sumo" / sc.name
    netgen.write_scenario_files(sc, out / "sumo", sc.name)
    # figures: only the ones the report shows
    base = jobs.validate_scenario(sc, "none", np.zeros(0), out, figures=False, stem="twin_none_", sumo_dir=sumo_dir)
    results = {"none": base}
    records = {"none": base.to_json()}
    for o in optimised:
        c = o.controller
        results[c] = jobs.validate_scenario(
            sc, c, np.asarray(o.params), out, figures=c == "fs", stem=f"twin_{c}_", sumo_dir=sumo_dir
        )
        records[c] = {**results[c].to_json(), "optimisation": o.optimisation}
    rows = []
    b_int = base.internal["mean_speed"] if base.internal else float("nan")
    b_sumo = base.sumo["mean_speed"] if base.sumo else float("nan")
    b_fuel = _fuel(base)  # the fuel saving is over SUMO's none row
    for c, res in results.items():
        st.check(res.safe, f"sumo-twin {c}: " + "; ".join(res.failures))
        if res.internal is None or res.sumo is None:
            continue
        mi, ms = res.internal["mean_speed"], res.sumo["mean_speed"]
        # the same dynamics: SUMO must confirm the internal result (trajectory agreement itself is reported)
        st.check(
            abs(mi - ms) <= TWIN_MEAN_SPEED_TOL,
            f"sumo-twin {c}: SUMO mean speed {ms:.4f} differs from internal {mi:.4f} by more than "
            f"{TWIN_MEAN_SPEED_TOL}",
        )
        fuel = _fuel(res)
        rows.append(
            (
                c,
                f"{mi:.4f}",
                f"{ms:.4f}",
                f"{mi - b_int:+.3f}",
                f"{ms - b_sumo:+.3f}",
                f"{fuel:.3f}",
                f"{100.0 * (1.0 - fuel / b_fuel):+.1f} %",
                f"{res.max_position_diff_m:.2e}",
                f"{res.max_speed_diff_mps:.2e}",
                res.collisions,
                res.teleports,
            )
        )
    fs_sumo = results["fs"].sumo if "fs" in results else None
    if not cfg.quick and fs_sumo is not None:
        st.check(
            fs_sumo["mean_speed"] >= TWIN_FS_SUMO_MIN,
            f"sumo-twin FS optimised gives {fs_sumo['mean_speed']:.3f} m/s in SUMO < {TWIN_FS_SUMO_MIN}",
        )
    v = Validate(
        **st.status(),
        rows=tuple(rows),
        results={c: {k: x for k, x in r.items() if k != "table_md"} for c, r in records.items()},
    )
    atomic_write_text(out / "sumo_twin_validation.md", v.table_md + "\n")
    return v


def twin_task(c: str) -> str:
    return f"twin_{c}"


# the sumo-twin optimisations: tasks of their own (validate's and the stress stage's), not a section of results
TWIN = StageSpec(
    "twin",
    tasks={twin_task(c): (functools.partial(twin_optimise, c), ()) for c in TWIN_CONTROLLERS},
    judged=False,
    recorded=False,
)
STAGE = StageSpec("validate", tasks={"validate": (stage_validate, tuple(twin_task(c) for c in OPTIMISED))})
