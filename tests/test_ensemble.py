"""Ensembles: members from a scenario file, the mean loss and gradient, optimisation and SUMO validation of
every member."""

import json

import numpy as np
import pytest

from ringsumo.ensemble import load_ensemble
from ringsumo.errors import ConfigError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.loss import loss
from ringsumo.ring import Members, horizon_problem

FILE = """
base = "sumo-twin"
warmup_steps = 5000
horizon_steps = 200
human_variation = { v0 = 0.1, T = 0.1 }
[ensemble]
train = [{ "human.a" = 0.75 }, { human_seed = 1 }]
holdout = [{ "human.a" = 0.85, human_seed = 2 }]
"""


def _file(tmp_path, text=FILE):
    f = tmp_path / "ens.toml"
    f.write_text(text)
    return f


def test_members_and_mean_loss(tmp_path):
    ens = load_ensemble(_file(tmp_path))
    assert [m.split for m in ens.members] == ["train", "train", "holdout"]
    a, b, h = (m.scenario for m in ens.members)
    assert a.human.a == 0.75 and b.human_seed == 1 and h.human.a == 0.85 and h.human_seed == 2
    assert a.human_variation == (("T", 0.1), ("v0", 0.1)) and a.horizon_steps == 200
    problems = [horizon_problem(m.scenario, "fs") for m in ens.split("train")]
    mean = Members(problems)
    p = np.array(CONTROLLERS["fs"].x0)
    r = loss_and_grad(mean, p)
    each = [loss_and_grad(q, p) for q in problems]
    assert r.loss == np.mean([e.loss for e in each]) and r.loss == loss(mean, p).loss
    np.testing.assert_array_equal(r.grad, np.mean([e.grad for e in each], axis=0))
    P = np.stack([p, p * 1.05])
    np.testing.assert_array_equal(loss(mean, P).loss, [loss(mean, p).loss, loss(mean, p * 1.05).loss])


def test_worst_and_cvar_join_the_members_losses_and_gradients(tmp_path):
    """worst: the largest member loss and that member's gradient; CVaR at alpha: the mean of the ceil(alpha M)
    largest and of their gradients; CVaR at 1 is the mean. The members mix the IDM forms (forward Euler with
    the paper's IDM on a ring, SUMO's step and IDM on its lanes) and human parameters."""
    text = FILE.replace(
        'train = [{ "human.a" = 0.75 }, { human_seed = 1 }]',
        'train = [{ "human.a" = 0.75 }, { human_seed = 1 }, { flavour = "forward-euler" }]',
    )
    ens = load_ensemble(_file(tmp_path, text))
    problems = [horizon_problem(m.scenario, "fs") for m in ens.split("train")]
    assert len({q.system.choice for q in problems}) == 2
    p = np.array(CONTROLLERS["fs"].x0)
    each = [loss_and_grad(q, p) for q in problems]
    F = np.array([e.loss for e in each])
    assert len(set(F)) == 3  # no tie: the sets below are unambiguous
    order = np.argsort(-F)
    worst = loss_and_grad(Members(problems, "worst"), p)
    assert worst.loss == F.max() and np.array_equal(worst.grad, each[order[0]].grad)
    assert loss(Members(problems, "worst"), p).loss == F.max()
    cvar = loss_and_grad(Members(problems, "cvar", 0.5), p)  # ceil(0.5 x 3) = 2 members
    assert cvar.loss == pytest.approx(F[order[:2]].mean(), rel=1e-15)
    np.testing.assert_allclose(cvar.grad, (each[order[0]].grad + each[order[1]].grad) / 2, rtol=1e-15)
    full = loss_and_grad(Members(problems, "cvar", 1.0), p)
    assert full.loss == pytest.approx(F.mean(), rel=1e-15)
    P = np.stack([p, p * 1.05])  # a batch: each parameter set joins its own members
    np.testing.assert_array_equal(
        loss(Members(problems, "worst"), P).loss, [loss(Members(problems, "worst"), x).loss for x in P]
    )


def test_regret_joins_each_members_loss_less_its_loss_without_control(tmp_path):
    """With baselines (each member's loss without control, ``regret = true``) worst and CVaR rank the members
    by loss less baseline: a member that is slow whatever the AV does no longer dominates. The joined loss is
    the chosen members' regret, its gradient their gradients (the baseline is a constant)."""
    text = FILE.replace("[ensemble]\n", '[ensemble]\nregret = true\naggregate = "worst"\n').replace(
        'train = [{ "human.a" = 0.75 }, { human_seed = 1 }]',
        'train = [{ "human.a" = 0.75 }, { human_seed = 1 }, { flavour = "forward-euler" }]',
    )
    ens = load_ensemble(_file(tmp_path, text))
    assert ens.regret and ens.to_dict()["regret"] is True
    train = ens.split("train")
    problems = [horizon_problem(m.scenario, "fs") for m in train]
    base = np.array([loss(horizon_problem(m.scenario, "none"), None).loss for m in train])
    p = np.array(CONTROLLERS["fs"].x0)
    each = [loss_and_grad(q, p) for q in problems]
    F = np.array([e.loss for e in each])
    R = F - base
    assert np.argmax(R) != np.argmax(F)  # the ranking the regrets change (the members' traffic differs)
    worst = loss_and_grad(Members(problems, "worst", baselines=base), p)
    assert worst.loss == R.max() and np.array_equal(worst.grad, each[int(np.argmax(R))].grad)
    assert loss(Members(problems, "worst", baselines=base), p).loss == R.max()
    P = np.stack([p, p * 1.05, p * 0.95])  # a batch (M, B): each column ranks its own regrets
    batch = loss(Members(problems, "worst", baselines=base), P).loss
    np.testing.assert_array_equal(batch, [loss(Members(problems, "worst", baselines=base), x).loss for x in P])
    mean = loss_and_grad(Members(problems, baselines=base), p)
    assert mean.loss == pytest.approx(R.mean(), rel=1e-12)
    np.testing.assert_array_equal(mean.grad, loss_and_grad(Members(problems), p).grad)  # the same optimum
    with pytest.raises(ValueError, match="one baseline a member"):
        Members(problems, baselines=base[:2])


def test_shortfall_weight_adds_the_mean_of_the_regrets_above_zero(tmp_path):
    """shortfall_weight w: the mean regret plus w times the mean of max(0, regret); a member short of its
    baseline weighs (1 + w)/M, one above it 1/M, and the gradient is the same weighted sum of the members'."""
    text = FILE.replace("[ensemble]\n", "[ensemble]\nregret = true\nshortfall_weight = 3.0\n").replace(
        'train = [{ "human.a" = 0.75 }, { human_seed = 1 }]',
        'train = [{ "human.a" = 0.75 }, { human_seed = 1 }, { flavour = "forward-euler" }]',
    )
    ens = load_ensemble(_file(tmp_path, text))
    assert ens.shortfall_weight == 3.0 and ens.to_dict()["shortfall_weight"] == 3.0
    problems = [horizon_problem(m.scenario, "fs") for m in ens.split("train")]
    p = np.array(CONTROLLERS["fs"].x0)
    each = [loss_and_grad(q, p) for q in problems]
    F = np.array([e.loss for e in each])
    R = np.array([5.0e3, -3.0e3, 2.0e3])  # baselines chosen so that two members are short, one is not
    joined = Members(problems, baselines=F - R, shortfall_weight=ens.shortfall_weight)
    r = loss_and_grad(joined, p)
    assert r.loss == pytest.approx(R.mean() + 3.0 * np.maximum(R, 0).mean(), rel=1e-9)
    assert loss(joined, p).loss == r.loss
    W = (1.0 + 3.0 * (R > 0)) / 3
    np.testing.assert_allclose(r.grad, sum(w * e.grad for w, e in zip(W, each, strict=True)), rtol=1e-13)
    assert not np.allclose(r.grad, loss_and_grad(Members(problems, baselines=F - R), p).grad)  # it moves the optimum
    worst = loss_and_grad(Members(problems, "worst", baselines=F - R, shortfall_weight=3.0), p)
    assert worst.loss == pytest.approx(R.max() + 3.0 * np.maximum(R, 0).mean(), rel=1e-9)
    P = np.stack([p, p * 1.05])  # a batch: each column its own shortfalls
    np.testing.assert_array_equal(loss(joined, P).loss, [loss(joined, x).loss for x in P])
    with pytest.raises(ValueError, match="needs baselines"):
        Members(problems, shortfall_weight=1.0)


@pytest.mark.parametrize(
    "extra, field, words",
    [
        ("regret = 1", "ensemble.regret", "true or false"),
        ("regret = true\nshortfall_weight = -1.0", "ensemble.shortfall_weight", "finite number >= 0"),
        ('regret = true\nshortfall_weight = "a lot"', "ensemble.shortfall_weight", "finite number >= 0"),
        ("shortfall_weight = 2.0", "ensemble.shortfall_weight", "needs regret = true"),
        ('aggregate = "median"', "ensemble.aggregate", "mean, worst, cvar"),
        ('aggregate = "cvar"\nlevel = 0.0', "ensemble.level", "(0, 1]"),
        ('aggregate = "cvar"\nlevel = 1.5', "ensemble.level", "(0, 1]"),
    ],
)
def test_bad_aggregate_is_one_line_exit_2(cli, tmp_path, extra, field, words):
    f = _file(tmp_path, FILE.replace("[ensemble]\n", f"[ensemble]\n{extra}\n"))
    out = tmp_path / "o"
    r = cli("optimize", "--scenario", f, "--controller", "fs", "--method", "local", "--maxiter", "1", "--out", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert field in r.stderr and words in r.stderr and not out.exists()


@pytest.mark.parametrize(
    "text, field",
    [
        (FILE.replace("holdout =", "test ="), "ensemble.test"),
        (FILE.replace("{ human_seed = 1 }", '{ "human.x" = 1 }'), "ensemble.train[1].human.x"),
        (FILE.replace("{ human_seed = 1 }", "{ dt = -1 }"), "ensemble.train[1].dt"),
        (FILE.replace('train = [{ "human.a" = 0.75 }, { human_seed = 1 }]', "train = []"), "ensemble.train"),
    ],
)
def test_bad_ensembles(tmp_path, text, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_ensemble(_file(tmp_path, text))


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_optimize_and_validate_an_ensemble(cli, tmp_path):
    f = _file(tmp_path)
    out = tmp_path / "opt"
    p = cli(
        "optimize",
        "--scenario",
        f,
        "--controller",
        "fs",
        "--method",
        "local",
        "--maxiter",
        "3",
        "--no-figures",
        "--out",
        out,
    )
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    assert [m["split"] for m in res["members"]] == ["train", "train", "holdout"]
    for m in res["members"]:
        for k in ("overrides", "mean_speed", "baseline_mean_speed", "gain", "min_gap", "collisions"):
            assert k in m
        assert m["gain"] == pytest.approx(m["mean_speed"] - m["baseline_mean_speed"])
    train = [m["objective"] for m in res["members"] if m["split"] == "train"]
    assert res["objective"] == pytest.approx(np.mean(train), rel=1e-12)
    assert res["worst_holdout_gain"] == res["members"][2]["gain"]
    params = ",".join(repr(v) for v in res["params"])
    v = cli("validate", "--scenario", f, "--controller", "fs", "--params", params, "--out", tmp_path / "val")
    assert v.returncode == 0, v.stderr
    val = json.loads((tmp_path / "val" / "results.json").read_text())
    assert len(val["members"]) == 3 and all(m["agree"] and m["safe"] for m in val["members"])
    # the internal gains of optimize and the internal side of validate are the same runs
    for a, b in zip(res["members"], val["members"], strict=True):
        assert a["mean_speed"] == b["internal_mean_speed"]
    assert val["worst_holdout_sumo_gain"] == val["members"][2]["sumo_gain"]


def test_example_files_load():
    from pathlib import Path

    from ringsumo.sweep import load_sweep, points

    ex = Path(__file__).resolve().parents[1] / "examples"
    ens = load_ensemble(ex / "ensemble.toml")
    assert len(ens.split("train")) == 4 and len(ens.split("holdout")) == 3
    assert ens.base.human_variation and ens.members[0].scenario.human.a == 0.7
    veq = load_ensemble(ex / "veq_ensemble.toml")
    assert [m.scenario.equilibrium_speed for m in veq.split("train")] == [5.0, 8.0, 11.0, 14.0]
    spec = load_sweep(ex / "veq_study.toml")
    assert spec.method == "global" and len(points(spec)) == 10


def test_the_python_api_loads_and_optimises_an_ensemble(tmp_path):
    """ringsumo.load_ensemble and ringsumo.optimize on it minimise the mean loss of the train members (what
    `ringsumo optimize FILE.toml` does); a file without [ensemble] is refused in one line."""
    import ringsumo

    ens = ringsumo.load_ensemble(_file(tmp_path), horizon_steps=100)
    assert [m.scenario.horizon_steps for m in ens.members] == [100, 100, 100]  # the override reaches each member
    o = ringsumo.optimize(ens, "idm", method="local", maxiter=2)
    problems = [horizon_problem(m.scenario, "idm") for m in ens.split("train")]
    assert o.fun == pytest.approx(loss(Members(problems), o.x).loss, rel=1e-12)
    assert o.fun < loss(Members(problems), np.array(CONTROLLERS["idm"].x0)).loss
    plain = _file(tmp_path, 'base = "paper"\n')
    with pytest.raises(ConfigError, match="no \\[ensemble\\] table"):
        ringsumo.load_ensemble(plain)
