"""PPO in plain PyTorch on ringsumo's own vector environment (no stable-baselines3): one readable loop.

    python examples/ppo_torch.py [--steps 100000] [--num-envs 16] [--horizon 1000] [--seed 0]

The environment is ``make_vec`` on ``sumo-twin`` (41 cars, one AV; local observation, the default
desired-velocity reward with its headway term and collision penalty). The policy is a Gaussian over the AV's
acceleration [m/s^2] whose mean a small tanh network gives; the sampled action is clipped to the action space
for the environment, and its log-probability taken before the clip (the usual continuous-action PPO).

The one thing the loop must know about the vector environment is its autoreset, gymnasium's NEXT_STEP: the
step after a ring's episode ended only resets that ring (the action is ignored, reward 0), so that step is
left out of the update; and the observation returned with ``truncated`` is still the episode's own last one,
so a truncated episode bootstraps its value from it, a terminated one (a collision) from 0.

Needs torch (``pip install torch --index-url https://download.pytorch.org/whl/cpu`` on a machine without a
GPU). Not a study: the hyperparameters are PPO's common defaults, untuned (docs/results/rl.md).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

import ringsumo
from ringsumo.envs import make_vec


class ActorCritic(nn.Module):
    """A policy network (the Gaussian's mean; one learnt log standard deviation per action) and a value network."""

    def __init__(self, obs_size: int, act_size: int, hidden: int = 64):
        super().__init__()

        def mlp(out: int) -> nn.Sequential:
            return nn.Sequential(
                nn.Linear(obs_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, out)
            )

        self.mean, self.value = mlp(act_size), mlp(1)
        self.log_std = nn.Parameter(torch.zeros(act_size))

    def dist(self, obs: torch.Tensor) -> Normal:
        return Normal(self.mean(obs), self.log_std.exp())


@dataclass
class Config:
    total_steps: int = 100_000  # environment steps (rings x vector steps)
    num_envs: int = 16
    n_steps: int = 128  # vector steps per rollout
    epochs: int = 4
    minibatch: int = 256
    gamma: float = 0.99
    lam: float = 0.95  # GAE's lambda
    clip: float = 0.2
    lr: float = 3e-4
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    seed: int = 0


@dataclass
class Result:
    model: ActorCritic
    env_steps: int = 0
    trained_steps: int = 0  # the steps the update used: env_steps less the autoreset steps
    episode_returns: list[float] = field(default_factory=list)
    collisions: int = 0  # episodes that ended terminated


def train(scenario, cfg: Config, log=print) -> Result:
    torch.manual_seed(cfg.seed)
    vec = make_vec(scenario, num_envs=cfg.num_envs, parallel=False)
    space = vec.single_action_space
    low, high = space.low, space.high
    N, T, k = cfg.num_envs, cfg.n_steps, space.shape[0]
    model = ActorCritic(vec.single_observation_space.shape[0], k)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, eps=1e-5)
    out = Result(model)

    obs, _ = vec.reset(seed=cfg.seed)
    resetting = np.zeros(N, bool)  # the next step of these rings is NEXT_STEP's reset step
    episode_return = np.zeros(N)
    iterations = max(1, cfg.total_steps // (N * T))
    t_start = time.perf_counter()
    for it in range(iterations):
        O = torch.zeros((T, N, obs.shape[1]))
        U, logp = torch.zeros((T, N, k)), torch.zeros((T, N))
        V, R = torch.zeros((T, N)), torch.zeros((T, N))
        term, done, valid = torch.zeros((T, N)), torch.zeros((T, N)), torch.zeros((T, N), dtype=torch.bool)
        for t in range(T):
            o = torch.as_tensor(obs)
            with torch.no_grad():
                d = model.dist(o)
                u = d.sample()
                O[t], U[t], logp[t], V[t] = o, u, d.log_prob(u).sum(-1), model.value(o)[:, 0]
            obs, r, te, tr, _ = vec.step(np.clip(u.numpy(), low, high))
            valid[t] = torch.as_tensor(~resetting)
            R[t], term[t], done[t] = torch.as_tensor(r), torch.as_tensor(te), torch.as_tensor(te | tr)
            episode_return += np.where(resetting, 0.0, r)
            for i in np.flatnonzero(te | tr):
                out.episode_returns.append(float(episode_return[i]))
                out.collisions += int(te[i])
                episode_return[i] = 0.0
            resetting = te | tr
        out.env_steps += N * T

        # GAE over the rollout: V[t + 1] is the value of the observation step t returned (for a ring whose episode
        # ended at t, its last one: the truncation's bootstrap; a termination takes 0)
        with torch.no_grad():
            v_next = model.value(torch.as_tensor(obs))[:, 0]
        adv, gae = torch.zeros((T, N)), torch.zeros(N)
        for t in reversed(range(T)):
            nxt = v_next if t == T - 1 else V[t + 1]
            delta = R[t] + cfg.gamma * nxt * (1.0 - term[t]) - V[t]
            gae = delta + cfg.gamma * cfg.lam * (1.0 - done[t]) * gae
            adv[t] = gae
        ret = adv + V

        keep = valid.reshape(-1)  # the reset steps carry no transition of the policy's
        b_obs, b_u, b_logp = O.reshape(T * N, -1)[keep], U.reshape(T * N, k)[keep], logp.reshape(-1)[keep]
        b_adv, b_ret = adv.reshape(-1)[keep], ret.reshape(-1)[keep]
        out.trained_steps += int(keep.sum())
        for _ in range(cfg.epochs):
            for idx in torch.randperm(b_obs.shape[0]).split(cfg.minibatch):
                d = model.dist(b_obs[idx])
                ratio = (d.log_prob(b_u[idx]).sum(-1) - b_logp[idx]).exp()
                a = b_adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8) if a.numel() > 1 else a
                pg = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                vf = (model.value(b_obs[idx])[:, 0] - b_ret[idx]).pow(2).mean()
                loss = pg + cfg.vf_coef * vf - cfg.ent_coef * d.entropy().sum(-1).mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
                opt.step()
        recent = out.episode_returns[-20:]
        log(
            f"iteration {it + 1}/{iterations}: {out.env_steps} env steps, "
            f"{out.env_steps / (time.perf_counter() - t_start):,.0f} steps/s, episodes {len(out.episode_returns)} "
            f"(collisions {out.collisions}), mean return of the last {len(recent)} "
            f"{np.mean(recent) if recent else float('nan'):.2f}"
        )
    vec.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=Config.total_steps, help="environment steps")
    ap.add_argument("--num-envs", type=int, default=Config.num_envs)
    ap.add_argument("--horizon", type=int, default=1000, help="episode length [steps]")
    ap.add_argument("--seed", type=int, default=Config.seed)
    a = ap.parse_args()
    torch.set_num_threads(1)  # a small network: more threads wait on each other
    sc = ringsumo.load_scenario("sumo-twin", horizon_steps=a.horizon)
    result = train(sc, Config(total_steps=a.steps, num_envs=a.num_envs, seed=a.seed))
    print(f"{result.env_steps} env steps, {len(result.episode_returns)} episodes, {result.collisions} collisions")


if __name__ == "__main__":
    main()
