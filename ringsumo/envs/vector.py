"""RingVecEnv: N rings of one scenario as a gymnasium.vector.VectorEnv, all stepped by one compiled call
(ringsumo.envs._kernels.env_step, each ring's step ringsumo.kernels.commanded_ring; from PARALLEL_MIN_RINGS
rings on, blocks of rings share the cores by threads calling the same kernel).

Autoreset is gymnasium's default, NEXT_STEP: the step after a ring's episode ended resets that ring (a new
warm-up seed from its own generator, that warm-up's end state) and returns its first observation, reward 0,
neither terminated nor truncated; the action given for it is ignored. ``reset(seed=s)`` seeds ring i with
s + i. ``reset(options={"reset_mask": mask})`` (gymnasium's partial reset, as its SyncVectorEnv takes it)
starts over only the rings where the boolean (num_envs,) mask is True, now, and leaves the others' episodes
alone: what a library with its own autoreset (stable-baselines3: ringsumo.envs.sb3) calls."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..errors import ConfigError
from . import render
from ._rings import EnvConfig, RingBatch, check_action


class RingVecEnv(VectorEnv):
    """``num_envs`` independent episodes of :class:`ringsumo.envs.RingEnv` (the same options), batched."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        scenario: Any = "sumo-twin",
        num_envs: int = 1,
        render_mode: str | None = None,
        parallel: bool | None = None,
        **options: Any,
    ):
        """``options``: RingEnv's (:meth:`ringsumo.envs.EnvConfig.make`). ``parallel``: share the rings among the
        cores (None: from ringsumo.envs._rings.PARALLEL_MIN_RINGS rings on); the results are the same to the bit
        either way."""
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ConfigError("num_envs", f"must be an integer >= 1 (got {num_envs!r})")
        if render_mode is not None and render_mode != "rgb_array":
            raise ConfigError("render_mode", "must be rgb_array or None")
        self.config = cfg = EnvConfig.make(scenario, **options)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.scenario.dt)}
        self.single_action_space = spaces.Box(cfg.accel_low, cfg.accel_high, shape=(cfg.n_avs,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(cfg.obs_size,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._batch = RingBatch(cfg, self.num_envs, parallel)
        self._rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_envs)]
        self._needs_reset = np.ones(self.num_envs, bool)  # ended last step: reset at this one (NEXT_STEP)
        self._started = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Every ring starts a new episode, or, with ``options={"reset_mask": mask}``, the rings where mask is
        True (the others go on). ``seed``: one int (ring i gets seed + i) or one per ring (None: the ring's
        generator goes on; a fresh one at the first reset). Returns every ring's observations and infos."""
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be one int or {self.num_envs} of them, got {len(seeds)}")
        mask = np.ones(self.num_envs, bool)
        if options:
            unknown = set(options) - {"reset_mask"}
            if unknown:
                raise ValueError(f"options takes reset_mask only, got {', '.join(sorted(map(str, unknown)))}")
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must be a boolean numpy array of shape ({self.num_envs},)")
            if not self._started and not mask.all():
                raise ValueError("options['reset_mask']: the first reset starts every ring (the mask must be all True)")
        rows = np.flatnonzero(mask)
        for i in rows:
            s = seeds[i]
            if s is not None or not self._started:
                self._rngs[i], _ = seeding.np_random(s)
        self._batch.start_many(rows, [self._rngs[i] for i in rows])
        self._needs_reset[mask] = False
        self._started = True
        return self._batch.observe(), self._infos()

    def step(self, actions):
        if not self._started:
            raise gym.error.ResetNeeded("RingVecEnv: call reset() before step()")
        cfg = self.config
        u = check_action(actions, cfg.n_avs, cfg.accel_low, cfg.accel_high, batch=self.num_envs)
        # the rings that start over are stepped too (one call steps all) and then overwritten; from step 0, so that
        # a road's leader profile is read within its length
        self._batch.t[self._needs_reset] = 0
        b = self._batch
        b.step(u)
        reward, terminated, truncated = b.r.copy(), b.term.copy(), b.trunc.copy()
        fresh = self._needs_reset.copy()
        rows = np.flatnonzero(fresh)
        if rows.size:  # NEXT_STEP autoreset: these rings start over instead, all in one call
            self._batch.start_many(rows, [self._rngs[i] for i in rows])
        reward[fresh], terminated[fresh], truncated[fresh] = 0.0, False, False
        self._needs_reset = terminated | truncated
        return self._batch.observe(), reward, terminated, truncated, self._infos()

    def _infos(self) -> dict:
        b = self._batch
        return {
            "step": b.t.copy(),
            "mean_speed": b.stats[:, 0].copy(),  # [m/s] each ring's, this state
            "min_gap": b.stats[:, 1].copy(),  # [m]
            "loss": b.stats[:, 2].copy(),  # the paper's loss of states 0 .. t
            "warmup_seed": b.warmup_seed.copy(),  # the warm-up each ring's episode started from
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(render.ring_frame(self._batch, i) for i in range(self.num_envs))
