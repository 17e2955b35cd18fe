"""backend="sumo": RingEnv stepped by SUMO gives the sumo-flavour internal environment's observations and
rewards to the bit, over an episode of random actions (real SUMO, libsumo)."""

import numpy as np
import pytest

from ringsumo.envs import RingEnv
from ringsumo.errors import ConfigError
from ringsumo.scenario import load_scenario


@pytest.mark.parametrize(
    "sc, safety",
    [
        (load_scenario("sumo-twin").replace(warmup_steps=2000, horizon_steps=150), False),
        (load_scenario("sumo-twin").replace(warmup_steps=2000, horizon_steps=150), True),
        (load_scenario("road").replace(horizon_steps=150), False),
        pytest.param(  # Krauss's environment kernels are compiled for this case alone: the slow suite's
            load_scenario("sumo-twin", {"sumo": {"human_model": "krauss"}, "warmup_steps": 2000, "horizon_steps": 150}),
            False,
            marks=pytest.mark.slow,
        ),
        (  # humans with a reaction time (deciding every 2 steps): SUMO's and the environment's held accelerations
            load_scenario(
                "sumo-twin",
                {
                    "flavour": "sumo-ballistic",
                    "sumo": {"action_step_length": 0.5},
                    "warmup_steps": 2000,
                    "horizon_steps": 150,
                },
            ),
            False,
        ),
    ],
    ids=["sumo-twin", "sumo-twin-safety", "road", "sumo-twin-krauss", "sumo-twin-action-step"],
)
def test_sumo_backend_equals_the_internal_one_to_the_bit(sc, safety):
    """Three episodes; the third repeats the first's warm-up seed, so SUMO starts it from the state it saved at
    the end of that warm-up (--load-state) instead of driving the warm-up again: the same to the bit too."""
    internal = RingEnv(sc, obs="global", safety=safety)
    sumo = RingEnv(sc, obs="global", backend="sumo", safety=safety)
    try:
        for k, seed in enumerate((1, 2, 1)):  # each episode a new SUMO session
            o1, i1 = internal.reset(seed=seed)
            loaded = i1["warmup_seed"] in sumo._sumo._saved
            assert loaded == (k == 2)
            o2, i2 = sumo.reset(seed=seed)
            assert np.array_equal(o1, o2) and np.array_equal(i1["av_indices"], i2["av_indices"])
            internal.action_space.seed(seed)
            done = False
            steps = 0
            while not done:
                a = internal.action_space.sample()
                o1, r1, te1, tr1, _ = internal.step(a)
                o2, r2, te2, tr2, _ = sumo.step(a)
                assert np.array_equal(o1, o2), f"observations part at step {steps}"
                assert r1 == r2 and te1 == te2 and tr1 == tr2
                # and the full-precision state, not only the float32 observation
                assert np.array_equal(internal._batch.x, sumo._batch.x)
                assert np.array_equal(internal._batch.v, sumo._batch.v)
                done = te1 or tr1
                steps += 1
            # the episode ran to its horizon, or both ended it on the same collision (random throttle)
            assert steps == sc.horizon_steps or (te1 and te2 and steps > 50)
    finally:
        sumo.close()


def test_sumo_backend_needs_a_sumo_flavour():
    with pytest.raises(ConfigError, match="scenario.flavour"):
        RingEnv("paper", backend="sumo")
    with pytest.raises(ConfigError, match="^scenario.cut_ins: backend sumo runs no internal cut-ins"):
        RingEnv(load_scenario("sumo-twin").replace(cut_ins=1), backend="sumo")
