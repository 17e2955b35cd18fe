"""The ring under the FollowerStopper optimised on sumo-twin as an animated GIF, for the report and the README."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from ..ring import run
from .config import PipelineConfig
from .stage import StageResult, StageSpec, status
from .validate import Validate

_log = logging.getLogger(__name__)

PIPELINE_GIF_FRAMES = 100  # the pipeline's animation: README-sized (150 frames take half as long again)


@dataclass(frozen=True)
class Animation(StageResult):
    gif: str | None  # its file name in the output, none without an FS optimum

    def to_json(self) -> str | None:
        return self.gif


def animate_twin_fs(cfg: PipelineConfig, out: Path, validate: Validate) -> Animation:
    """An animated GIF of the ring under the FollowerStopper optimised on sumo-twin (the validate stage's run,
    recomputed internally: the sumo flavour is SUMO's run to the bit), for the report and the README."""
    import tempfile

    from ..animate import animate_npz
    from ..trajectories import write_npz

    t0 = time.perf_counter()
    sc = cfg.scenario("sumo-twin")
    params = validate.twin_params().get("fs")
    if params is None:
        return Animation(**status(), gif=None)
    r = run(sc, "fs", params)
    with tempfile.TemporaryDirectory() as tmp:
        npz = write_npz(
            Path(tmp) / "trajectories.npz", r.ring_x, r.v, r.gaps, r.av_idx, sc.dt, sc.length, sc.warmup_steps,
            sc.warmup_steps,
        )  # fmt: skip
        every = max(1, -(-sc.horizon_steps // (PIPELINE_GIF_FRAMES - 1)))
        gif = animate_npz(npz, out / "twin_fs.gif", every=every, title="sumo-twin: FS optimised")
    _log.info(f"  twin_fs.gif: {gif['frames']} frames, {gif['bytes'] / 1e6:.2f} MB")
    return Animation(**status(wall_s=time.perf_counter() - t0), gif=Path(gif["path"]).name)


STAGE = StageSpec("animation", tasks={"animate": (animate_twin_fs, ("validate",))}, judged=False)
