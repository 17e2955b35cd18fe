"""RingParallelEnv: the AVs of one ring as the agents of a pettingzoo.ParallelEnv.

Agent ``av<i>`` is the AV that is vehicle i (the placement does not depend on the seed unless it is
tail-of-jam, which places one AV, or random, drawn from scenario.av_seed). Each agent observes its own speed,
gap and leader speed (RingEnv's local observation, its three entries) and commands its own acceleration; all
share the ring's reward (the AVs cooperate on one reward). The agents leave together when the episode ends.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from ..errors import ConfigError
from ..ring import place_avs
from . import render
from ._rings import EnvConfig, RingBatch, check_action


class RingParallelEnv(ParallelEnv):
    metadata = {"render_modes": ["rgb_array"], "name": "ringsumo_ring_v0", "is_parallelizable": True}

    def __init__(self, scenario: Any = "sumo-twin", render_mode=None, **options: Any):
        """``options``: RingEnv's (:meth:`ringsumo.envs.EnvConfig.make`), the observation local."""
        if options.get("obs", "local") != "local":
            raise ConfigError("obs", "each agent observes its own AV: local only")
        self.config = cfg = EnvConfig.make(scenario, **{**options, "obs": "local"})
        sc = cfg.scenario
        if sc.av_placement == "tail-of-jam":
            raise ConfigError(
                "scenario.av_placement", "tail-of-jam places one AV, chosen by the warm-up: use even, random or indices"
            )
        if render_mode is not None and render_mode != "rgb_array":
            raise ConfigError("render_mode", "must be rgb_array or None")
        self.render_mode = render_mode
        self._av = place_avs(sc, None)
        self.possible_agents = [f"av{int(i)}" for i in self._av]
        self.agents: list[str] = []
        self._batch = RingBatch(cfg, 1)
        self._rng, _ = seeding.np_random(None)
        self._u = np.zeros((1, cfg.n_avs))

    @functools.cache  # noqa: B019  (one space object per agent, as PettingZoo's API test asks; the env lives as long)
    def observation_space(self, agent):
        return spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent):
        return spaces.Box(self.config.accel_low, self.config.accel_high, shape=(1,), dtype=np.float32)

    def _observations(self) -> dict:
        o = self._batch.observe()[0].reshape(-1, 3)
        return {a: o[q].copy() for q, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        if seed is not None or not hasattr(self, "_seeded"):
            self._rng, _ = seeding.np_random(seed)
            self._seeded = True
        self._batch.start(0, self._rng)
        self.agents = list(self.possible_agents)
        return self._observations(), {a: self._batch.info(0) for a in self.agents}

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("RingParallelEnv: call reset() before step(), and again after an episode ends")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions must hold one per agent: missing {', '.join(missing)}")
        u = [np.asarray(actions[a], dtype=float).reshape(-1) for a in self.possible_agents]
        for a, x in zip(self.possible_agents, u, strict=True):
            if x.shape != (1,):
                raise ValueError(f"action of {a} must have shape (1,) (its acceleration [m/s^2]), got {x.shape}")
        cfg = self.config
        self._u[0] = check_action(np.concatenate(u), cfg.n_avs, cfg.accel_low, cfg.accel_high)
        b = self._batch
        b.step(self._u)
        r, term, trunc = b.r, b.term, b.trunc
        obs = self._observations()
        info = self._batch.info(0)
        out = (
            obs,
            {a: float(r[0]) for a in self.agents},
            {a: bool(term[0]) for a in self.agents},
            {a: bool(trunc[0]) for a in self.agents},
            {a: dict(info) for a in self.agents},
        )
        if term[0] or trunc[0]:
            self.agents = []
        return out

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return render.ring_frame(self._batch, 0)

    def state(self) -> np.ndarray:
        """The whole ring (RingEnv's global observation)."""
        b, cfg = self._batch, self.config
        return np.concatenate([b.v[0] / cfg.v_scale, b.G[0] / cfg.gap_scale]).astype(np.float32)
