"""stable-baselines3 on the environments (ringsumo.envs.sb3): a PPO policy of the mlp's shape converted to mlp
weights computes the mlp's acceleration and drives the same run in the simulator; other shapes are refused;
the VecEnv adapter of the compiled vector env steps as SB3's own DummyVecEnv of RingEnvs and PPO trains on it."""

import pytest

pytest.importorskip("stable_baselines3")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from conftest import run_doc_example  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor  # noqa: E402

from ringsumo.envs import RingEnv, make_vec  # noqa: E402
from ringsumo.envs._rings import EnvConfig, warmup_scenario  # noqa: E402
from ringsumo.envs.sb3 import (  # noqa: E402
    LOCAL_TO_MLP,
    RAW_ACTION_BOUND,
    SB3VecEnv,
    TanhAccel,
    mlp_controller,
    mlp_weights_from_sb3,
)
from ringsumo.models import mlp  # noqa: E402
from ringsumo.ring import Horizon, RingSystem, place_avs, resolve_params, warmup_rollout  # noqa: E402
from ringsumo.scenario import load_scenario  # noqa: E402

SHORT = dict(warmup_steps=2000, horizon_steps=120)
# small networks: one thread each (with the suite's workers on every core, torch's threads waiting on each other
# made PPO.learn some 10 times slower, measured)
torch.set_num_threads(1)


def short(**kw):
    return load_scenario("sumo-twin").replace(**{**SHORT, **kw})


def ppo(env, pi=(8,), activation=torch.nn.Tanh, **kw):
    kwargs = dict(net_arch=dict(pi=list(pi), vf=[16]), activation_fn=activation)
    return PPO("MlpPolicy", env, policy_kwargs=kwargs, device="cpu", seed=0, **kw)


def randomise(model, std=1.0, seed=0):
    """Weights of order 1 (SB3 initialises the action layer at 0.01 scale: every action would be near 0)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * std)
        model.policy.action_net.bias.zero_()  # (centred: the output spans its range rather than one bound)


def policy_accel(model, obs):
    """The policy's deterministic action as the AV's acceleration [m/s^2] (TanhAccel's map)."""
    u, _ = model.predict(obs, deterministic=True)
    return mlp.A_MAX * np.tanh(u.astype(float)[..., 0])


@pytest.mark.parametrize("hidden", [8, 5])
def test_converted_weights_compute_the_policys_acceleration(hidden):
    sc = short()
    model = ppo(TanhAccel(RingEnv(sc)), pi=(hidden,))
    randomise(model)
    w = mlp_weights_from_sb3(model, sc)
    assert w.shape == (mlp.n_params(hidden),) and mlp_controller(w) == ("mlp" if hidden == 8 else f"mlp-{hidden}")
    cfg = EnvConfig.make(sc)
    rng = np.random.default_rng(1)
    n = 2000
    gap, v, vl = rng.uniform(0, 60, n), rng.uniform(0, 30, n), rng.uniform(0, 30, n)  # [m], [m/s], [m/s]
    obs = np.column_stack([v / cfg.v_scale, gap / cfg.gap_scale, vl / cfg.v_scale]).astype(np.float32)
    # the quantities the float32 observations stand for, so that only torch's float32 arithmetic differs
    v32, gap32, vl32 = (
        obs[:, c].astype(float) * s for c, s in ((0, cfg.v_scale), (1, cfg.gap_scale), (2, cfg.v_scale))
    )
    want = np.array([mlp.accel(g, s, sl, w) for g, s, sl in zip(gap32, v32, vl32, strict=True)])
    got = policy_accel(model, obs)
    assert np.ptp(want) > 3.0  # the draws span the output's range, not one saturated corner
    assert np.max(np.abs(got - want)) < 2e-6  # (measured 1.5e-6 m/s^2 at H = 8: torch float32)


def policy_from_mlp(model, w, sc):
    """Set a PPO policy of the mlp's shape to the mlp weights w (the inverse of the conversion: the start of a
    network that drives, for the run below)."""
    cfg = EnvConfig.make(sc)
    H = mlp.hidden_of(w.size)
    W1, b1, w2, b2 = w[: 3 * H].reshape(H, 3), w[3 * H : 4 * H], w[4 * H : 5 * H], w[5 * H :]
    obs_scale = (cfg.gap_scale, cfg.v_scale, cfg.v_scale)  # of mlp inputs gap, v, vl
    mlp_scale = (mlp.GAP_SCALE, mlp.SPEED_SCALE, mlp.SPEED_SCALE)
    W = np.zeros((H, 3))
    for k in range(3):
        W[:, LOCAL_TO_MLP[k]] = W1[:, k] * obs_scale[k] / mlp_scale[k]
    first, out = model.policy.mlp_extractor.policy_net[0], model.policy.action_net
    with torch.no_grad():
        first.weight.copy_(torch.tensor(W))
        first.bias.copy_(torch.tensor(b1))
        out.weight.copy_(torch.tensor(w2[None, :]))
        out.bias.copy_(torch.tensor(b2))


def test_the_converted_policy_drives_the_same_run_in_the_simulator():
    """The policy in the environment (float32 observations and network) against the simulator's own mlp run
    with the converted weights, from the state reset drew: the same run over the 120 steps to 1e-4 m and m/s
    (measured: 2.6e-6 m, 6e-7 m/s; the float32 observations and network's 1e-7 relative rounding, integrated)."""
    sc = short()
    env = TanhAccel(RingEnv(sc))
    model = ppo(env)
    start = np.array(mlp.start_weights(8))
    start = start + np.random.default_rng(2).normal(0, 0.05, start.size)  # not exactly the default network
    policy_from_mlp(model, start, sc)
    w = mlp_weights_from_sb3(model, sc)
    np.testing.assert_allclose(w, start, rtol=1e-6, atol=1e-7)  # (float32 weights)
    seed = 7
    obs, info = env.reset(seed=seed)
    psc = warmup_scenario(sc, info["warmup_seed"])  # what reset drew
    x0, v0 = warmup_rollout(psc, record=False)
    av = place_avs(psc, v0)
    assert list(av) == list(info["av_indices"])
    X, V = Horizon(RingSystem.from_scenario(psc, "mlp", av), x0, v0, psc.horizon_steps, t0=psc.warmup_steps).rollout(
        resolve_params(psc, "mlp", w)
    )
    b = env.unwrapped._batch
    Xe, Ve = [b.x[0].copy()], [b.v[0].copy()]
    for _ in range(psc.horizon_steps):
        u, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, _ = env.step(u)
        Xe.append(b.x[0].copy())
        Ve.append(b.v[0].copy())
    assert trunc and not term  # the network drove the horizon
    assert np.ptp(np.array(Ve)[:, av[0]]) > 1.0  # and the AV's speed changed: a run worth comparing
    dx = np.max(np.abs(np.array(Xe) - X))
    dv = np.max(np.abs(np.array(Ve) - V))
    assert dx < 1e-4 and dv < 1e-4, (dx, dv)


def test_other_shapes_are_refused():
    sc = short()
    env = TanhAccel(RingEnv(sc))
    for kw in ({"pi": (8, 8)}, {"activation": torch.nn.ReLU}):
        with pytest.raises(ValueError, match=r"Linear\(3, H\) -> Tanh -> Linear\(H, 1\)") as e:
            mlp_weights_from_sb3(ppo(env, **kw), sc)
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="Linear\\(3, H\\).*got Linear -> Tanh -> Linear \\(82 -> 8"):
        mlp_weights_from_sb3(ppo(TanhAccel(RingEnv(sc, obs="global"))), sc)  # the whole ring's observation
    with pytest.raises(ValueError, match="actor-critic"):
        mlp_weights_from_sb3(object(), sc)
    two = short(n_av=2, av_placement="even")
    with pytest.raises(ValueError, match="2 AVs"):
        mlp_weights_from_sb3(ppo(env), two)


def test_tanh_wrapper_passes_sb3s_env_checker():
    env = TanhAccel(RingEnv(short()))
    with pytest.warns(UserWarning, match="symmetric and normalized"):  # the box is +-10, not +-1: see RAW_ACTION_BOUND
        check_env(env, warn=True)
    assert env.action_space.high[0] == RAW_ACTION_BOUND
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([RAW_ACTION_BOUND], np.float32))
    assert env.unwrapped._batch.v[0, env.unwrapped._batch.av[0, 0]] > 0  # drives
    with pytest.raises(ValueError, match="NaN"):  # NaN still refused, by the environment
        env.step(np.array([np.nan], np.float32))


def test_vec_adapter_steps_as_sb3s_dummy_vec_env():
    """SB3VecEnv(make_vec) against SB3's DummyVecEnv of TanhAccel(RingEnv)s: the same observations, rewards,
    dones and infos over truncations (horizon 30) and collisions (ring 0 at full throttle), same-step reset."""
    sc = short(horizon_steps=30)
    N = 3
    vec = SB3VecEnv(make_vec(sc, num_envs=N))
    ref = DummyVecEnv([lambda: TanhAccel(RingEnv(sc)) for _ in range(N)])
    assert vec.action_space == ref.action_space and vec.observation_space == ref.observation_space
    for e in (vec, ref):
        e.seed(11)
    o, oref = vec.reset(), ref.reset()
    assert np.array_equal(o, oref)
    rng = np.random.default_rng(5)
    ends = {"terminal": 0, "truncated": 0}
    for _ in range(70):
        a = rng.uniform(-2, 2, (N, 1)).astype(np.float32)
        a[0] = RAW_ACTION_BOUND  # into the leader: a collision every few steps
        o, r, d, infos = vec.step(a)
        oref, rref, dref, iref = ref.step(a)
        assert np.array_equal(o, oref) and np.array_equal(r, rref) and np.array_equal(d, dref)
        assert r.dtype == rref.dtype
        for i, (got, want) in enumerate(zip(infos, iref, strict=True)):
            assert got.keys() == want.keys()
            for k in want:  # (the vector env sums the info's loss by einsum, RingEnv by @: rounding apart)
                if k == "loss":
                    assert got[k] == pytest.approx(want[k], rel=1e-12), i
                else:
                    assert np.array_equal(got[k], want[k]), (i, k)
            if d[i]:
                ends["truncated" if got["TimeLimit.truncated"] else "terminal"] += 1
    assert ends["terminal"] >= 3 and ends["truncated"] >= 2 * (N - 1)
    assert vec.get_attr("num_envs", [0, 2]) == [N, N] and vec.env_is_wrapped(DummyVecEnv) == [False] * N


def test_vec_adapter_renders_and_reseeds():
    sc = short(horizon_steps=30)
    vec = SB3VecEnv(make_vec(sc, num_envs=2, render_mode="rgb_array"))
    vec.seed(3)
    o1 = vec.reset()
    frame = vec.render()
    assert frame is not None and frame.ndim == 3 and frame.shape[2] == 3
    vec.seed(3)
    assert np.array_equal(vec.reset(), o1)
    assert not np.array_equal(o1[0], o1[1])  # ring i seeded with 3 + i


def test_ppo_learns_on_the_vec_adapter():
    sc = short(horizon_steps=60)
    env = VecCheckNan(VecMonitor(SB3VecEnv(make_vec(sc, num_envs=4, reward="desired-velocity"))), raise_exception=True)
    model = ppo(env, n_steps=64, batch_size=64, n_epochs=2)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    assert any(not torch.equal(a, p) for a, p in zip(before, model.policy.parameters(), strict=True))
    assert len(model.ep_info_buffer) >= 4  # whole episodes ended (60 steps) and were reset in the same step
    w = mlp_weights_from_sb3(model, sc)
    assert np.all(np.isfinite(w)) and w.size == mlp.n_params(8)


def test_readme_sb3_example_runs():
    """The reinforcement-learning guide's stable-baselines3 example (docs/guide/rl.md), executed as it stands."""
    namespace = run_doc_example("ringsumo.envs.sb3", "docs/guide/rl.md")
    assert namespace["model"].num_timesteps >= 1024 and namespace["w"].shape == (mlp.n_params(8),)
