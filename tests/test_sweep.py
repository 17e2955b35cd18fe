"""Several AVs, batched scenarios and parameter sets, lockstep multi-start, and the sweep command."""

import json
from pathlib import Path

import numpy as np
import pytest

from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.adjoint import loss_and_grad
from ringsumo.optimizer.loss import objective
from ringsumo.optimizer.multistart import multistart, random_starts
from ringsumo.optimizer.optimize import optimize
from ringsumo.ring import Horizon, RingSystem, rollout, warmup
from ringsumo.scenario import BUILTINS, IDMParams
from ringsumo.sweep import run_point

STEPS = 200
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("flavour", ["forward-euler", "sumo"])
def test_adjoint_with_several_avs(flavour):
    base = BUILTINS["sumo-twin"]
    sc = base.replace(flavour=flavour, n_av=5, av_placement="even", warmup_steps=7000, horizon_steps=STEPS)
    w = warmup(sc)
    assert len(w.av_idx) == 5
    system = RingSystem.from_scenario(sc, "fs", w.av_idx)
    problem = Horizon(system, w.x, w.v, STEPS)
    p = np.array(CONTROLLERS["fs"].x0) * 1.011
    r = loss_and_grad(problem, p)
    cs = np.zeros(len(p))
    for j in range(len(p)):
        pc = p.astype(complex)
        pc[j] += 1e-30j
        X, V = rollout(problem, pc)
        cs[j] = objective(V, system.gaps(X)).imag / 1e-30
    np.testing.assert_allclose(r.grad, cs, rtol=1e-9, atol=1e-9 * np.abs(cs).max())


def test_batched_scenarios_equal_unbatched():
    scs = [
        BUILTINS["sumo-twin"].replace(human=IDMParams(a=a), warmup_steps=5000, horizon_steps=STEPS)
        for a in (0.75, 0.8, 0.9)
    ]
    av = [7, 30]
    ws = [warmup(sc) for sc in scs]
    batch = RingSystem.batch(scs, "idm", av)
    x0 = np.stack([w.x for w in ws])
    v0 = np.stack([w.v for w in ws])
    p = np.array(CONTROLLERS["idm"].x0)
    rb = loss_and_grad(Horizon(batch, x0, v0, STEPS), p)
    Xb, Vb = rollout(Horizon(batch, x0, v0, STEPS), p)
    for b, (sc, w) in enumerate(zip(scs, ws, strict=True)):
        single = Horizon(RingSystem.from_scenario(sc, "idm", av), w.x, w.v, STEPS)
        X, V = rollout(single, p)
        np.testing.assert_array_equal(Vb[:, b], V)
        np.testing.assert_array_equal(Xb[:, b], X)
        r = loss_and_grad(single, p)
        assert rb.loss[b] == r.loss
        np.testing.assert_array_equal(rb.grad[b], r.grad)


def test_lockstep_multistart_equals_sequential_runs():
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=6000, horizon_steps=STEPS, n_av=2, av_placement="even")
    w = warmup(sc)
    problem = Horizon(RingSystem.from_scenario(sc, "idm", w.av_idx), w.x, w.v, STEPS)
    spec = CONTROLLERS["idm"]
    starts = random_starts(spec.bounds, 3, seed=4, include=spec.x0)
    best, runs = multistart(problem, starts, maxiter=8)
    for s, r in zip(starts, runs, strict=True):
        single = optimize(problem, x0=s, maxiter=8)
        np.testing.assert_array_equal(single.params, r.params)
        assert single.objective == r.objective and single.n_evals == r.n_evals
    assert best.objective == min(r.objective for r in runs)


def test_failed_point_is_recorded_not_raised():
    row = run_point(
        {
            "id": "x",
            "controller": "fs",
            "n_av": 1,
            "fields": {"dt": -1.0},
            "base": "paper",
            "mode": "optimize",
            "av_placement": "tail-of-jam",
            "starts": 1,
            "maxiter": 1,
            "seed": 0,
            "params": None,
            "validate": False,
            "scenario_key": "{}",
        }
    )
    assert row["status"] == "error" and "scenario.dt" in row["error"]


SWEEP = """
[sweep]
scenario = "sumo-twin"
controllers = ["idm"]
n_av = [1, 3]
starts = 2
maxiter = 3
validate = [3]
{extra}
[sweep.grid]
warmup_steps = [6000]
horizon_steps = [300]
"human.a" = [0.8, 0.9]
"""


@pytest.mark.slow  # eight points with SUMO validations, twice: the quick suite's longest test (about 19 s)
def test_sweep_runs_resumes_and_tabulates(cli, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SWEEP.format(extra=""))
    out = tmp_path / "out"
    p = cli("sweep", f, "--out", out)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = [json.loads(l) for l in (out / "points.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    validated = [r for r in rows if r["n_av"] == 3]
    assert all(r["sumo_safe"] and r["sumo_collisions"] == 0 for r in validated)
    assert all(abs(r["sumo_mean_speed"] - r["mean_speed"]) < 1e-3 for r in validated)
    header = (out / "points.csv").read_text().splitlines()[0].split(",")
    for col in ("controller", "n_av", "penetration", "human.a", "mean_speed", "baseline_mean_speed", "config"):
        assert col in header
    assert "growth_rate_per_s" in header  # the linear stability of each point (ringsumo.linear_stability)
    assert all(isinstance(r["stable"], bool) or r.get("stability_note") for r in rows)
    assert (out / "penetration.png").exists() and (out / "robustness.csv").exists()
    # interrupted after two points: the rerun does only the other two
    lines = (out / "points.jsonl").read_text().splitlines()
    (out / "points.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    p = cli("sweep", f, "--out", out)
    assert p.returncode == 0 and "2 already finished, 2 to run" in p.stderr
    assert len((out / "points.csv").read_text().splitlines()) == 1 + 4  # no finished point lost
    # a different sweep into the same directory is refused
    f.write_text(SWEEP.format(extra="seed = 9"))
    p = cli("sweep", f, "--out", out)
    assert p.returncode == 2 and "different sweep" in p.stderr


@pytest.mark.slow  # a local Dask cluster of two worker processes: about 8 s
def test_sweep_on_local_dask_cluster(cli, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        f = tmp_path / "s.toml"
        f.write_text(SWEEP.format(extra=f'scheduler = "{cluster.scheduler_address}"').replace("validate = [3]", ""))
        p = cli("sweep", f, "--out", tmp_path / "out")
        assert p.returncode == 0, p.stderr[-2000:]
    rows = [json.loads(l) for l in (tmp_path / "out" / "points.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)


@pytest.mark.parametrize(
    "old, new, field",
    [
        ('controllers = ["idm"]', 'controllers = ["mpc"]', "sweep.controllers"),
        ('controllers = ["idm"]', 'controllers = "idm"', "sweep.controllers"),
        ("n_av = [1, 3]", "n_av = 3", "sweep.n_av"),
        ("validate = [3]", 'validate = "yes"', "sweep.validate"),
        ("starts = 2", 'starts = 2\nseed = "x"', "sweep.seed"),
        ('"human.a" = [0.8, 0.9]', '"human.a" = [-1.0]', "scenario.human.a"),
    ],
)
def test_bad_sweep_file(cli, tmp_path, old, new, field):
    f = tmp_path / "s.toml"
    f.write_text(SWEEP.format(extra="").replace(old, new))
    p = cli("sweep", f, "--out", tmp_path / "o")
    assert p.returncode == 2 and field in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_sweep_takes_every_controller_the_commands_take(tmp_path, monkeypatch):
    """pi and external controllers (here by module:attribute) as for --controller; 'none' refused with the list
    of the controllers that have parameters, read from the registry."""
    from ringsumo.errors import ConfigError
    from ringsumo.models.controllers import with_parameters
    from ringsumo.sweep import load_sweep

    monkeypatch.syspath_prepend(str(ROOT / "examples" / "my_controller" / "src"))
    f = tmp_path / "s.toml"
    both = 'controllers = ["pi", "my_controller:CONTROLLER"]'
    f.write_text(SWEEP.format(extra="").replace('controllers = ["idm"]', both))
    assert load_sweep(f).controllers == ("pi", "my_controller:CONTROLLER")
    f.write_text(SWEEP.format(extra="").replace('controllers = ["idm"]', 'controllers = ["none"]'))
    with pytest.raises(ConfigError) as e:
        load_sweep(f)
    assert e.value.field == "sweep.controllers" and "'none' has no parameters" in e.value.message
    assert set(CONTROLLERS) - {"none"} <= set(with_parameters())
    assert all(name in e.value.message for name in with_parameters())


def test_optimising_none_lists_the_controllers_that_have_parameters():
    from ringsumo.errors import ConfigError
    from ringsumo.models.controllers import with_parameters
    from ringsumo.optimizer.optimize import check_start

    with pytest.raises(ConfigError) as e:
        check_start(CONTROLLERS["none"])
    assert e.value.field == "controller" and all(name in e.value.message for name in with_parameters())
    assert "pi" in e.value.message


def test_probe_restarts_never_worse():
    sc = BUILTINS["paper"].replace(warmup_steps=9000, horizon_steps=STEPS)
    w = warmup(sc)
    problem = Horizon(RingSystem.from_scenario(sc, "fs", w.av_idx), w.x, w.v, STEPS)
    plain = optimize(problem, maxiter=15)
    more = optimize(problem, maxiter=15, restarts=2, probe=16)
    assert more.objective <= plain.objective
    # the iterations of every restart (here the last restart's L-BFGS-B stops at once: it counted 0)
    assert more.n_iter == len(more.history) >= plain.n_iter == len(plain.history)
    lo, hi = np.array(CONTROLLERS["fs"].bounds).T
    assert np.all(more.params >= lo) and np.all(more.params <= hi)


def test_batched_rollout_equals_unbatched_across_laps():
    # 600 steps at ~15 m/s: every ring laps, so the per-ring rebase of a batch is exercised
    sc = BUILTINS["paper"].replace(warmup_steps=3000, horizon_steps=600)
    w = warmup(sc)
    problem = Horizon(RingSystem.from_scenario(sc, "fs", w.av_idx), w.x, w.v, 600)
    P = np.stack([np.array(CONTROLLERS["fs"].default_params), np.array(CONTROLLERS["fs"].x0)])
    Xb, Vb = rollout(problem, P)
    for b in range(2):
        X, V = rollout(problem, P[b])
        np.testing.assert_array_equal(Vb[:, b], V)
        np.testing.assert_array_equal(Xb[:, b], X)


def test_example_scenario_loads():
    from pathlib import Path

    from ringsumo.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "my_ring.toml")
    assert sc.n_vehicles == 30 and sc.n_av == 3 and sc.flavour == "sumo" and sc.human.a == 0.9


def test_sweep_with_per_av_parameters(cli, tmp_path):
    """A grid over the AV policy: per-AV points get k x P parameters, and robustness compares like with like."""
    f = tmp_path / "s.toml"
    f.write_text(
        SWEEP.replace("n_av = [1, 3]", "n_av = [2]")
        .replace("validate = [3]", "validate = false")
        .replace("horizon_steps = [300]", 'horizon_steps = [300]\nav_policy = ["shared", "per-av"]')
        .format(extra="")
    )
    out = tmp_path / "out"
    p = cli("sweep", f, "--out", out)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = [json.loads(l) for l in (out / "points.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert sorted(len(r["params"]) for r in rows) == [5, 5, 10, 10]
    groups = json.loads((out / "summary.json").read_text())["robustness"]
    assert sorted(groups) == ["idm/2", "idm/2_per-av_0-20"]
    assert all(np.shape(g["mean_speed"]) == np.shape(g["objective"]) == (2, 2) for g in groups.values())
    # the matrix's objective is the one the optimiser minimised: on the diagonal, each point's own result
    by_key = {r["config"]["scenario_key"]: r for r in rows}
    for g in groups.values():
        F = np.array(g["objective"])
        own = [by_key[key] for key in g["labels"]]
        assert [F[i, i] for i in range(2)] == [r["objective"] for r in own]
        assert [F[i, i] for i in range(2)] != [F[1 - i, i] for i in range(2)]  # another point's parameters differ
        assert g["own_optimum_best"] == [bool(F[j, j] == F[:, j].min()) for j in range(2)]
    table = (out / "robustness.csv").read_text().splitlines()
    assert table[0].split(",")[-2:] == ["mean_speed", "objective"] and len(table) == 1 + 2 * 4


def test_evaluate_mode_gives_every_av_the_sweep_parameters():
    point = {
        "id": "x",
        "controller": "idm",
        "n_av": 2,
        "base": "sumo-twin",
        "mode": "evaluate",
        "av_placement": "even",
        "starts": 1,
        "maxiter": 1,
        "seed": 0,
        "validate": False,
        "scenario_key": "{}",
        "params": list(CONTROLLERS["idm"].x0),
    }
    rows = [
        run_point({**point, "fields": {"warmup_steps": 6000, "horizon_steps": 300, "av_policy": policy}})
        for policy in ("shared", "per-av")
    ]
    assert all(r["status"] == "ok" for r in rows), rows
    assert rows[1]["params"] == 2 * rows[0]["params"] and rows[1]["mean_speed"] == rows[0]["mean_speed"]


def test_the_sweep_table_has_the_specs_defaults():
    """SWEEP_FIELDS (what load_sweep walks and the reference prints) gives SweepSpec's defaults for the keys they
    share (validate and grid are read into other forms: a list of n_av values, a tuple of pairs)."""
    import dataclasses

    from ringsumo.fields import check
    from ringsumo.sweep.spec import SWEEP_FIELDS, SweepSpec

    table = {f.name: f for f in SWEEP_FIELDS}
    for f in dataclasses.fields(SweepSpec):
        if f.name in table and f.name not in ("validate", "grid") and f.default is not dataclasses.MISSING:
            assert table[f.name].default == f.default, f.name
    for f in SWEEP_FIELDS:
        check(f, f.default)  # the default is allowed
