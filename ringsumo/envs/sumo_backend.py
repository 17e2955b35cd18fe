"""``backend="sumo"``: RingEnv stepped by SUMO (libsumo) through the coupling `ringsumo validate` uses
(ringsumo.sumo.runner.SumoRing). A reset draws a warm-up seed as the internal backend does
(ringsumo.envs._rings); the first time the episode's perturbed scenario comes, its files are written, SUMO's
humans drive the warm-up and SUMO's whole state is saved at full precision with its random number generators
(as the replications save it, ringsumo.sumo.replicate); every later reset to that warm-up starts a fresh SUMO
session from the saved state (``--load-state``) instead of driving the warm-up again. The AVs are placed on
SUMO's own state and handed over; each step commands them the speed the flavour's step gives for the action
(SumoRing.command, the controllers' path; capped by the safety layer first when it is on) and SUMO moves
everyone. With SUMO's driver-state device the saved state does not hold the drivers' error processes
(replicate.shares_warmup): every reset drives the warm-up again.

Observations and rewards come from SUMO's own positions and speeds, through the same gaps
(RingSystem.gaps on lane positions, what SUMO's getLeader reports) and the same reward code as the internal
backend (ringsumo.envs._rings.RingBatch): on a twin scenario of a sumo flavour the two backends give the same
observations and rewards to the bit, from a warm-up driven or loaded (tests/test_envs_sumo.py)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..ring import place_avs
from ..sumo import netgen
from ..sumo.replicate import shares_warmup, state_options, warm_up
from ..sumo.runner import Recorder, SumoRing
from ..sumo.validate import MATCHING_FLAVOURS
from . import _kernels
from ._rings import EnvConfig, RingBatch, draw_warmup_seed, warmup_scenario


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
        if sc.cut_ins:  # (SUMO's own cut-ins are its lane changes, on rings of several lanes)
            raise ConfigError(
                "scenario.cut_ins", f"backend sumo runs no internal cut-ins; leave it 0 (got {sc.cut_ins})"
            )
        self.cfg, self.batch = cfg, batch
        self.dir = Path(tempfile.mkdtemp(prefix="ringsumo-env-"))
        self.ring: SumoRing | None = None
        self.rec: Recorder | None = None
        self._av_ids: list[str] = []
        self._row = np.zeros(1, np.int64)
        self._saved: dict[int, Path] = {}  # warm-up seed -> the folder of its files and saved state

    def start(self, rng: np.random.Generator) -> None:
        self._end_session()
        w = draw_warmup_seed(rng, self.cfg.warmup_seeds)
        sc = warmup_scenario(self.cfg.scenario, w)
        folder = self._saved.get(w)
        steps = sc.warmup_steps
        if folder is not None:  # SUMO from the state saved at the end of this warm-up
            ring = SumoRing(sc, folder, options=["--load-state", str(folder / "warmup.xml")])
            ring.__enter__()
            self.ring = ring
            self.rec = rec = Recorder(ring, steps + sc.horizon_steps)
            ring.resume(rec, steps)
        else:
            # a bounded bank: this warm-up may come again, so its state is kept (an unbounded one: rarely)
            save = shares_warmup(sc) and self.cfg.warmup_seeds is not None
            folder = self.dir / (f"w{len(self._saved)}" if save else "episode")
            netgen.write_scenario_files(sc, folder.parent, subdir=folder.name)
            ring = SumoRing(sc, folder, options=state_options() if save else ())
            ring.__enter__()
            self.ring = ring
            self.rec = rec = Recorder(ring, steps + sc.horizon_steps)
            warm_up(ring, rec, steps)  # the humans alone (a road's leader on its profile)
            if save:
                ring.save_state(folder / "warmup.xml")
                self._saved[w] = folder
        av = place_avs(sc, rec.V[steps])
        ring.hand_over(av)
        self._av_ids = [ring.ids[int(i)] for i in av]
        self._t = steps
        self.batch.set_state(0, rec.X[steps], rec.V[steps], av)
        self.batch.warmup_seed[0] = w

    def step(self, u) -> None:
        """One SUMO step under the AVs' commands u (1, k) [m/s^2], accounted as RingBatch.step accounts its own."""
        ring, rec, b = self.ring, self.rec, self.batch
        assert ring is not None and rec is not None
        t = self._t
        ring.lead(b.system, rec.V, t)
        _kernels.safe_commands(self._row, b.v, b.G, b.av, u, b.spec)  # (the internal step's own cap)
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
