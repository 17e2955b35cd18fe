"""Stage 3a: the parameters optimised on `paper` (forward Euler) deployed in SUMO on the paper ring."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import jobs
from ..io import atomic_write_text
from .config import OPTIMISED, PipelineConfig
from .reproduce import Reproduce
from .stage import Checks, Row, StageResult, StageSpec, md_table


@dataclass(frozen=True)
class Transfer(StageResult):
    rows: tuple[Row, ...]
    transfer: dict  # controller -> its validation record

    HEADER = (
        "controller",
        "internal, forward Euler [m/s]",
        "SUMO [m/s]",
        "SUMO min speed [m/s]",
        "SUMO speed std per vehicle [m/s]",
        "collisions",
    )

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, self.rows)

    def to_json(self) -> dict:
        return {**self.status_json(), "transfer_md": self.table_md, "transfer": self.transfer}


def stage_transfer(cfg: PipelineConfig, out: Path, reproduce: Reproduce) -> Transfer:
    from ..sumo import netgen

    st = Checks("transfer `paper`-optimised parameters to SUMO")
    paper_params = reproduce.params
    sc = cfg.scenario("paper")
    sumo_dir = out / "sumo" / sc.name
    netgen.write_scenario_files(sc, out / "sumo", sc.name)
    results = {}
    for c, p in [("none", np.zeros(0))] + [(c, np.asarray(paper_params[c])) for c in OPTIMISED if c in paper_params]:
        res = jobs.validate_scenario(sc, c, p, out, figures=c == "fs", stem=f"transfer_{c}_", sumo_dir=sumo_dir)
        st.check(res.safe, f"paper in SUMO, {c}: " + "; ".join(res.failures))
        results[c] = res.to_json()
    rows = [
        (
            c,
            f"{r['internal']['mean_speed']:.4f}",
            f"{r['sumo']['mean_speed']:.4f}",
            f"{r['sumo']['min_speed']:.2f}",
            f"{r['sumo']['per_vehicle_speed_std_mean']:.3f}",
            r["collisions"],
        )
        for c, r in results.items()
        if r["internal"] is not None
    ]
    t = Transfer(
        **st.status(),
        rows=tuple(rows),
        transfer={c: {k: v for k, v in r.items() if k != "table_md"} for c, r in results.items()},
    )
    atomic_write_text(out / "transfer.md", t.table_md + "\n")
    return t


STAGE = StageSpec("transfer", tasks={"transfer": (stage_transfer, ("reproduce",))})
