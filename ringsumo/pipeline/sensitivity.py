"""Stage 3b: the paper's no-control baseline under each integrator and step."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from ..io import atomic_write_text
from ..ring import run
from ..scenario import FLAVOURS
from .config import PipelineConfig
from .stage import Checks, Row, StageResult, StageSpec, md_table

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Sensitivity(StageResult):
    sensitivity: tuple[dict, ...]  # {flavour, dt, mean_speed, min_speed, speed_std} a run

    HEADER = ("flavour", "dt [s]", "mean speed [m/s]", "min speed [m/s]", "speed std [m/s]")

    @property
    def rows(self) -> tuple[Row, ...]:
        return tuple(
            (s["flavour"], s["dt"], f"{s['mean_speed']:.4f}", f"{s['min_speed']:.3f}", f"{s['speed_std']:.3f}")
            for s in self.sensitivity
        )

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, self.rows)

    def to_json(self) -> dict:
        return {**self.status_json(), "sensitivity_md": self.table_md, "sensitivity": list(self.sensitivity)}


def stage_sensitivity(cfg: PipelineConfig, out: Path) -> Sensitivity:
    """The paper's no-control baseline under each integrator and step, same physical warm-up and horizon."""
    st = Checks("integrator / dt sensitivity of the paper's baseline")
    sc = cfg.scenario("paper")
    sens = []
    for flavour in FLAVOURS:
        for dt in cfg.sensitivity_dts:
            k = 0.25 / dt
            # the havsim first-step quirk exists only in the paper's forward-Euler code
            s2 = sc.replace(
                flavour=flavour,
                dt=dt,
                warmup_steps=int(round(sc.warmup_steps * k)),
                horizon_steps=int(round(sc.horizon_steps * k)),
                stale_initial_headway=sc.stale_initial_headway and flavour == "forward-euler",
            )
            r = run(s2, "none")
            sens.append(
                {
                    "flavour": flavour,
                    "dt": dt,
                    "mean_speed": float(r.v.mean()),
                    "min_speed": float(r.v.min()),
                    "speed_std": float(r.v.std()),
                }
            )
            st.check(r.gaps.min() > 0, f"sensitivity {flavour} dt={dt}: collision (min gap {r.gaps.min():.3f} m)")
            _log.info(f"  sensitivity {flavour:15s} dt={dt:<5g} mean speed {sens[-1]['mean_speed']:.4f} m/s")
    res = Sensitivity(**st.status(), sensitivity=tuple(sens))
    atomic_write_text(out / "sensitivity.md", res.table_md + "\n")
    return res


STAGE = StageSpec("sensitivity", tasks={"sensitivity": (stage_sensitivity, ())})
