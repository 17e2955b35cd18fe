"""examples/ppo_torch.py: the plain-PyTorch PPO loop on the native vector environment trains a few thousand
steps, leaves NEXT_STEP's reset steps out of its update and changes the policy."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import ringsumo  # noqa: E402

torch.set_num_threads(1)  # (a small network: see tests/test_sb3.py)


def _example():
    path = Path(__file__).resolve().parents[1] / "examples" / "ppo_torch.py"
    spec = importlib.util.spec_from_file_location("ppo_torch", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # (its dataclasses look their module up there)
    spec.loader.exec_module(module)
    return module


def test_ppo_torch_trains_on_the_vector_env():
    ppo = _example()
    sc = ringsumo.load_scenario("sumo-twin", warmup_steps=2000, horizon_steps=50)
    cfg = ppo.Config(total_steps=4096, num_envs=8, n_steps=64, minibatch=128, epochs=2)
    torch.manual_seed(cfg.seed)
    before = [p.detach().clone() for p in ppo.ActorCritic(3, 1).parameters()]  # what train starts from
    lines = []
    out = ppo.train(sc, cfg, log=lines.append)
    assert out.env_steps == 4096 and len(lines) == 4096 // (8 * 64)
    ended = len(out.episode_returns)
    assert ended >= 8 * (4096 // 8 // 51) - 8  # the 50-step episodes ended and started over
    # every ended episode is followed by one reset step (NEXT_STEP), left out of the update; the rollouts' last
    # endings have theirs in the next rollout or none
    assert out.env_steps - ended <= out.trained_steps < out.env_steps - ended + 8
    assert all(np.isfinite(out.episode_returns))
    after = list(out.model.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))  # the update moved the policy
