"""stable-baselines3 on ringsumo's environments, and its policies as ``mlp`` controllers (``pip install
"ringsumo[rl]"``: stable-baselines3 and torch; this module is imported only when used).

- :class:`TanhAccel` (gymnasium.ActionWrapper): the policy's raw action u [-] becomes the AV's acceleration
  ``mlp.A_MAX * tanh(u)`` [m/s^2]. A PPO ``MlpPolicy`` with ``net_arch=dict(pi=[H], vf=[...])`` and
  ``activation_fn=torch.nn.Tanh`` on one AV, ``obs="local"``, then is exactly ringsumo's ``mlp-H`` (``mlp``
  for H = 8) as a function of the AV's gap, speed and leader speed: its deterministic action (the Gaussian's
  mean) is tanh(W o + b) weighted, and the wrapper adds the output's A_MAX tanh.
- :func:`mlp_weights_from_sb3`: that policy's weights as the mlp's parameter vector, so the network trained in
  the environment runs in ``simulate``, ``optimize`` (as a start) and ``validate`` (SUMO).
- :class:`SB3VecEnv`: :func:`ringsumo.envs.make_vec`'s compiled vector environment in SB3's VecEnv API
  (stable-baselines3 takes no gymnasium VectorEnv): same-step autoreset with ``terminal_observation`` and
  ``TimeLimit.truncated`` in the infos, as SB3's DummyVecEnv of :class:`TanhAccel` (RingEnv) gives (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from ..models import mlp
from ._rings import EnvConfig
from .vector import RingVecEnv

# the raw action's box [-]: SB3 clips its actions to the action space (PPO's sampled ones and predict's), and
# a finite box is what it accepts; at |u| = 10 the output is within A_MAX (1 - tanh 10) = 1.2e-8 m/s^2 of its
# bound, so the clip leaves the deterministic action as the mlp computes it, and exploration (PPO's initial
# standard deviation is 1) is not clipped.
RAW_ACTION_BOUND = 10.0
# obs="local" per AV, in this order (ringsumo.envs._kernels): speed / v_scale, gap / gap_scale, leader speed /
# v_scale; mlp's inputs are (gap / GAP_SCALE, v / SPEED_SCALE, vl / SPEED_SCALE). LOCAL_TO_MLP[k] is the
# observation column of mlp input k.
LOCAL_OBS = ("v", "gap", "vl")
MLP_INPUTS = ("gap", "v", "vl")
LOCAL_TO_MLP = tuple(LOCAL_OBS.index(name) for name in MLP_INPUTS)


def raw_action_space(n_avs: int) -> spaces.Box:
    return spaces.Box(-RAW_ACTION_BOUND, RAW_ACTION_BOUND, shape=(n_avs,), dtype=np.float32)


def squash(u) -> np.ndarray:
    """The AV accelerations [m/s^2] of raw actions u [-]: mlp.A_MAX tanh(u), float64 (NaN stays NaN, so the
    environment's action check still refuses it)."""
    return mlp.A_MAX * np.tanh(np.asarray(u, dtype=float))


class TanhAccel(gym.ActionWrapper):
    """A RingEnv (or any environment whose action is the AVs' accelerations [m/s^2]) driven by raw actions u:
    acceleration mlp.A_MAX tanh(u), inside the default action space (-7 .. 3 m/s^2). Its action space is
    the box [-RAW_ACTION_BOUND, RAW_ACTION_BOUND] per AV."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        box = env.action_space
        if not isinstance(box, spaces.Box) or not (np.all(box.low <= -mlp.A_MAX) and np.all(box.high >= mlp.A_MAX)):
            raise ValueError(f"TanhAccel needs a Box action space containing +-{mlp.A_MAX:g} m/s^2 (got {box})")
        self.action_space = raw_action_space(box.shape[0])

    def action(self, action):
        return squash(action)


def _policy_layers(policy, n_inputs: int):
    """The (first Linear, action Linear) of an SB3 actor-critic policy shaped Linear(n_inputs, H) -> Tanh ->
    Linear(H, 1), or one ValueError line naming what differs."""
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    want = (
        f"need an SB3 actor-critic MlpPolicy whose action network is Linear({n_inputs}, H) -> Tanh -> Linear(H, 1) "
        "(PPO/A2C, net_arch=dict(pi=[H], vf=[...]), activation_fn=torch.nn.Tanh, one AV, obs='local')"
    )
    extractor = getattr(policy, "mlp_extractor", None)
    action_net = getattr(policy, "action_net", None)
    pi = getattr(extractor, "policy_net", None)
    features = getattr(policy, "pi_features_extractor", getattr(policy, "features_extractor", None))
    if pi is None or not isinstance(action_net, torch.nn.Linear) or not isinstance(features, FlattenExtractor):
        raise ValueError(f"mlp_weights_from_sb3: {want}; got {type(policy).__name__}")
    layers = list(pi)
    shape = " -> ".join(type(m).__name__ for m in layers) + f" -> {type(action_net).__name__}"
    ok = (
        len(layers) == 2
        and isinstance(layers[0], torch.nn.Linear)
        and isinstance(layers[1], torch.nn.Tanh)
        and layers[0].in_features == n_inputs
        and action_net.in_features == layers[0].out_features
        and action_net.out_features == 1
        and not getattr(policy, "squash_output", False)  # (gSDE's squashing would add its own tanh)
    )
    if not ok:
        dims = (
            f"{layers[0].in_features} -> {layers[0].out_features}, " if isinstance(layers[0], torch.nn.Linear) else ""
        )
        raise ValueError(f"mlp_weights_from_sb3: {want}; got {shape} ({dims}{action_net.out_features} output(s))")
    return layers[0], action_net


def mlp_weights_from_sb3(model, scenario) -> np.ndarray:
    """The ``mlp`` parameter vector (ringsumo.models.mlp's order: W1 row by row (H, 3) over (gap / 20 m, v / 20
    m/s, vl / 20 m/s), b1, w2, b2) of an SB3 policy (``model``: PPO/A2C or its ``.policy``) trained under
    :class:`TanhAccel` on ``scenario``'s environment with ``obs="local"`` and one AV: its deterministic action
    network, so that ``mlp.accel(gap, v, vl, w)`` equals ``A_MAX tanh(policy mean)`` at that AV's observation
    (to torch's float32). The first layer's columns are permuted from the observation's order to the mlp's
    and rescaled from its normalisation (``scenario``'s EnvConfig: v_scale, gap_scale) to the mlp's. Without
    observation normalisation in between (SB3's VecNormalize with norm_obs would change the inputs).
    A policy of another shape: one ValueError line."""
    policy = getattr(model, "policy", model)
    cfg = scenario if isinstance(scenario, EnvConfig) else EnvConfig.make(scenario, obs="local")
    if cfg.n_avs != 1:
        raise ValueError(f"mlp_weights_from_sb3: the mlp drives one AV's policy; the scenario has {cfg.n_avs} AVs")
    first, out = _policy_layers(policy, 3)
    W = first.weight.detach().cpu().double().numpy()  # (H, 3) over the observation's columns
    b = first.bias.detach().cpu().double().numpy()
    obs_scale = {"v": cfg.v_scale, "gap": cfg.gap_scale, "vl": cfg.v_scale}  # observation = quantity / scale
    mlp_scale = {"v": mlp.SPEED_SCALE, "gap": mlp.GAP_SCALE, "vl": mlp.SPEED_SCALE}  # mlp input = quantity / scale
    # W[:, c] * (q / obs_scale) = (W[:, c] * mlp_scale / obs_scale) * (q / mlp_scale)
    W1 = np.column_stack(
        [W[:, LOCAL_TO_MLP[k]] * (mlp_scale[name] / obs_scale[name]) for k, name in enumerate(MLP_INPUTS)]
    )
    w2 = out.weight.detach().cpu().double().numpy()[0]
    b2 = out.bias.detach().cpu().double().numpy()
    return np.concatenate([W1.ravel(), b, w2, b2])


def mlp_controller(weights) -> str:
    """The controller name that takes ``weights``: ``mlp`` for H = mlp.DEFAULT_HIDDEN, else ``mlp-H``."""
    H = mlp.hidden_of(np.asarray(weights).size)
    return "mlp" if H == mlp.DEFAULT_HIDDEN else f"mlp-{H}"


class SB3VecEnv(VecEnv):
    """A :class:`ringsumo.envs.RingVecEnv` (``make_vec(...)``) in stable-baselines3's VecEnv API: ``reset()``
    returns the observations only (seeds from ``seed()``, ring i gets seed + i as in the vector env),
    ``step_async`` / ``step_wait``, and an ended ring starts over in the same step (its last observation in
    ``infos[i]["terminal_observation"]``, ``TimeLimit.truncated`` when the horizon, not a collision, ended it).
    ``tanh_actions`` (default): the actions are raw, as :class:`TanhAccel` takes them; False: accelerations
    [m/s^2] in the vector env's own box. The rings are one compiled object, not separate environments:
    ``get_attr``, ``set_attr`` and ``env_method`` reach the vector env itself (the same value for every index),
    ``env_is_wrapped`` is False, ``render`` tiles the rings' frames (render_mode="rgb_array")."""

    def __init__(self, vec: RingVecEnv, tanh_actions: bool = True):
        if not isinstance(vec, RingVecEnv):
            raise TypeError(f"SB3VecEnv wraps a ringsumo.envs.RingVecEnv (make_vec), got {type(vec).__name__}")
        self.vec, self.tanh_actions = vec, bool(tanh_actions)
        k = vec.config.n_avs
        action_space = raw_action_space(k) if self.tanh_actions else vec.single_action_space
        super().__init__(vec.num_envs, vec.single_observation_space, action_space)
        self._actions = np.zeros((vec.num_envs, k))

    def reset(self):
        # per ring: a seed restarts its generator, None keeps its stream (a fresh one on the first reset)
        obs, info = self.vec.reset(seed=list(self._seeds))
        self._reset_seeds()
        self._reset_options()  # (RingVecEnv takes no options but the reset mask)
        self.reset_infos = self._infos(info)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = squash(actions) if self.tanh_actions else np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.vec.step(self._actions)
        dones = terminated | truncated
        infos = self._infos(info)
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        for i in np.flatnonzero(~dones):
            infos[i]["TimeLimit.truncated"] = False
        if dones.any():
            # SB3 starts an ended episode over in the same step: the vector env's partial reset does now what its
            # NEXT_STEP autoreset would do at the next step (the ring's own generator), so ring i's episodes are
            # the same ones
            obs, info = self.vec.reset(options={"reset_mask": dones})
            for i in np.flatnonzero(dones):
                self.reset_infos[i] = self._infos(info, [int(i)])[0]
        return obs, reward.astype(np.float32), dones, infos

    def _infos(self, info: dict, rows: Sequence[int] | None = None) -> list[dict[str, Any]]:
        rows = range(self.num_envs) if rows is None else rows
        cols = {key: value.tolist() for key, value in info.items()}  # (Python numbers, one conversion a key)
        return [{key: col[i] for key, col in cols.items()} for i in rows]

    def close(self) -> None:
        self.vec.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.vec.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.vec, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.vec, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.vec, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def sb3_vec(scenario: Any = "sumo-twin", num_envs: int = 1, tanh_actions: bool = True, **options: Any) -> SB3VecEnv:
    """``SB3VecEnv(make_vec(scenario, num_envs, **options), tanh_actions)``."""
    return SB3VecEnv(RingVecEnv(scenario, num_envs=num_envs, **options), tanh_actions)
