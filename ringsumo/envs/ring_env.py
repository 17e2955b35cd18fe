"""RingEnv: one ring (or road) as a gymnasium.Env, stepped by the compiled core or, with backend="sumo", by SUMO
(see ringsumo.envs._rings for the episode, observations and rewards)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..errors import ConfigError
from . import render
from ._rings import EnvConfig, RingBatch, check_action

BACKENDS = ("internal", "sumo")


class RingEnv(gym.Env):
    """A scenario's ring as a reinforcement-learning environment: the action is each AV's acceleration command
    [m/s^2], the observation the AVs' own speed, gap and leader speed (``obs="local"``) or the whole ring
    (``obs="global"``), the reward Flow's desired-velocity reward with a headway term and a collision penalty
    (default) or the paper's loss step by step, negated (``reward="loss"``); an episode is the scenario's
    horizon after a warm-up drawn from a bank of warm-up seeds by the seed of ``reset``.

    ``scenario``: a built-in name, a TOML file or a ringsumo.scenario.Scenario. ``backend="sumo"``: SUMO steps
    the ring (libsumo, through the coupling `ringsumo validate` uses); a sumo flavour gives the same
    observations and rewards to the bit. ``options``: the keywords of :meth:`ringsumo.envs.EnvConfig.make`
    (obs, reward, accel_bounds [m/s^2], target_speed [m/s], headway_min [s], headway_weight,
    collision_penalty, safety, warmup_seeds), each documented there with its unit and default."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self, scenario: Any = "sumo-twin", backend: str = "internal", render_mode: str | None = None, **options: Any
    ):
        self.config = EnvConfig.make(scenario, **options)
        if backend not in BACKENDS:
            raise ConfigError("backend", f"must be one of {', '.join(BACKENDS)} (got {backend!r})")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", f"must be one of {', '.join(self.metadata['render_modes'])} or None")
        self.backend, self.render_mode = backend, render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.scenario.dt)}
        cfg = self.config
        self.action_space = spaces.Box(cfg.accel_low, cfg.accel_high, shape=(cfg.n_avs,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(cfg.obs_size,), dtype=np.float32)
        self._batch = RingBatch(cfg, 1)
        self._sumo = None
        if backend == "sumo":
            from .sumo_backend import SumoEpisode

            self._sumo = SumoEpisode(cfg, self._batch)
        self._needs_reset = True
        self._u = np.zeros((1, cfg.n_avs))

    @property
    def scenario(self):
        return self.config.scenario

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._sumo is not None:
            self._sumo.start(self.np_random)
        else:
            self._batch.start(0, self.np_random)
        self._needs_reset = False
        info = self._batch.info(0)
        info["av_indices"] = self._batch.av[0].copy()  # the vehicles the action drives, in its order
        return self._batch.observe()[0], info

    def step(self, action):
        if self._needs_reset:
            raise gym.error.ResetNeeded("RingEnv: call reset() before step(), and again after an episode ends")
        cfg = self.config
        b = self._batch
        a = action
        if self._sumo is None and type(a) is np.ndarray and a.shape == (cfg.n_avs,) and a.dtype.kind == "f":
            self._u[0] = a  # the usual action: its bounds are checked by the compiled step
        else:
            self._u[0] = check_action(action, cfg.n_avs, cfg.accel_low, cfg.accel_high)
        if self._sumo is not None:
            self._sumo.step(self._u)
        elif not b.step(self._u):  # refused, nothing stepped: say why in Python
            check_action(action, cfg.n_avs, cfg.accel_low, cfg.accel_high)
            raise ValueError(f"action must lie in the action space [{cfg.accel_low:g}, {cfg.accel_high:g}] m/s^2")
        term, trunc = bool(b.term[0]), bool(b.trunc[0])
        self._needs_reset = term or trunc
        return b.obs[0].copy(), float(b.r[0]), term, trunc, b.info(0)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return render.ring_frame(self._batch, 0)

    def close(self):
        if self._sumo is not None:
            self._sumo.close()
        super().close()
