"""The reinforcement-learning environments (ringsumo.envs): Gymnasium's and PettingZoo's API checks, the shared
arithmetic with the simulator (an environment driven by a controller's commands is that controller's run, to
the bit), the reward's return against the paper's loss, the vector environment against single ones, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from conftest import run_doc_example
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env

from ringsumo.envs import RingEnv, RingParallelEnv, _rings, make_vec
from ringsumo.envs._rings import WARMUP_SEEDS, draw_warmup_seed, warmup_scenario
from ringsumo.optimizer.loss import loss
from ringsumo.ring import Horizon, RingSystem, place_avs, resolve_params, warmup_rollout
from ringsumo.scenario import load_scenario

SHORT = dict(warmup_steps=2000, horizon_steps=120)  # a wave forms; episodes short enough for the quick suite


def short(name="sumo-twin", **kw):
    return load_scenario(name).replace(**{**SHORT, **kw})


@pytest.mark.parametrize("obs", ["local", "global"])
@pytest.mark.parametrize("reward", ["desired-velocity", "loss"])
def test_check_env_passes(obs, reward):
    env = RingEnv(short(), obs=obs, reward=reward, render_mode="rgb_array")
    check_env(env, skip_render_check=False)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame == (220, 30, 30)).all(axis=2).any()  # the AV is drawn


def test_registered_ids():
    import ringsumo.envs  # noqa: F401  (registers)

    for env_id, n_avs in (("ringsumo/Ring-v0", 1), ("ringsumo/Road-v0", 1)):
        env = gym.make(env_id)
        assert env.action_space.shape == (n_avs,)
        with pytest.raises(gym.error.ResetNeeded):
            env.step(env.action_space.sample())
        check_env(env.unwrapped)
    road = gym.make("ringsumo.envs:ringsumo/Road-v0").unwrapped  # (the module form imports ringsumo.envs)
    assert road.scenario.is_road
    vec = gym.make_vec("ringsumo/Ring-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.num_envs == 2


def _fs_through_env(sc, seed, flavour_check=True):
    """The FollowerStopper's run, once by the simulator and once through RingEnv with its accelerations as the
    commands: (env states, simulator states, env return, simulator loss). With cut-ins, the horizon's are the
    ones the episode drew; humans with an action step hold the warm-up's last accelerations in both."""
    env = RingEnv(sc, accel_bounds=(-50.0, 50.0), obs="global", reward="loss")
    _, info = env.reset(seed=seed)
    w = draw_warmup_seed(seeding.np_random(seed)[0], WARMUP_SEEDS)  # what reset drew
    assert info["warmup_seed"] == w
    psc = warmup_scenario(sc, w)
    XW, VW = warmup_rollout(psc, record=True)
    x0, v0 = XW[-1], VW[-1]
    av = place_avs(psc, v0)
    system = RingSystem.from_scenario(psc, "fs", av)
    p = resolve_params(psc, "fs")
    b = env.unwrapped._batch
    v_prev = VW[-2] if psc.human_model == "idm-action" else None
    events = b.rings.cut_ins[0].copy() if sc.cut_ins else None
    problem = Horizon(system, x0, v0, psc.horizon_steps, t0=psc.warmup_steps, v_prev=v_prev, cut_ins=events)
    X, V = problem.rollout(p)
    Xe, Ve, ret = [b.x[0].copy()], [b.v[0].copy()], 0.0
    n = psc.n_vehicles
    for _ in range(psc.horizon_steps):
        g = b.G[0, av]
        a = system.controller_accel(g, b.v[0, av], b.v[0, (av - 1) % n], p)
        _, r, term, trunc, _ = env.step(a)
        ret += r
        Xe.append(b.x[0].copy())
        Ve.append(b.v[0].copy())
    assert trunc and not term
    return np.array(Xe), np.array(Ve), X, V, ret, loss(problem, p).loss


@pytest.mark.parametrize("name", ["sumo-twin", "paper", "road", "sumo-twin+safety"])
def test_commands_step_like_the_controller_and_the_return_is_minus_the_loss(name):
    """FollowerStopper's accelerations as the commands give its run to the bit; with safety (the scenario's
    field) the environment caps them as the layer caps the controller, so the run inside the layer."""
    base, _, safety = name.partition("+")
    sc = short(base) if base != "road" else load_scenario("road").replace(horizon_steps=200)
    sc = sc.replace(safety=bool(safety))
    Xe, Ve, X, V, ret, F = _fs_through_env(sc, seed=7)
    assert np.array_equal(Xe, X) and np.array_equal(Ve, V)  # the same arithmetic, to the bit
    assert ret == pytest.approx(-F, rel=1e-11, abs=1e-6)  # the return is the paper's loss, negated


ACTION_STEP = {"flavour": "sumo-ballistic", "sumo": {"action_step_length": 0.5}}  # humans deciding every 2 steps


@pytest.mark.parametrize("name", ["sumo-twin", "paper"])
def test_cut_ins_step_like_the_horizons(name):
    """With the scenario's cut_ins each episode draws its own (from its generator, after the warm-up seed):
    FollowerStopper's commands then give the horizon's run under the same events to the bit, the leader's
    jumps included, and the return is the loss's; another seed draws other events, the same seed the same."""
    from ringsumo import cut_ins

    sc = short(name, cut_ins=4, cut_in_gap=6.0, cut_in_gap_sd=0.0)  # (gaps the AV's usually exceeds: they happen)
    Xe, Ve, X, V, ret, F = _fs_through_env(sc, seed=7)
    assert np.array_equal(Xe, X) and np.array_equal(Ve, V)
    assert ret == pytest.approx(-F, rel=1e-11, abs=1e-6)
    env = RingEnv(sc)
    env.reset(seed=7)
    b = env.unwrapped._batch
    events = b.rings.cut_ins[0].copy()
    assert events.shape == (4, 4) and np.all(events[:, 0] >= 1)
    assert np.array_equal(events, b.episode_cut_ins(int(b.cut_in_seed[0])))
    assert (cut_ins.moved(events, V, sc.horizon_steps, b.av[0]) >= 0).any()  # a leader did jump (others: no room)
    env.reset(seed=7)
    assert np.array_equal(b.rings.cut_ins[0], events)
    env.reset(seed=8)
    assert not np.array_equal(b.rings.cut_ins[0][:, 0], events[:, 0])
    # without cut-ins the generator draws what it drew before they existed: the warm-up seed only
    assert RingEnv(short(name)).reset(seed=7)[1]["warmup_seed"] == env.reset(seed=7)[1]["warmup_seed"]


def test_humans_with_an_action_step_step_like_the_horizons():
    """Humans with a reaction time (they decide every 2 steps, holding their accelerations between): the
    environment keeps the held accelerations from step to step and starts from the warm-up's, so that
    FollowerStopper's commands give the horizon's run to the bit."""
    from ringsumo.scenario import BUILTINS, scenario_from_dict

    sc = scenario_from_dict({**ACTION_STEP, **SHORT}, BUILTINS["sumo-twin"])
    assert sc.human_model == "idm-action"
    Xe, Ve, X, V, ret, F = _fs_through_env(sc, seed=3)
    assert np.array_equal(Xe, X) and np.array_equal(Ve, V)
    assert ret == pytest.approx(-F, rel=1e-11, abs=1e-6)
    check_env(RingEnv(sc))


@pytest.mark.parametrize("changes", [{"cut_ins": 2, "cut_in_gap": 6.0}, ACTION_STEP], ids=["cut-ins", "action-step"])
def test_vector_envs_with_cut_ins_or_action_steps_equal_single_envs(changes):
    """Cut-ins drawn ring by ring at every autoreset; humans with an action step, their held accelerations
    ring by ring: make_vec against gymnasium's SyncVectorEnv of RingEnvs over random actions and two
    episodes, to the bit (the two do not combine: ringsumo.scenario refuses it)."""
    from ringsumo.scenario import BUILTINS, scenario_from_dict

    sc = scenario_from_dict({**changes, **SHORT, "horizon_steps": 30}, BUILTINS["sumo-twin"])
    N = 3
    vec = make_vec(sc, num_envs=N)
    ref = gym.vector.SyncVectorEnv([lambda: RingEnv(sc) for _ in range(N)])
    o, _ = vec.reset(seed=4)
    assert np.array_equal(o, ref.reset(seed=4)[0])
    vec.action_space.seed(2)
    for _ in range(65):
        a = vec.action_space.sample()
        got, want = vec.step(a), ref.step(a)
        for g, w in zip(got[:4], want[:4], strict=True):
            assert np.array_equal(g, w)


def test_seed_draws_the_perturbation():
    env = RingEnv(short(), obs="global")
    o1, i1 = env.reset(seed=3)
    o2, _ = env.reset(seed=3)
    o3, i3 = env.reset(seed=4)
    assert i1["warmup_seed"] != i3["warmup_seed"]  # (seeds 3 and 4 draw different warm-ups of the 64)
    assert np.array_equal(o1, o2) and not np.array_equal(o1, o3)
    one = RingEnv(short(), obs="global", warmup_seeds=1)  # a bank of one warm-up: every seed starts there
    assert all(np.array_equal(one.reset(seed=s)[0], one.reset(seed=0)[0]) for s in (1, 2, 3))
    many = RingEnv(short(), warmup_seeds=None)
    assert max(many.reset(seed=s)[1]["warmup_seed"] for s in range(3)) > 2**40  # any 63-bit seed


def _episode(env, seed, steps, action_seed=0):
    """(observations, rewards, verdicts, states x and v) of one episode from reset(seed) under random actions."""
    obs, _ = env.reset(seed=seed)
    b = env.unwrapped._batch
    env.action_space.seed(action_seed)
    out = [obs, b.x[0].copy(), b.v[0].copy()]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        out += [obs, np.float64(r), np.array([term, trunc]), b.x[0].copy(), b.v[0].copy()]
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("name", ["sumo-twin", "road"])
def test_cached_reset_gives_the_full_warmups_episode_to_the_bit(name):
    """The first reset to a warm-up seed runs the warm-up; a later one (another environment, same process)
    copies its end state from the cache: the episodes after both, and after the warm-up run here by hand, are
    the same to the bit (observations, rewards, verdicts, states)."""
    sc = short(name) if name != "road" else load_scenario("road").replace(horizon_steps=150)
    seed = 5
    w = draw_warmup_seed(seeding.np_random(seed)[0], WARMUP_SEEDS)
    psc = warmup_scenario(sc, w)
    _rings._STARTS.pop(_rings.warmup_key(psc), None)  # the first reset below runs the warm-up
    first = _episode(RingEnv(sc), seed, 150)
    assert _rings.warmup_key(psc) in _rings._STARTS
    size = len(_rings._STARTS)
    cached = _episode(RingEnv(sc), seed, 150)
    assert len(_rings._STARTS) == size  # (the second reset ran no warm-up: it added nothing)
    x0, v0 = warmup_rollout(psc, record=False)  # the full warm-up, run here
    assert np.array_equal(first[1], x0) and np.array_equal(first[2], v0)
    assert len(first) == len(cached) > 20
    for a, b in zip(first, cached, strict=True):
        assert np.array_equal(a, b)


def test_collision_terminates_with_the_penalty():
    for reward in ("desired-velocity", "loss"):
        env = RingEnv(short(), accel_bounds=(-7.0, 10.0), reward=reward, collision_penalty=42.0)
        env.reset(seed=0)
        for _ in range(200):  # full throttle into the leader
            _, r, term, trunc, info = env.step(np.array([10.0]))
            if term:
                break
        assert term and not trunc and info["min_gap"] <= 0.0
        if reward == "loss":
            assert r < -1e3  # the loss's own gap penalty
        else:
            assert r == -42.0
        with pytest.raises(gym.error.ResetNeeded):
            env.step(np.array([0.0]))


def test_safety_layer_keeps_full_throttle_from_colliding():
    """Full throttle collides within 200 steps (above); inside the safety layer (safety=True) it drives the
    whole horizon, the layer holding the AV back."""
    env = RingEnv(short(horizon_steps=400), accel_bounds=(-7.0, 10.0), safety=True)
    assert env.scenario.safety
    env.reset(seed=0)
    b = env.unwrapped._batch
    i = b.av[0, 0]
    for _ in range(400):
        v = b.v[0, i]
        _, r, term, trunc, info = env.step(np.array([10.0]))
        assert not term and info["min_gap"] > 0.0
    assert trunc
    assert b.v[0, i] - v < 10.0 * env.scenario.dt  # the last step's acceleration capped below the command


def test_desired_velocity_reward_is_the_documented_formula():
    """r = max(|v*| - |v - v*|, 0) / |v*| - headway_weight * mean over AVs of max(1 - h / headway_min, 0),
    h = gap / speed, computed here from the states the steps reached."""
    sc = short(n_av=2, av_placement="even")
    env = RingEnv(sc, headway_min=3.0, headway_weight=0.5)  # a headway term that bites at this ring's spacing
    env.reset(seed=1)
    b = env.unwrapped._batch
    rng = np.random.default_rng(0)
    terms = []
    for _ in range(60):
        _, r, term, _, _ = env.step(rng.uniform(-1.0, 1.0, 2).astype(np.float32))
        assert not term
        v, g, av = b.v[0], b.G[0], b.av[0]
        vstar = np.full_like(v, sc.equilibrium_speed)
        top = np.linalg.norm(vstar)
        h = g[av] / v[av]
        cost = np.mean(np.maximum(1.0 - h / 3.0, 0.0))
        assert r == pytest.approx(max(top - np.linalg.norm(v - vstar), 0.0) / top - 0.5 * cost, rel=1e-12, abs=1e-15)
        terms.append(cost)
    assert max(terms) > 0.0  # the headway term did cost


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(2), r"shape \(1,\)"),
        (np.array([np.nan]), "NaN"),
        (np.array([3.5]), r"action space \[-7, 3\]"),
        ("fast", "array of shape"),
    ],
)
def test_bad_actions_raise_one_clear_error(action, match):
    env = RingEnv(short())
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)  # (the step that compiles: Python checks the action)
    env.step(np.zeros(1, np.float32))
    with pytest.raises(ValueError, match=match):
        env.step(action)  # (from then on the compiled step checks it, and refuses it without stepping)
    assert env.step(np.zeros(1, np.float32))[4]["step"] == 2  # nothing was stepped by the refused actions


def test_bad_options_name_the_field():
    from ringsumo.errors import ConfigError

    for kw, field in (
        ({"obs": "pixels"}, "obs"),
        ({"reward": "speed"}, "reward"),
        ({"accel_bounds": (1, 2)}, "accel_bounds"),
        ({"backend": "flow"}, "backend"),
        ({"headway_min": -1.0}, "headway_min"),
        ({"headway_weight": float("nan")}, "headway_weight"),
        ({"collision_penalty": "big"}, "collision_penalty"),
        ({"safety": "yes"}, "safety"),
        ({"warmup_seeds": 0}, "warmup_seeds"),
        ({"horizon": 10}, "horizon"),  # not an option: the scenario's horizon_steps is
    ):
        with pytest.raises(ConfigError, match=f"^{field}: ") as e:
            RingEnv(short(), **kw)
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="the options are obs, reward"):
        make_vec(short(), num_envs=2, horizon=10)


def test_vector_env_equals_single_envs_with_autoreset():
    """make_vec against gymnasium's own SyncVectorEnv of RingEnvs, over two episodes of random actions (the
    autoreset in between): the same observations, rewards and verdicts."""
    sc = short(horizon_steps=30)
    N = 3
    vec = make_vec(sc, num_envs=N)
    ref = gym.vector.SyncVectorEnv([lambda: RingEnv(sc) for _ in range(N)])
    o, _ = vec.reset(seed=11)
    oref, _ = ref.reset(seed=11)
    assert np.array_equal(o, oref)
    vec.action_space.seed(5)
    resets = 0
    for _ in range(70):
        a = vec.action_space.sample()
        o, r, te, tr, _ = vec.step(a)
        oref, rref, teref, trref, _ = ref.step(a)
        assert np.array_equal(o, oref) and np.array_equal(r, rref)
        assert np.array_equal(te, teref) and np.array_equal(tr, trref)
        resets += int(tr.sum())
    assert resets == 2 * N


@pytest.mark.parametrize("obs,reward,safety", [("local", "desired-velocity", False), ("global", "loss", True)])
def test_simd_vector_env_equals_single_envs(obs, reward, safety):
    """The paper's rings from ringsumo.soa.SOA_MIN_RINGS on are laid out across rings for SIMD
    (ringsumo.envs._kernels.soa_env_step); single RingEnvs step one ring each, per ring. Over random actions
    that collide (the penalty's branch, autoresets) and the episodes' ends: the same observations, rewards,
    verdicts and infos to the bit, serial and in blocks on the cores."""
    from ringsumo import soa

    sc = short("paper", horizon_steps=60)
    N = soa.SOA_MIN_RINGS + 3
    lo = np.where(np.arange(N) % 2 == 0, 2.0, -7.0)[:, None]  # every other ring's AV at (nearly) full throttle
    opts = dict(obs=obs, reward=reward, safety=safety)
    ref = gym.vector.SyncVectorEnv([lambda: RingEnv(sc, **opts) for _ in range(N)])
    oref, _ = ref.reset(seed=21)
    runs = []
    for parallel in (False, True):
        vec = make_vec(sc, num_envs=N, parallel=parallel, **opts)
        o, _ = vec.reset(seed=21)
        assert np.array_equal(o, oref)
        rng = np.random.default_rng(8)
        runs.append([vec.step(rng.uniform(lo, 3.0, (N, 1)).astype(np.float32)) for _ in range(150)])
    rng = np.random.default_rng(8)
    ends = 0
    for k in range(150):
        want = ref.step(rng.uniform(lo, 3.0, (N, 1)).astype(np.float32))
        for got in (runs[0][k], runs[1][k]):
            for g, w in zip(got[:4], want[:4], strict=True):
                assert np.array_equal(g, w), k
            for key in ("mean_speed", "min_gap", "loss", "step"):
                assert np.array_equal(got[4][key], want[4][key]), (k, key)
        ends += int(want[2].sum() + want[3].sum())
    collisions = sum(int(r[2].sum()) for r in runs[0])
    assert ends >= N
    if not safety:  # collisions, and the penalty's branch ran; the safety layer prevents them
        assert collisions >= 3 and min(np.min(r[4]["min_gap"]) for r in runs[0]) < 0.2
    else:
        assert collisions == 0


def test_partial_reset_equals_gymnasiums_own():
    """reset(options={"reset_mask": m}) against gymnasium's SyncVectorEnv of RingEnvs given the same mask: the
    masked rings start over (their own generators; a seed restarts one), the others go on, to the bit."""
    sc = short(horizon_steps=40)
    N = 3
    vec = make_vec(sc, num_envs=N)
    ref = gym.vector.SyncVectorEnv([lambda: RingEnv(sc) for _ in range(N)])
    vec.reset(seed=2)
    ref.reset(seed=2)
    rng = np.random.default_rng(4)
    for k, mask in enumerate(([True, False, False], [False, True, True], [False, False, True])):
        for _ in range(10):
            a = rng.uniform(-1, 1, (N, 1)).astype(np.float32)
            o, r, _, _, _ = vec.step(a)
            oref, rref, _, _, _ = ref.step(a)
            assert np.array_equal(o, oref) and np.array_equal(r, rref)
        m = np.array(mask)
        before = o.copy()
        seed = [None, 9, None] if k == 1 else None
        o, info = vec.reset(seed=seed, options={"reset_mask": m})
        oref, _ = ref.reset(seed=seed, options={"reset_mask": m})
        assert np.array_equal(o, oref)
        assert np.array_equal(o[~m], before[~m]) and not np.array_equal(o[m], before[m])
        assert np.all(info["step"][m] == 0) and np.all(info["step"][~m] > 0)
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": [True] * N})
    with pytest.raises(ValueError, match="reset_mask only"):
        vec.reset(options={"mask": np.ones(N, bool)})


def test_parallel_vector_env_equals_serial():
    """The vector environment's parallel step (ringsumo.envs._kernels.env_step over blocks of rings, shared among
    the cores by threads: ringsumo._jit.over_rings) gives the serial step's observations, rewards and ends to
    the bit, over random actions."""
    sc = short()
    runs = []
    for parallel in (False, True):
        vec = make_vec(sc, num_envs=8, parallel=parallel)
        obs, _ = vec.reset(seed=3)
        rng = np.random.default_rng(0)
        steps = [obs]
        for _ in range(50):
            obs, r, term, trunc, _ = vec.step(rng.uniform(-3, 2, (8, 1)).astype(np.float32))
            steps += [obs, r, term, trunc]
        runs.append(steps)
        vec.close()
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)
    assert not np.array_equal(runs[0][0][0], runs[0][0][1])  # the rings differ (each its own seed): a real batch


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    sc = short(n_av=3, av_placement="even", horizon_steps=60)
    env = RingParallelEnv(sc)
    parallel_api_test(env, num_cycles=100)
    parallel_seed_test(lambda: RingParallelEnv(sc))
    assert env.possible_agents == ["av0", "av14", "av27"]


def test_pettingzoo_bad_input():
    from ringsumo.errors import ConfigError

    with pytest.raises(ConfigError, match="av_placement"):
        RingParallelEnv(short())
    env = RingParallelEnv(short(n_av=2, av_placement="even"))
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"av0": np.zeros(1)})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        env.step({"av0": np.zeros(1)})


def test_readme_example_runs():
    """The reinforcement-learning guide's example (docs/guide/rl.md), executed as it stands."""
    namespace = run_doc_example("ringsumo.envs", "docs/guide/rl.md")
    assert namespace["obs"].shape == (64, 3) and namespace["agents"].possible_agents == ["av0", "av14", "av27"]
