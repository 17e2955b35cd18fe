"""``backend="sumo"``: RingEnv stepped by SUMO (libsumo) through the coupling `ringsumo validate` uses
(ringsumo.sumo.runner.SumoRing): at reset the perturbed scenario's files are written, SUMO's humans drive the
warm-up, the AVs are placed on SUMO's own state and handed over; each step commands them the speed the flavour's
step gives for the action (SumoRing.command, the controllers' path) and SUMO moves everyone.

Observations and rewards come from SUMO's own positions and speeds, through the same gaps
(RingSystem.gaps on lane positions, what SUMO's getLeader reports) and the same reward code as the internal
backend (ringsumo.envs._rings.RingBatch): on a twin scenario of a sumo flavour the two backends give the same
observations and rewards to the bit (tests/test_envs_sumo.py)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..ring import place_avs
from ..sumo import netgen
from ..sumo.runner import SumoRing, _Recorder
from ..sumo.validate import MATCHING_FLAVOURS
from ._rings import EnvConfig, RingBatch, perturbed


class SumoEpisode:
    """One SUMO session per episode, for a RingBatch of one ring."""

    def __init__(self, cfg: EnvConfig, batch: RingBatch):
        sc = cfg.scenario
        if sc.flavour not in MATCHING_FLAVOURS:
            raise ConfigError(
                "scenario.flavour", f"backend sumo needs one of {', '.join(MATCHING_FLAVOURS)} (got {sc.flavour!r})"
            )
        if sc.sumo.lanes > 1:
            raise ConfigError("scenario.sumo.lanes", "backend sumo drives a one-lane ring or road (got several lanes)")
        self.cfg, self.batch = cfg, batch
        self.dir = Path(tempfile.mkdtemp(prefix="ringsumo-env-"))
        self.ring: SumoRing | None = None
        self.rec: _Recorder | None = None
        self._av_ids: list[str] = []
        self._row = np.zeros(1, np.int64)

    def start(self, rng: np.random.Generator) -> None:
        self._end_session()
        sc = perturbed(self.cfg.scenario, rng)
        netgen.write_scenario_files(sc, self.dir, subdir="episode")
        ring = SumoRing(sc, self.dir / "episode")
        ring.__enter__()
        self.ring = ring
        w = sc.warmup_steps
        self.rec = rec = _Recorder(ring, w + sc.horizon_steps)
        ring.insert(rec)
        ring.drive(rec, 0, w)  # the humans alone (a road's leader on its profile)
        av = place_avs(sc, rec.V[w])
        ring.hand_over(av)
        self._av_ids = [ring.ids[int(i)] for i in av]
        self._t = w
        self.batch.set_state(0, rec.X[w], rec.V[w], av)

    def step(self, u) -> None:
        """One SUMO step under the AVs' commands u (1, k) [m/s^2], accounted as RingBatch.step accounts its own."""
        ring, rec, b = self.ring, self.rec, self.batch
        assert ring is not None and rec is not None
        t = self._t
        ring.lead(b.system, rec.V, t)
        ring.command(b.system, self._av_ids, rec.V[t, b.av[0]], u[0])
        ring.advance(rec, t)
        self._t = t + 1
        b.x[0], b.v[0] = rec.X[t + 1], rec.V[t + 1]
        b.G[0] = b.system.gaps(b.x[0])
        b.t[0] += 1
        b.account(self._row)

    def _end_session(self) -> None:
        if self.ring is not None:
            ring, self.ring = self.ring, None
            ring.__exit__(None, None, None)

    def close(self) -> None:
        self._end_session()
        shutil.rmtree(self.dir, ignore_errors=True)
