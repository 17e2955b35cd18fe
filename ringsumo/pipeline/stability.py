"""Linear stability of the paper ring's uniform flow (ringsumo.linear_stability), for the report's section 6."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from .. import plots
from ..io import atomic_write_text
from ..scenario import FLAVOURS
from .config import OPTIMISED, SENSITIVITY_DT, PipelineConfig
from .report import stability_section
from .stage import Row, StageResult, StageSpec, md_table, status


@dataclass(frozen=True)
class Stability(StageResult):
    controllers: dict  # controller -> its analysis (ringsumo.linear_stability), or why it was refused
    rows: tuple[Row, ...]
    integrator: tuple[dict, ...]  # no control under each flavour and step

    HEADER = ("controller", "equilibrium [m/s]", "AV gap [m]", "verdict", "growth [1/s]", "waves", "ODE growth [1/s]")

    @property
    def table_md(self) -> str:
        return md_table(self.HEADER, self.rows)

    @property
    def integrator_md(self) -> str:
        by = {(i["flavour"], i["dt"]): i["growth_rate_per_s"] for i in self.integrator}
        return md_table(
            ["flavour"] + [f"dt {dt:g} s" for dt in SENSITIVITY_DT],
            [(f, *(f"{by[f, dt]:+.3e}" for dt in SENSITIVITY_DT)) for f in FLAVOURS],
        )

    def to_json(self) -> dict:
        return {
            **self.status_json(),
            "controllers": self.controllers,
            "integrator": list(self.integrator),
            "stability_md": self.table_md,
            "integrator_md": self.integrator_md,
            "report_md": "\n".join(stability_section(self)),
        }


def _analyse(sc, c: str, p, out: Path) -> tuple[dict, Row]:
    """One controller's record and row: analysed, or refused where it has no uniform flow."""
    from .. import linear_stability
    from ..errors import ConfigError

    try:
        r = linear_stability.analyse(sc, c, p)
    except ConfigError as e:  # no uniform flow under this controller: a finding for the table
        return {"refused": str(e)}, (c, "-", "-", "no equilibrium", "-", "-", "-")
    if c == "none":
        plots.eigenvalues(
            out / "stability_eigenvalues.png", r.eigenvalues, r.least_stable_eigenvalue, "paper, no control"
        )
    row = (
        "no control" if c == "none" else f"{c} optimised",
        f"{r.equilibrium.speed_mps:.4f}",
        " ".join(f"{g:.3f}" for g in r.equilibrium.av_gap_m) or "-",
        "stable" if r.stable else "unstable",
        f"{r.growth_rate_per_s:+.3e}",
        str(r.wave_number),
        f"{r.continuous_growth_rate_per_s:+.3e}",
    )
    return r.to_json(), row


def _integrator(sc) -> list[dict]:
    from .. import linear_stability

    out = []
    for flavour in FLAVOURS:
        for dt in SENSITIVITY_DT:
            r = linear_stability.analyse(sc.replace(flavour=flavour, dt=dt, stale_initial_headway=False), "none")
            out.append(
                {
                    "flavour": flavour,
                    "dt": dt,
                    "stable": r.stable,
                    "growth_rate_per_s": r.growth_rate_per_s,
                    "continuous_growth_rate_per_s": r.continuous_growth_rate_per_s,
                    "wave_number": r.wave_number,
                }
            )
    return out


def stage_stability(cfg: PipelineConfig, out: Path, params: Mapping[str, Sequence[float]]) -> Stability:
    """No control and each controller optimised on the paper ring (``params``: the reproduce stage's), and no
    control under each flavour and step of the sensitivity stage (what the integrator does to the growth of a
    small perturbation). Instant: no run."""
    t0 = time.perf_counter()
    sc = cfg.scenario("paper")
    controllers: dict = {}
    rows = []
    for c, p in [("none", None)] + [(c, params[c]) for c in OPTIMISED if c in params]:
        controllers[c], row = _analyse(sc, c, p, out)
        rows.append(row)
    integrator = tuple(_integrator(sc))
    res = Stability(
        **status(wall_s=time.perf_counter() - t0), controllers=controllers, rows=tuple(rows), integrator=integrator
    )
    atomic_write_text(out / "stability.md", res.table_md + "\n\n" + res.integrator_md + "\n")
    return res


def stability_task(cfg: PipelineConfig, out: Path, reproduced) -> Stability:
    """The stage as a task of the pool, on Table 1's optima (the reproduce stage's result). A task rather than
    the parent's work at the end: from an empty numba cache its partials' kernels compile (some 3 s), which the
    parent would do while both workers sat idle."""
    return stage_stability(cfg, out, reproduced.params)


STAGE = StageSpec("stability", tasks={"stability": (stability_task, ("reproduce",))}, judged=False)
