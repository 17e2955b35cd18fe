"""Reinforcement-learning environments on ringsumo's compiled core, in Gymnasium's and PettingZoo's conventions.

- :class:`RingEnv` (gymnasium.Env): one ring; ``backend="sumo"`` steps it in SUMO instead;
- :class:`RingVecEnv` (gymnasium.vector.VectorEnv), :func:`make_vec`: N rings in one compiled call, autoreset;
- :class:`RingParallelEnv` (pettingzoo.ParallelEnv): the AVs of one ring as agents.

Registered ids (when this module is imported; ``gymnasium.make("ringsumo.envs:ringsumo/Ring-v0")`` imports it
itself): ``ringsumo/Ring-v0`` (the sumo-twin ring) and ``ringsumo/Road-v0`` (the road), for ``gymnasium.make``
and ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``. Episodes, observations, rewards and
actions are documented in ringsumo.envs._rings.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from ._rings import OBSERVATIONS, REWARDS, EnvConfig
from .parallel import RingParallelEnv
from .ring_env import BACKENDS, RingEnv
from .vector import RingVecEnv

ENV_IDS = {"ringsumo/Ring-v0": "sumo-twin", "ringsumo/Road-v0": "road"}


def make_vec(scenario: Any = "sumo-twin", num_envs: int = 1, **options: Any) -> RingVecEnv:
    """``num_envs`` rings of ``scenario`` stepped together (the options of :class:`RingEnv`, backend aside)."""
    return RingVecEnv(scenario, num_envs=num_envs, **options)


def register_envs() -> None:
    """Register ENV_IDS with gymnasium (once)."""
    for env_id, scenario in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="ringsumo.envs.ring_env:RingEnv",
                vector_entry_point="ringsumo.envs.vector:RingVecEnv",
                kwargs={"scenario": scenario},
            )


register_envs()

__all__ = [
    "BACKENDS",
    "ENV_IDS",
    "OBSERVATIONS",
    "REWARDS",
    "EnvConfig",
    "RingEnv",
    "RingParallelEnv",
    "RingVecEnv",
    "make_vec",
    "register_envs",
]
