"""Cut-ins ahead of the AVs in the internal horizon (ringsumo.cut_ins): drawn once from their seed, applied by
the kernels as a jump of the AV's leader, counted by the loss alike from the kernels and from recorded states,
and differentiated by the adjoint through the jump (checked against the complex step)."""

import numpy as np
import pytest

from ringsumo import cut_ins
from ringsumo.envs import RingEnv
from ringsumo.errors import ConfigError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import check_gradient, loss_and_grad
from ringsumo.optimizer.loss import loss, objective
from ringsumo.ring import horizon_problem
from ringsumo.scenario import BUILTINS, scenario_from_dict


def cutting(base: str = "sumo-twin", **changes):
    """A short horizon with two AVs (one of them vehicle 0 on the paper's ring: its leader is across the seam),
    four cut-ins ahead of each into gaps shorter than SUMO's (so that most find room on a one-lane ring) by
    slower cars, and the loss's step terms on (the moved leader's step has none)."""
    d = {"cut_ins": 4, "warmup_steps": 2000, "horizon_steps": 600, "brake_weight": 1000.0, "energy_weight": 0.01}
    d |= {"cut_in_gap": 8.0, "cut_in_gap_sd": 3.0, "cut_in_dv": -1.0, "cut_in_dv_sd": 1.0}
    d |= {"av_placement": "indices", "av_indices": [0, 20]}
    return scenario_from_dict({**d, **changes}, BUILTINS[base])


def test_the_draws():
    ev = cut_ins.draw(5, 3, 1000, 10.0, 4.0, -1.0, 2.0, seed=7)
    assert ev.shape == (15, 4)
    steps = ev[:, 0]
    assert np.all(np.diff(steps) > 0) and steps.min() >= 1 and steps.max() <= 998  # distinct, sorted, inside
    assert sorted(np.bincount(ev[:, 1].astype(int))) == [5, 5, 5]  # so many ahead of each AV
    assert np.array_equal(ev, cut_ins.draw(5, 3, 1000, 10.0, 4.0, -1.0, 2.0, seed=7))  # common random numbers
    assert not np.array_equal(ev, cut_ins.draw(5, 3, 1000, 10.0, 4.0, -1.0, 2.0, seed=8))
    assert cut_ins.draw(0, 3, 1000, 10.0, 4.0, 0.0, 1.0, 0).shape == (0, 4)
    g = cut_ins.lognormal(np.random.default_rng(0), 10.0, 4.0, 40_000)
    assert abs(g.mean() - 10.0) < 4 * 4.0 / np.sqrt(g.size) and abs(g.std() - 4.0) < 0.1 and g.min() > 0


@pytest.mark.parametrize(("base", "controller"), [("sumo-twin", "fs"), ("paper", "pi")])
def test_the_loss_and_its_adjoint_through_cut_ins(base, controller):
    problem = horizon_problem(cutting(base), controller)
    assert len(problem.cut_ins) == 8
    p = np.array(CONTROLLERS[controller].default_params)
    X, V = problem.rollout(p)
    moved = problem.moved(V)
    hits = [(t, j) for t, j in enumerate(moved) if j >= 0]
    assert hits  # some cut-ins found room
    G = problem.system.gaps(X)
    for t, j in hits:  # the AV behind the moved leader: the drawn gap, the drawn speed difference
        e = int(np.flatnonzero(problem.cut_ins[:, 0] == t)[0])
        i = (j + 1) % problem.system.n
        assert abs(G[t + 1, i] - problem.cut_ins[e, 2]) < 1e-9
        assert V[t + 1, j] == max(V[t + 1, i] + problem.cut_ins[e, 3], 0.0)
    F = loss(problem, p).loss
    assert F == objective(V, G, problem.system, moved)  # the kernels' loss and the recorded states', to the bit
    r = check_gradient(problem, p, "cs")
    assert r.loss == F and r.check.relative_error_norm < 1e-10
    seg = loss_and_grad(problem, p, memory_budget_mb=0.05)
    assert seg.segment_steps < problem.steps and np.array_equal(seg.grad, r.grad)


def test_a_batch_of_rings_runs_the_cut_ins_too():
    """A population on the paper's ring, as large as the SIMD layout takes (ringsumo.soa, which runs no cut-ins:
    before, such a batch silently ran without them): every ring's states and loss are the one ring's."""
    from ringsumo.soa import SOA_MIN_RINGS

    problem = horizon_problem(cutting("paper"), "pi")
    p = np.array(CONTROLLERS["pi"].default_params)
    P = np.tile(p, (SOA_MIN_RINGS, 1))
    _, V1 = problem.rollout(p)
    _, VB = problem.rollout(P)
    assert (problem.moved(V1) >= 0).any()
    assert all(np.array_equal(VB[:, b], V1) for b in range(SOA_MIN_RINGS))
    assert np.array_equal(loss(problem, P).loss, np.full(SOA_MIN_RINGS, loss(problem, p).loss))


def test_a_cut_in_changes_the_horizon_and_nothing_else():
    sc = cutting()
    with_cuts = horizon_problem(sc, "fs")
    without = horizon_problem(sc.replace(cut_ins=0), "fs")
    p = np.array(CONTROLLERS["fs"].default_params)
    Xa, Va = with_cuts.rollout(p)
    Xb, Vb = without.rollout(p)
    first = int(with_cuts.cut_ins[0, 0])
    assert np.array_equal(Va[: first + 1], Vb[: first + 1])  # the same up to the first event
    assert not np.array_equal(Va, Vb)
    assert horizon_problem(sc, "none").cut_ins.shape == (0, 4)  # no AV driven: no cut-in


def test_bad_input():
    with pytest.raises(ConfigError, match="cut_in_gap_sd"):
        cutting(cut_in_gap_sd=-1.0)
    with pytest.raises(ConfigError, match="cut_in_gap"):
        cutting(cut_in_gap=0.0)
    with pytest.raises(ConfigError, match="cut_ins"):
        cutting(cut_ins=-1)
    with pytest.raises(ConfigError, match="cut_ins"):
        scenario_from_dict({"cut_ins": 2}, BUILTINS["road"])
    with pytest.raises(ConfigError, match="cut_ins"):
        cutting(flavour="sumo-ballistic", sumo={"action_step_length": 0.5})
    with pytest.raises(ConfigError, match="scenario.cut_ins"):  # (the internal environments run them)
        RingEnv(cutting(), backend="sumo")


def test_events_out_of_order_or_range_are_refused():
    from ringsumo.ring import Horizon

    problem = horizon_problem(cutting(), "fs")
    for bad in ([[5, 0, 8.0, 0.0], [5, 1, 8.0, 0.0]], [[600, 0, 8.0, 0.0]], [[-1, 0, 8.0, 0.0]], [[3, 0, 8.0]]):
        with pytest.raises(ConfigError, match="cut_ins"):
            Horizon(problem.system, problem.x0, problem.v0, problem.steps, cut_ins=np.array(bad, dtype=float))
