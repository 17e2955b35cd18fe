"""Stage 1: Table 1 of Keane & Gao reproduced on `paper` (forward Euler, dt 0.25 s), and Figs. 1-3."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from .. import plots
from ..io import atomic_write_text, write_json
from ..metrics import run_energy
from ..models.controllers import CONTROLLERS
from ..ring import run
from ..scenario import Scenario
from .config import FIXED_TOL, OPTIMISED, OPTIMISED_ROW, OPTIMISED_SLACK, PAPER_TABLE1, PipelineConfig
from .stage import Checks, StageResult, StageSpec, md_table

_log = logging.getLogger(__name__)

ORDER = ("no control", "FS optimised", "linear optimised", "IDM optimised", "FS default")  # Table 1's rows
FIXED = ("no control", "FS default")  # the rows that take no optimisation: they must match the paper


@dataclass(frozen=True)
class Table1Row:
    row: str
    paper_mps: float
    ours_mps: float
    difference_mps: float
    fuel_l_per_100km: float

    def to_json(self) -> dict:
        return {
            "row": self.row,
            "paper_mps": self.paper_mps,
            "ours_mps": self.ours_mps,
            "difference_mps": self.difference_mps,
            "fuel_l_per_100km": self.fuel_l_per_100km,
        }

    def cells(self) -> tuple[str, ...]:
        return (
            self.row,
            f"{self.paper_mps:.2f}",
            f"{self.ours_mps:.4f}",
            f"{self.difference_mps:+.4f}",
            f"{self.fuel_l_per_100km:.3f}",
        )


@dataclass(frozen=True)
class Reproduce(StageResult):
    rows: tuple[Table1Row, ...]
    optimisations: dict  # controller -> its optimisation's record
    params: dict[str, list[float]]  # controller -> its optimum

    HEADER = ("", "paper [m/s]", "ringsumo [m/s]", "difference", "fuel [l/100 km]")

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, [r.cells() for r in self.rows])

    def to_json(self) -> dict:
        return {
            **self.status_json(),
            "table": [r.to_json() for r in self.rows],
            "table_md": self.table_md,
            "optimisations": self.optimisations,
            "params": self.params,
        }


def stage_reproduce(cfg: PipelineConfig, out: Path) -> Reproduce:
    st = Checks("reproduce Table 1 on `paper` (forward Euler, dt 0.25 s)")
    sc = cfg.scenario("paper")
    runs = {"no control": run(sc, "none"), "FS default": run(sc, "fs", CONTROLLERS["fs"].default_params)}
    speeds = {k: float(r.v.mean()) for k, r in runs.items()}
    optim, params = {}, {}
    for c in OPTIMISED:
        o = cfg.optimize(sc, c)
        optim[c], params[c], speeds[OPTIMISED_ROW[c]] = o.to_json(), o.params, o.mean_speed
        _log.info(f"  {c}: {o.mean_speed:.4f} m/s after {o.n_evals} evaluations, {o.wall_s:.1f} s")
    runs |= {OPTIMISED_ROW[c]: run(sc, c, params[c]) for c in OPTIMISED}
    # the fuel column (issue 23): each row's run, its fuel over the horizon (ringsumo.metrics.run_energy)
    fuel = {k: run_energy(r, runs["no control"])["fuel_l_per_100km"]["all"] for k, r in runs.items()}
    figures(out, sc, runs, speeds)
    rows = []
    for k in ORDER:
        paper, ours = PAPER_TABLE1[k], speeds[k]
        if not cfg.quick:
            if k in FIXED:
                st.check(abs(ours - paper) <= FIXED_TOL, f"Table 1 '{k}': {ours:.4f} m/s, paper {paper} +- {FIXED_TOL}")
            else:
                st.check(
                    ours >= paper - OPTIMISED_SLACK,
                    f"Table 1 '{k}': {ours:.4f} m/s < paper {paper} - {OPTIMISED_SLACK}",
                )
        rows.append(Table1Row(k, paper, ours, ours - paper, fuel[k]))
    res = Reproduce(
        **st.status(),
        rows=tuple(rows),
        optimisations=optim,
        params={c: [float(x) for x in p] for c, p in params.items()},
    )
    atomic_write_text(out / "table1.md", res.table_md + "\n")
    write_json(out / "table1.json", {"scenario": sc.to_dict(), "rows": res.to_json()["table"], "optimisations": optim})
    return res


def figures(out: Path, sc: Scenario, runs: dict, speeds: dict[str, float]) -> None:
    """Figs. 1-3 of the paper (space-time diagrams of its rows) and the FS optimum's time series."""
    for name, row, title in (
        ("fig1_no_control", "no control", "Fig. 1: no control"),
        ("fig2_fs_default", "FS default", "Fig. 2: FS, default parameters"),
        ("fig3_fs_optimised", "FS optimised", "Fig. 3: FS, optimised parameters"),
    ):
        r = runs[row]
        plots.spacetime(
            out / f"{name}.png", r.ring_x, r.v, sc.length, r.av_idx, f"{title} ({speeds[row]:.2f} m/s)", dt=sc.dt
        )
    r = runs["FS optimised"]
    plots.timeseries(out / "fs_optimised_timeseries.png", r.v, r.gaps, sc.dt, list(r.av_idx), "paper: FS optimised")


STAGE = StageSpec("reproduce", tasks={"reproduce": (stage_reproduce, ())})
