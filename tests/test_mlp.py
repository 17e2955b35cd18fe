"""The neural controller ``mlp``: its partials against complex step, the adjoint gradient with respect to every
weight against complex step through the real kernels, the weights' npz round trip, and bad input."""

import numpy as np
import pytest

from ringsumo.errors import ConfigError
from ringsumo.models import mlp
from ringsumo.models.controllers import get_controller
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.loss import objective
from ringsumo.ring import Horizon, RingSystem, rollout, warmup
from ringsumo.scenario import BUILTINS


@pytest.mark.parametrize("hidden", [1, 4])
def test_partials_match_complex_step(hidden):
    rng = np.random.default_rng(3)
    p = rng.normal(0, 0.8, mlp.n_params(hidden))
    h = 1e-30
    pc = p.astype(complex)
    # (rtol 1e-10, not 1e-12: 1 - tanh(z)^2 loses a few digits to cancellation where |z| is large)
    for gap, v, vl in rng.uniform((2.0, 0.0, 0.0), (60.0, 25.0, 25.0), (50, 3)):
        dp = np.empty_like(p)
        a, dg, dv, dvl = mlp.partials(gap, v, vl, p, dp)
        assert a == mlp.accel(gap, v, vl, p) and abs(a) < mlp.A_MAX
        cs = [
            mlp.accel(gap + 1j * h, complex(v), complex(vl), pc).imag / h,
            mlp.accel(complex(gap), v + 1j * h, complex(vl), pc).imag / h,
            mlp.accel(complex(gap), complex(v), vl + 1j * h, pc).imag / h,
        ]
        np.testing.assert_allclose([dg, dv, dvl], cs, rtol=1e-10, atol=1e-15)
        for j in range(p.size):
            q = pc.copy()
            q[j] += 1j * h
            assert dp[j] == pytest.approx(
                mlp.accel(complex(gap), complex(v), complex(vl), q).imag / h, rel=1e-10, abs=1e-15
            )


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
def test_adjoint_gradient_over_all_weights_equals_complex_step(flavour):
    base = BUILTINS["paper"] if flavour == "forward-euler" else BUILTINS["sumo-twin"]
    sc = base.replace(warmup_steps=6000, horizon_steps=150)
    w = warmup(sc)
    name = "mlp-3"
    problem = Horizon(RingSystem.from_scenario(sc, name, w.av_idx), w.x, w.v, sc.horizon_steps)
    p = np.array(get_controller(name).x0) * 1.013
    r = loss_and_grad(problem, p)
    cs = np.empty(p.size)
    for j in range(p.size):
        pc = p.astype(complex)
        pc[j] += 1e-30j
        X, V = rollout(problem, pc)
        cs[j] = objective(V, problem.system.gaps(X)).imag / 1e-30
    X, V = rollout(problem, p)
    assert problem.system.gaps(X).min() > 1.0 and V[-1, w.av_idx[0]] > 5.0  # the start drives, safely
    assert np.all(cs != 0)  # every weight matters
    np.testing.assert_allclose(r.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())


@pytest.mark.parametrize("name", ["paper", "sumo-twin"])
def test_the_default_network_drives_the_full_horizon_safely(name):
    from ringsumo.ring import run

    r = run(BUILTINS[name], "mlp")
    assert r.gaps.min() > 1.0 and r.v[:, r.av_idx[0]].max() > 5.0


def test_npz_round_trip(tmp_path):
    p = np.array(get_controller("mlp").default_params) * 1.1
    path = mlp.save(tmp_path / "w", p)
    assert path.exists()
    assert np.array_equal(mlp.load(path), p)
    with np.load(path) as z:
        assert z["W1"].shape == (mlp.DEFAULT_HIDDEN, 3)


def test_bad_input(tmp_path):
    with pytest.raises(ConfigError, match="controller"):
        get_controller("mlp-0")
    with pytest.raises(ConfigError, match="controller"):
        get_controller("mlp-x")
    assert get_controller("mlp-5").n_params == 26
    np.savez(tmp_path / "bad.npz", W1=np.zeros((2, 4)), b1=np.zeros(2), w2=np.zeros(2), b2=np.zeros(1))
    with pytest.raises(ConfigError, match="params"):
        mlp.load(tmp_path / "bad.npz")
    with pytest.raises(ConfigError, match="params"):
        mlp.load(tmp_path / "missing.npz")


def test_params_from_an_npz(tmp_path):
    from ringsumo.cli.options import params_from_args

    sc = BUILTINS["paper"]
    p = np.array(get_controller("mlp").default_params) * 0.9
    path = mlp.save(tmp_path / "w.npz", p)
    assert np.array_equal(params_from_args(sc, "mlp", None, params_from=str(path)), p)
    with pytest.raises(ConfigError, match="params-from"):
        params_from_args(sc, "mlp-4", None, params_from=str(path))  # 41 weights, mlp-4 takes 21
    with pytest.raises(ConfigError, match="params-from"):
        params_from_args(sc, "fs", None, params_from=str(path))
