"""The reinforcement-learning baseline against the adjoint on `sumo-twin` (41 cars, one AV), each result
validated in SUMO: for each seed

- PPO (stable-baselines3, CPU) trained on the compiled vector environment (ringsumo.envs.make_vec through
  ringsumo.envs.sb3.SB3VecEnv), the policy the mlp's shape (one hidden layer of 8 tanh units, the output
  3 tanh(.) m/s^2 by TanhAccel), the environment's default reward (Flow's desired-velocity reward with a
  headway term and a collision penalty), a budget of environment steps on episodes of --train-horizon steps
  after the full warm-up (one of the bank of 64 warm-ups each episode); then its deterministic
  network converted to mlp weights (mlp_weights_from_sb3), so the same network runs in both simulators;
- FollowerStopper optimised by the adjoint (ringsumo.optimize: the global search, CMA-ES then L-BFGS-B);
- the mlp optimised by the adjoint in the same way (all 41 weights);

each then run by ringsumo.validate on the full sumo-twin scenario (its fixed perturbation, 5,000-step
horizon) in the internal simulator and in SUMO. Writes OUT/results.json (every run) and OUT/table.md (mean and
min-max over the seeds), prints the table; --readme FILE replaces the table between FILE's
<!-- rl-study --> and <!-- /rl-study --> markers.

    pip install "ringsumo[rl]"
    python examples/rl_vs_adjoint.py [--seeds 0,1,2] [--ppo-steps 200000] [--train-horizon 1000] [--budget 6000]

At the defaults about 16.5 min on two cores (measured): per seed about 150 s of PPO, 60 s for each
optimisation, a few seconds for each SUMO run. The table of docs/results/rl.md is its output
(--readme docs/results/rl.md writes it there).

PPO is trained on the desired-velocity reward, not the environment's loss reward: the loss's per-step reward is
about -(the vehicles' summed mean speed), some -500 a step, and an episode ending in a collision stops it, so
for PPO (whose value of a terminal state is 0) a crash pays; the desired-velocity reward is in [0, 1] a step
less the headway term, -100 on a collision (ringsumo.envs._rings). The adjoint minimises the paper's loss over
the horizon. (The table of docs/results/rl.md was made before the headway term, the collision penalty and the
warm-up bank: 0 on a collision, a new perturbation each episode.)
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
from stable_baselines3.common.vec_env import VecMonitor

import ringsumo
from ringsumo.envs import make_vec
from ringsumo.envs.sb3 import SB3VecEnv, mlp_controller, mlp_weights_from_sb3
from ringsumo.models import mlp

SCENARIO = "sumo-twin"
HIDDEN = 8  # the policy's hidden units: the mlp controller's default


def train_ppo(sc_train, seed: int, steps: int, num_envs: int) -> dict:
    """PPO on num_envs rings of sc_train; the trained network as mlp weights, wall time and steps."""
    torch.set_num_threads(1)  # an 8-unit network: threads cost more than they share
    env = VecMonitor(SB3VecEnv(make_vec(sc_train, num_envs=num_envs, parallel=False)))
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
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    ep = [float(e["r"]) for e in model.ep_info_buffer]
    return {
        "params": mlp_weights_from_sb3(model, sc_train),
        "wall_s": wall,
        "env_steps": int(model.num_timesteps),
        "last_episode_returns_mean": float(np.mean(ep)) if ep else None,
    }


def adjoint(sc, controller: str, seed: int, budget: int) -> dict:
    o = ringsumo.optimize(sc, controller, method="global", budget=budget, seed=seed)
    return {"params": np.asarray(o.x, float), "wall_s": float(o.wall_s), "rollouts": int(o.nfev), "loss": o.fun}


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
        }
    return {
        "internal_mean_speed": v.internal["mean_speed"],
        "internal_collisions": int(v.internal["collisions"]["count"]),
        "sumo_mean_speed": v.sumo["mean_speed"],
        "sumo_min_gap": v.sumo["min_gap"],
        "collisions": v.collisions,
        "safe": v.safe,
        "agree": v.agree,
        "max_position_diff_m": v.max_position_diff_m,
        "failures": v.failures,
    }


def spread(xs, fmt: str) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    lo, hi, mean = min(xs), max(xs), sum(xs) / len(xs)
    return format(mean, fmt) if lo == hi else f"{format(mean, fmt)} ({format(lo, fmt)} .. {format(hi, fmt)})"


def table(runs: dict, none: dict, seeds, a) -> str:
    v0 = none["sumo_mean_speed"]
    rows = [
        "| method | SUMO mean speed [m/s] | gain over no control in SUMO [m/s] | internal [m/s] | runs with a "
        "collision: SUMO / internal | SUMO min gap [m] | wall time to train [s] | used |",
        "|---|---|---|---|---|---|---|---|",
        f"| no control | {v0:.4f} | - | {none['internal_mean_speed']:.4f} | {none['collisions']} / "
        f"{none['internal_collisions']} | {none['sumo_min_gap']:.2f} | - | - |",
    ]
    labels = {
        "ppo": f"PPO, mlp shape (pi=[{HIDDEN}], tanh)",
        "fs": "FollowerStopper, adjoint (global search + L-BFGS-B)",
        "mlp": "mlp, adjoint (global search + L-BFGS-B)",
    }
    for key, label in labels.items():
        rs = [runs[s][key] for s in seeds]
        speeds = [r["sumo_mean_speed"] for r in rs]
        crashed = sum(1 for r in rs if r.get("collisions") or not r.get("safe", False))
        crashed_internal = sum(1 for r in rs if r.get("internal_collisions"))
        if key == "ppo":
            used = f"{spread([r['env_steps'] for r in rs], ',.0f')} env steps ({a.train_horizon}-step episodes)"
        else:
            used = f"{spread([r['rollouts'] for r in rs], ',.0f')} rollouts of {a.horizon} steps"
        rows.append(
            f"| {label} | {spread(speeds, '.3f')} | {spread([s - v0 for s in speeds if s is not None], '+.3f')} | "
            f"{spread([r.get('internal_mean_speed') for r in rs], '.3f')} | "
            f"{crashed} / {crashed_internal} of {len(rs)} | "
            f"{spread([r.get('sumo_min_gap') for r in rs], '.2f')} | {spread([r['wall_s'] for r in rs], '.0f')} | "
            f"{used} |"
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
    ap.add_argument("--ppo-steps", type=int, default=200_000, help="PPO's environment steps per seed")
    ap.add_argument("--train-horizon", type=int, default=1000, help="PPO's episode length [steps of 0.25 s]")
    ap.add_argument("--num-envs", type=int, default=16, help="rings stepped together for PPO")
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
    sc_train = sc.replace(horizon_steps=a.train_horizon)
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
        ppo.update(validated(sc, mlp_controller(ppo["params"]), ppo["params"]))
        fs = adjoint(sc, "fs", s, a.budget)
        fs.update(validated(sc, "fs", fs["params"]))
        net = adjoint(sc, "mlp", s, a.budget)
        net.update(validated(sc, "mlp", net["params"]))
        runs[s] = {"ppo": ppo, "fs": fs, "mlp": net}
        for key, r in runs[s].items():
            print(
                f"seed {s} {key}: SUMO {r['sumo_mean_speed']} m/s, collisions {r.get('collisions')}, "
                f"train {r['wall_s']:.0f} s",
                flush=True,
            )
    total = time.perf_counter() - t_all

    md = table(runs, none, seeds, a)
    note = (
        f"\n\n{len(seeds)} seeds ({a.seeds}); mean and, in brackets, min .. max. PPO: {a.ppo_steps:,} environment "
        f"steps per seed, {a.num_envs} rings, episodes of {a.train_horizon} steps after the {sc.warmup_steps:,}-step "
        f"warm-up; the adjoint: the global search with a budget of {a.budget:,} rollouts, then L-BFGS-B, on the "
        f"{sc.horizon_steps:,}-step horizon. Whole study {total / 60:.1f} min on this machine.\n\n`{command}`"
    )
    md += note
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
