"""The reinforcement-learning baseline against the adjoint on `sumo-twin` (41 cars, one AV), each result
validated in SUMO: for each seed

- PPO (stable-baselines3, CPU) trained on the compiled vector environment (ringsumo.envs.make_vec through
  ringsumo.envs.sb3.SB3VecEnv, --num-envs rings stepped by one call), the policy the mlp's shape (one hidden
  layer of 8 tanh units, the output 3 tanh(.) m/s^2 by TanhAccel), every environment option at its default:
  the desired-velocity reward with its headway term and collision penalty, episodes of the scenario's
  horizon, each from one of the bank of 64 warm-ups (--train-horizon shortens them); then its deterministic
  network converted to mlp weights (mlp_weights_from_sb3), so the same network runs in both simulators. Its
  training throughput is measured: env steps a second over the whole of ``learn``, and where the wall time
  went (the vector environment's steps and resets, timed by a wrapper; the policy's forward passes and the
  rollout buffer; PPO's updates);
- FollowerStopper optimised by the adjoint (ringsumo.optimize: the global search, CMA-ES then L-BFGS-B);
- the mlp optimised by the adjoint in the same way (all 41 weights);

each then run by ringsumo.validate on the full sumo-twin scenario (its fixed perturbation, 5,000-step
horizon) in the internal simulator and in SUMO; PPO's network also inside the safety layer (safety = true, an
evaluation only: it was trained without it). Writes OUT/results.json (every run) and OUT/table.md (mean and
min-max over the seeds, then every seed's row), prints the tables; --readme FILE replaces them between FILE's
<!-- rl-study --> and <!-- /rl-study --> markers.

    pip install "ringsumo[rl]"
    python examples/rl_vs_adjoint.py [--seeds 0,1,2] [--ppo-steps 1000000] [--num-envs 64] [--budget 6000]

The table of docs/results/rl.md is its output (--readme docs/results/rl.md writes it there; its wall time is
stated there).

PPO is trained on the desired-velocity reward (the environments' default), not the loss reward: the loss's
per-step reward is about -(the vehicles' summed mean speed), some -500 a step, and an episode ending in a
collision stops it, so for PPO (whose value of a terminal state is 0) a crash pays; the desired-velocity reward
is in [0, 1] a step less the headway term, -100 on a collision (ringsumo.envs._rings). The adjoint minimises the
paper's loss over the horizon.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

import ringsumo
from ringsumo.envs import make_vec
from ringsumo.envs.sb3 import SB3VecEnv, mlp_controller, mlp_weights_from_sb3
from ringsumo.models import mlp

SCENARIO = "sumo-twin"
HIDDEN = 8  # the policy's hidden units: the mlp controller's default


class TimedVecEnv(VecEnvWrapper):
    """The wrapped VecEnv as it is, its calls timed: ``env_s`` the seconds spent in its reset, step_async and
    step_wait (the vector environment and SB3VecEnv's adapter: the actions' tanh, the infos, the same-step
    resets), ``vec_s`` those of them inside the RingVecEnv's own step and reset (the compiled step, the
    warm-up bank's resets)."""

    def __init__(self, venv: SB3VecEnv):
        super().__init__(venv)
        self.env_s = self.vec_s = 0.0
        vec = venv.vec
        for name in ("step", "reset"):  # (instance attributes: the RingVecEnv itself is unchanged)
            setattr(vec, name, self._clocked(getattr(vec, name)))

    def _clocked(self, f):
        def call(*args, **kwargs):
            t = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                self.vec_s += time.perf_counter() - t

        return call

    def reset(self):
        t = time.perf_counter()
        obs = self.venv.reset()
        self.env_s += time.perf_counter() - t
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        t = time.perf_counter()
        self.venv.step_async(actions)
        self.env_s += time.perf_counter() - t

    def step_wait(self):
        t = time.perf_counter()
        out = self.venv.step_wait()
        self.env_s += time.perf_counter() - t
        return out


class RolloutClock(BaseCallback):
    """The wall time of PPO's rollouts (collect_rollouts, from on_rollout_start to on_rollout_end) and of the
    environment inside them; the rest of ``learn`` is PPO's updates (train) and its bookkeeping."""

    def __init__(self, env: TimedVecEnv):
        super().__init__()
        self.env = env
        self.rollout_s = self.env_in_rollouts_s = 0.0
        self._t = self._e = 0.0

    def _on_rollout_start(self) -> None:
        self._t, self._e = time.perf_counter(), self.env.env_s

    def _on_rollout_end(self) -> None:
        self.rollout_s += time.perf_counter() - self._t
        self.env_in_rollouts_s += self.env.env_s - self._e

    def _on_step(self) -> bool:
        return True


def train_ppo(sc_train, seed: int, steps: int, num_envs: int) -> dict:
    """PPO on num_envs rings of sc_train, every environment option at its default; the trained network as mlp
    weights, wall time, steps and where the wall time went."""
    torch.set_num_threads(1)  # an 8-unit network: threads cost more than they share
    # serial: the thread pool of parallel=True (its default from 64 rings) is slower on cores other work shares
    vec = make_vec(sc_train, num_envs=num_envs, parallel=False)
    timed = TimedVecEnv(SB3VecEnv(vec))
    env = VecMonitor(timed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=256,  # per ring: 256 x num_envs steps a rollout
        batch_size=256,
        n_epochs=10,
        gamma=0.995,  # a 200-step (50 s) horizon: the wave crosses the AV in about a minute
        gae_lambda=0.95,
        learning_rate=3e-4,
        policy_kwargs=dict(net_arch=dict(pi=[HIDDEN], vf=[64, 64]), activation_fn=torch.nn.Tanh),
        device="cpu",
        seed=seed,
        verbose=0,
    )
    clock = RolloutClock(timed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=clock)
    wall = time.perf_counter() - t0
    ep = [float(e["r"]) for e in model.ep_info_buffer]
    n = int(model.num_timesteps)
    policy_s = clock.rollout_s - clock.env_in_rollouts_s  # forward passes, the rollout buffer, VecMonitor
    update_s = wall - clock.rollout_s - (timed.env_s - clock.env_in_rollouts_s)  # (less the first reset)
    return {
        "params": mlp_weights_from_sb3(model, sc_train),
        "wall_s": wall,
        "env_steps": n,
        "num_envs": num_envs,
        "warmup_seeds": vec.config.warmup_seeds,  # the bank the resets drew from
        "env_steps_per_s": n / wall,
        "env_s": timed.env_s,  # RingVecEnv and SB3VecEnv's adapter
        "vec_env_s": timed.vec_s,  # RingVecEnv's own step and reset
        "rollout_s": clock.rollout_s,
        "policy_s": policy_s,
        "update_s": update_s,
        "env_share": timed.env_s / wall,
        "policy_share": policy_s / wall,
        "update_share": update_s / wall,
        "env_only_steps_per_s": n / timed.env_s,  # the rate were the policy free
        "last_episodes": len(ep),  # (SB3 keeps the last 100 episodes' returns)
        "last_episode_returns_mean": float(np.mean(ep)) if ep else None,
    }


def adjoint(sc, controller: str, seed: int, budget: int) -> dict:
    o = ringsumo.optimize(sc, controller, method="global", budget=budget, seed=seed)
    return {"params": np.asarray(o.x, float), "wall_s": float(o.wall_s), "rollouts": int(o.nfev), "loss": o.fun}


def av_gaps(V, G, av) -> dict:
    """The AVs' least gap to their leader [m] over the states given (<= 0: the AV ran into its leader) and least
    time headway gap / speed [s] over the states where they move with a gap > 0 (None: there are none)."""
    v, g = np.asarray(V)[:, av], np.asarray(G)[:, av]
    ok = (v > 0) & (g > 0)
    return {"av_min_gap": float(g.min()), "av_min_headway_s": float((g[ok] / v[ok]).min()) if ok.any() else None}


def prefixed(prefix: str, d: dict) -> dict:
    return {prefix + k: x for k, x in d.items()}


def validated(sc, controller: str, params) -> dict:
    """The full scenario in both simulators (one SUMO run: the twin's SUMO draws no random number)."""
    v = ringsumo.validate(sc, controller, params=params, seeds=0)
    if not v.compared:  # SUMO stopped (its error in failures): the internal run's numbers only
        r = ringsumo.simulate(sc, controller, params)
        return {
            "failures": v.failures,
            "safe": False,
            "sumo_mean_speed": None,
            "internal_mean_speed": r.mean_speed,
            "internal_min_gap": r.min_gap,
            "internal_collisions": int(r.collisions),
            **(prefixed("internal_", av_gaps(r.v, r.gaps, r.av_idx)) if controller != "none" else {}),
        }
    traj = v.trajectories
    assert traj is not None and v.internal is not None and v.sumo is not None
    w = traj.warmup_steps  # the horizon's states
    has_av = controller != "none"
    return {
        "internal_mean_speed": v.internal["mean_speed"],
        "internal_min_gap": v.internal["min_gap"],
        "internal_collisions": int(v.internal["collisions"]["count"]),
        **(prefixed("internal_", av_gaps(traj.internal[1][w:], traj.internal[2][w:], traj.av_idx)) if has_av else {}),
        "sumo_mean_speed": v.sumo["mean_speed"],
        "sumo_min_gap": v.sumo["min_gap"],
        **(prefixed("sumo_", av_gaps(traj.sumo[1][w:], traj.sumo[2][w:], traj.sumo_av_idx)) if has_av else {}),
        "collisions": v.collisions,
        "safe": v.safe,
        "agree": v.agree,
        "max_position_diff_m": v.max_position_diff_m,
        "safety_layer": v.safety,
        "failures": v.failures,
    }


def spread(xs, fmt: str) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    lo, hi, mean = min(xs), max(xs), sum(xs) / len(xs)
    return format(mean, fmt) if lo == hi else f"{format(mean, fmt)} ({format(lo, fmt)} .. {format(hi, fmt)})"


LABELS = {
    "ppo": f"PPO, mlp shape (pi=[{HIDDEN}], tanh)",
    "ppo_safety": "PPO's network inside the safety layer (evaluated only)",
    "fs": "FollowerStopper, adjoint (global search + L-BFGS-B)",
    "mlp": "mlp, adjoint (global search + L-BFGS-B)",
}


def crashed(r: dict) -> bool:
    """A collision (or any other failure) in SUMO, or SUMO stopped."""
    return bool(r.get("collisions")) or not r.get("safe", False)


def used(key: str, rs: list, a) -> str:
    if key == "ppo":
        return f"{spread([r['env_steps'] for r in rs], ',.0f')} env steps ({a.train_horizon}-step episodes)"
    if key == "ppo_safety":
        return "PPO's weights"
    return f"{spread([r['rollouts'] for r in rs], ',.0f')} rollouts of {a.horizon} steps"


def table(runs: dict, none: dict, seeds, a) -> str:
    v0 = none["sumo_mean_speed"]
    rows = [
        "| method | SUMO mean speed [m/s] | gain over no control in SUMO [m/s] | internal [m/s] | runs with a "
        "collision: SUMO / internal | SUMO min gap [m] | AV's min time headway in SUMO (gap > 0) [s] | wall time to "
        "train [s] | used |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| no control | {v0:.4f} | - | {none['internal_mean_speed']:.4f} | {none['collisions']} / "
        f"{none['internal_collisions']} | {none['sumo_min_gap']:.2f} | - | - | - |",
    ]
    for key, label in LABELS.items():
        rs = [runs[s][key] for s in seeds]
        speeds = [r["sumo_mean_speed"] for r in rs]
        wall = "-" if key == "ppo_safety" else spread([r["wall_s"] for r in rs], ".0f")
        rows.append(
            f"| {label} | {spread(speeds, '.3f')} | {spread([s - v0 for s in speeds if s is not None], '+.3f')} | "
            f"{spread([r.get('internal_mean_speed') for r in rs], '.3f')} | "
            f"{sum(map(crashed, rs))} / {sum(1 for r in rs if r.get('internal_collisions'))} of {len(rs)} | "
            f"{spread([r.get('sumo_min_gap') for r in rs], '.2f')} | "
            f"{spread([r.get('sumo_av_min_headway_s') for r in rs], '.2f')} | {wall} | {used(key, rs, a)} |"
        )
    return "\n".join(rows)


def num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def seed_table(runs: dict, none: dict, seeds) -> str:
    """Every seed's runs: what each did in SUMO and internally."""
    v0 = none["sumo_mean_speed"]
    rows = [
        "| seed | method | SUMO mean speed [m/s] | gain in SUMO [m/s] | collisions in SUMO | internal mean speed "
        "[m/s] | internal colliding states | min gap SUMO / internal [m] | AV's own min gap SUMO / internal [m] | "
        "AV's min time headway SUMO / internal [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in seeds:
        for key, label in LABELS.items():
            r = runs[s][key]
            sumo = r["sumo_mean_speed"]
            if sumo is None:
                sumo_collisions = "SUMO stopped: " + "; ".join(r["failures"])
            else:
                sumo_collisions = str(r.get("collisions") or 0)
            rows.append(
                f"| {s} | {label} | {num(sumo, '.3f')} | {num(None if sumo is None else sumo - v0, '+.3f')} | "
                f"{sumo_collisions} | {num(r.get('internal_mean_speed'), '.3f')} | {r.get('internal_collisions')} | "
                f"{num(r.get('sumo_min_gap'), '.2f')} / {num(r.get('internal_min_gap'), '.2f')} | "
                f"{num(r.get('sumo_av_min_gap'), '.2f')} / {num(r.get('internal_av_min_gap'), '.2f')} | "
                f"{num(r.get('sumo_av_min_headway_s'), '.2f')} / {num(r.get('internal_av_min_headway_s'), '.2f')} |"
            )
    return "\n".join(rows)


def throughput_table(runs: dict, seeds) -> str:
    """PPO's training: its rate and where its wall time went, seed by seed."""
    rows = [
        "| seed | env steps | wall [s] | env steps/s | environment (of it RingVecEnv) | policy forward + rollout "
        "buffer | PPO's updates | env steps/s of the environment alone | mean return, last 100 episodes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in seeds:
        r = runs[s]["ppo"]
        rows.append(
            f"| {s} | {r['env_steps']:,} | {r['wall_s']:.0f} | {r['env_steps_per_s']:,.0f} | "
            f"{r['env_share']:.0%} ({r['vec_env_s'] / r['wall_s']:.0%}) | {r['policy_share']:.0%} | "
            f"{r['update_share']:.0%} | {r['env_only_steps_per_s']:,.0f} | "
            f"{num(r['last_episode_returns_mean'], '.1f')} |"
        )
    return "\n".join(rows)


def write_readme(path: Path, md: str) -> None:
    text = path.read_text()
    start, end = "<!-- rl-study -->", "<!-- /rl-study -->"
    i, j = text.index(start) + len(start), text.index(end)
    path.write_text(text[:i] + "\n" + md + "\n" + text[j:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated: PPO's seed, the global search's seed")
    ap.add_argument("--ppo-steps", type=int, default=1_000_000, help="PPO's environment steps per seed")
    ap.add_argument(
        "--train-horizon", type=int, default=None, help="PPO's episode length [steps of 0.25 s] (default the horizon)"
    )
    ap.add_argument(
        "--num-envs",
        type=int,
        default=64,
        help="rings stepped together for PPO (one policy call and one compiled step for all; 64 x n_steps 256: "
        "rollouts of 16,384 steps, 62 updates in 1M steps)",
    )
    ap.add_argument("--budget", type=int, default=6000, help="the global search's rollouts (optimize's default)")
    ap.add_argument("--horizon", type=int, default=None, help="the validation's horizon (default sumo-twin's)")
    ap.add_argument("--warmup", type=int, default=None, help="the warm-up steps (default sumo-twin's)")
    ap.add_argument("--out", default="runs/rl-study")
    ap.add_argument("--readme", default=None, help="write the table between this file's rl-study markers")
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(",")]
    over = {k: v for k, v in (("horizon_steps", a.horizon), ("warmup_steps", a.warmup)) if v is not None}
    sc = ringsumo.load_scenario(SCENARIO, **over)
    a.horizon = sc.horizon_steps
    a.train_horizon = a.train_horizon or sc.horizon_steps
    sc_train = sc.replace(horizon_steps=a.train_horizon)
    sc_safe = sc.replace(safety=True)  # PPO's network inside the safety layer
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python examples/rl_vs_adjoint.py " + shlex.join(sys.argv[1:] if argv is None else argv)
    print(command, flush=True)

    t_all = time.perf_counter()
    none = validated(sc, "none", None)
    runs: dict = {}
    for s in seeds:
        ppo = train_ppo(sc_train, s, a.ppo_steps, a.num_envs)
        mlp.save(out / f"ppo_seed{s}.npz", ppo["params"])  # (validate --params-from takes it)
        print(
            f"seed {s} ppo: {ppo['env_steps']:,} env steps in {ppo['wall_s']:.0f} s, {ppo['env_steps_per_s']:,.0f}/s; "
            f"environment {ppo['env_share']:.0%}, policy {ppo['policy_share']:.0%}, updates {ppo['update_share']:.0%}",
            flush=True,
        )
        ctrl = mlp_controller(ppo["params"])
        ppo.update(validated(sc, ctrl, ppo["params"]))
        guarded = validated(sc_safe, ctrl, ppo["params"])
        fs = adjoint(sc, "fs", s, a.budget)
        fs.update(validated(sc, "fs", fs["params"]))
        net = adjoint(sc, "mlp", s, a.budget)
        net.update(validated(sc, "mlp", net["params"]))
        runs[s] = {"ppo": ppo, "ppo_safety": guarded, "fs": fs, "mlp": net}
        for key, r in runs[s].items():
            print(
                f"seed {s} {key}: SUMO {r['sumo_mean_speed']} m/s, collisions {r.get('collisions')}, internal "
                f"{r['internal_mean_speed']:.3f} m/s with {r['internal_collisions']} colliding states, train "
                f"{r.get('wall_s', 0):.0f} s",
                flush=True,
            )
    total = time.perf_counter() - t_all

    md = table(runs, none, seeds, a)
    bank = runs[seeds[0]]["ppo"]["warmup_seeds"]
    md += (
        f"\n\n{len(seeds)} seeds ({a.seeds}); mean and, in brackets, min .. max. PPO: {a.ppo_steps:,} environment "
        f"steps asked per seed, {a.num_envs} rings, the environments' defaults (episodes of {a.train_horizon:,} steps "
        f"from one of the bank's {bank} warm-ups of {sc.warmup_steps:,} steps); the adjoint: the global search with "
        f"a budget of {a.budget:,} rollouts, then L-BFGS-B, on the {sc.horizon_steps:,}-step horizon. Whole study "
        f"{total / 60:.1f} min on this machine.\n\n"
    )
    md += "Every seed:\n\n" + seed_table(runs, none, seeds) + "\n\n"
    md += (
        "PPO's training, where its wall time went (the environment: SB3VecEnv's calls, timed by a wrapper; of it "
        "RingVecEnv's own step and reset; the policy: the rest of the rollouts; the updates: the rest of `learn`):"
        "\n\n" + throughput_table(runs, seeds) + f"\n\n`{command}`"
    )
    (out / "table.md").write_text(md + "\n")

    def plain(r):
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}

    record = {
        "command": command,
        "scenario": SCENARIO,
        "horizon_steps": sc.horizon_steps,
        "train_horizon_steps": a.train_horizon,
        "none": none,
        "runs": {str(s): {k: plain(r) for k, r in rs.items()} for s, rs in runs.items()},
        "total_wall_s": total,
    }
    (out / "results.json").write_text(json.dumps(record, indent=1, default=float))
    print(md)
    if a.readme:
        write_readme(Path(a.readme), md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
