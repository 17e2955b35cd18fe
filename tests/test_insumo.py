"""``ringsumo optimize --in sumo``: CMA-ES whose every evaluation is SUMO runs from saved warm-ups, the same seeds for
every candidate. Real SUMO through libsumo on short horizons; bad input is one line, exit 2, nothing written."""

import json
from pathlib import Path

import numpy as np
import pytest

from ringsumo.optimizer.global_search import cma_search
from ringsumo.optimizer.optimize import evaluate_loss
from ringsumo.ring import horizon_problem, resolve_params
from ringsumo.scenario import load_scenario
from ringsumo.sumo import inloop, netgen
from ringsumo.sumo.replicate import replicate

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"warmup_steps": 600, "horizon_steps": 200}
KRAUSS = ["--set", "sumo.human_model=krauss", "--set", "sumo.sigma=0.5"]  # SUMO draws random numbers: seeds matter
TINY = ["--scenario", "sumo-twin", "--set", "warmup_steps=600", "--set", "horizon_steps=200"]


def _one_line_error(p, field):
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert field in lines[0], lines[0]


def test_optimize_in_sumo_writes_a_search_whose_candidates_share_the_seeds(cli, tmp_path):
    out = tmp_path / "run"
    p = cli("optimize", "--in", "sumo", *TINY, *KRAUSS, "--budget", "6", "--popsize", "3", "--seeds", "2",
            "--workers", "1", "--out", out)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "optimised in SUMO" in p.stdout and "generation   2  candidates    6/6" in p.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["in"] == "sumo" and res["method"] == "global" and res["budget"] == 6 and res["popsize"] == 3
    assert res["seeds"] == [0, 1] and res["seeds_run"] == [0, 1] and res["deterministic"] is False
    assert res["n_evals"] == 6 and res["optimization"]["n_iter"] == 2 and res["optimization"]["n_gradients"] == 0
    x0 = res["optimization"]["x0"]
    assert res["params"] != x0  # the search moved
    ev = res["evaluations"]
    assert len(ev) == 6 and all(e["seeds"] == [0, 1] and len(e["per_seed_objective"]) == 2 for e in ev)
    assert len({tuple(e["params"]) for e in ev}) == 6  # six candidates, each on the same two seeds
    # the result is the best candidate evaluated, at full precision, its objective the mean over the seeds
    best = min(ev, key=lambda e: e["objective"])
    assert best["params"] == res["params"] and best["objective"] == res["objective"]
    assert res["objective"] == pytest.approx(np.mean(best["per_seed_objective"]), rel=1e-15)
    s = res["sumo"]["summary"]
    assert (
        s["n_seeds"] == 2
        and s["collisions"] == 0
        and s["mean_gain"] == pytest.approx(res["mean_speed"] - s["baseline_mean_speed"])
    )
    assert [r["seed"] for r in res["sumo"]["per_seed"]] == [0, 1]
    assert [r["seed"] for r in res["sumo"]["baseline"]] == [0, 1]
    config = json.loads((out / "config.json").read_text())
    assert config["in"] == "sumo" and config["seeds"] == [0, 1] and config["budget"] == 6
    assert (out / "sumo" / "ring.seed1.sumocfg").exists()


def _prepared(tmp_path, sc, seeds):
    d = netgen.write_scenario_files(sc, tmp_path, "net")["sumocfg"].parent
    warm = {k: inloop.warm_up(inloop.WarmTask(sc, k, str(d), str(tmp_path))) for k in seeds}
    return d, warm


def test_candidates_are_paired_on_the_seeds_and_match_a_replication(tmp_path):
    """Common random numbers: a candidate evaluated again on a seed scores the same to the bit (the state holds
    SUMO's random number generators), another seed scores otherwise (SUMO draws), and an evaluation is the run
    a replication of the same seed makes."""
    sc = load_scenario("sumo-twin", {**SHORT, "sumo": {"human_model": "krauss", "sigma": 0.5}})
    d, warm = _prepared(tmp_path, sc, (0, 1))
    p0 = tuple(resolve_params(sc, "fs", None))
    p1 = tuple(np.array(p0) * 1.05)

    def score(p, k, key=0):
        return inloop.evaluate(inloop.EvalTask(sc, "fs", p, warm[k], str(d), key))

    a, again, other_seed, other = score(p0, 0), score(p0, 0, 1), score(p0, 1), score(p1, 0)
    assert a.objective == again.objective and a.result.mean_speed == again.result.mean_speed
    assert again.key == 1 and a.seed == 0 and other_seed.seed == 1
    assert other_seed.objective != a.objective and other.objective != a.objective
    rep = replicate(sc, {"fs": p0}, d, [0, 1])
    by_seed = {(r.seed, r.controller): r for r in rep.runs}
    assert by_seed[(0, "fs")].mean_speed == a.result.mean_speed
    assert by_seed[(1, "fs")].mean_speed == other_seed.result.mean_speed
    assert by_seed[(0, "none")].mean_speed == warm[0].baseline.mean_speed
    assert list(a.result.av_indices) == list(warm[0].av_idx) == by_seed[(0, "fs")].av_indices


def test_the_score_on_the_twin_is_the_internal_loss(tmp_path):
    """On the twin SUMO's run is the internal one to the bit, so the score is the loss the internal optimiser
    minimises, the same number (at the default and at another point)."""
    sc = load_scenario("sumo-twin", SHORT)
    d, warm = _prepared(tmp_path, sc, (0,))
    problem = horizon_problem(sc, "fs")
    for p in (resolve_params(sc, "fs", None), problem.spec.x0 * np.r_[1.1, 1, 1, 1, 1, 1, 1.05, 0.9]):
        e = inloop.evaluate(inloop.EvalTask(sc, "fs", tuple(p), warm[0], str(d)))
        internal = evaluate_loss(problem, np.asarray(p)[None])
        assert e.objective == pytest.approx(float(internal.loss[0]), rel=1e-12)
        assert e.result.mean_speed == pytest.approx(float(internal.mean_speed[0]), rel=1e-12)


def test_a_collision_costs_more_than_any_gain():
    """A candidate that collides in SUMO scores worse than one that does not, however much faster it drives
    (PENALTY_PER_COLLISION), and more collisions worse than fewer."""
    from types import SimpleNamespace

    from ringsumo.ring import RingSystem

    sc = load_scenario("sumo-twin", SHORT)
    V = np.full((5, sc.n_vehicles), 10.0)
    G = np.full_like(V, 5.0)
    system = RingSystem.from_scenario(sc)
    clean = inloop.sumo_objective(sc, system, SimpleNamespace(v=V, gaps=G, collisions=0, leader=None))
    crash = inloop.sumo_objective(sc, system, SimpleNamespace(v=V + 15.0, gaps=G, collisions=1, leader=None))
    worse = inloop.sumo_objective(sc, system, SimpleNamespace(v=V + 15.0, gaps=G, collisions=2, leader=None))
    assert clean < crash < worse
    assert inloop.PENALTY_PER_COLLISION > 5001 * 82 * (30.0**2 + 30.0)  # a full horizon's loss, two lanes


def test_cma_search_takes_any_objective():
    """The optimiser's CMA-ES on a callable (what the search in SUMO hands it): budget respected, the best point
    the least objective seen, deterministic for a seed."""
    calls = []

    def f(P):
        calls.append(len(P))
        return np.sum((P - 0.3) ** 2, axis=1), np.zeros(len(P))

    a = cma_search(f, [0.5, 0.5], [(0, 1), (0, 1)], "toy", ("a", "b"), budget=20, popsize=4, seed=3)
    b = cma_search(f, [0.5, 0.5], [(0, 1), (0, 1)], "toy", ("a", "b"), budget=20, popsize=4, seed=3)
    assert sum(calls) == 40 and set(calls) == {4} and a.n_evals == 20 and a.n_iter == 5
    assert np.array_equal(a.params, b.params) and a.objective == b.objective
    assert a.objective == pytest.approx(float(np.sum((a.params - 0.3) ** 2)), rel=1e-14)
    assert a.objective < float(np.sum((np.array([0.5, 0.5]) - 0.3) ** 2))


@pytest.mark.parametrize(
    "args, field",
    [
        (["--in", "elsewhere"], "--in"),
        (["--in", "sumo", "--budget", "0"], "budget"),
        (["--in", "sumo", "--budget", "1"], "budget"),
        (["--in", "sumo", "--budget", "4", "--popsize", "5"], "popsize"),
        (["--in", "sumo", "--popsize", "1"], "popsize"),
        (["--in", "sumo", "--seeds", "0"], "seeds"),
        (["--in", "sumo", "--seeds", "two"], "seeds"),
        (["--in", "sumo", "--seeds", "1,1"], "seeds"),
        (["--in", "sumo", "--seeds", "3,-1"], "seeds"),
        (["--in", "sumo", "--seeds", "100000"], "seeds"),
        (["--in", "sumo", "--workers", "0"], "workers"),
        (["--in", "sumo", "--seed", "-1"], "seed"),
        (["--in", "sumo", "--method", "local"], "method"),
        (["--in", "sumo", "--maxiter", "5"], "maxiter"),
        (["--in", "sumo", "--restarts", "1"], "restarts"),
        (["--in", "sumo", "--trajectories"], "trajectories"),
        (["--in", "sumo", "--controller", "none"], "controller"),
        (["--in", "sumo", "--set", "sumo.human_model=w99"], "scenario.sumo.human_model"),
        (["--in", "sumo", "--set", "sumo.action_step_length=0.3"], "scenario.sumo.action_step_length"),
        (["--in", "sumo", "--scenario", str(ROOT / "examples" / "ensemble.toml")], "in"),
        (["--seeds", "3"], "seeds"),
        (["--popsize", "4"], "popsize"),
        (["--workers", "2"], "workers"),
    ],
)
def test_bad_input_one_line_exit_2(cli, tmp_path, args, field):
    out = tmp_path / "run"
    scenario = [] if "--scenario" in args else ["--scenario", "sumo-twin"]
    p = cli("optimize", *scenario, *args, "--out", out)
    _one_line_error(p, field)
    assert not out.exists() and not any(tmp_path.iterdir())


@pytest.mark.slow
def test_the_search_on_two_workers_is_the_search_in_one_process(cli, tmp_path):
    """The pool (ringsumo.parallel.pool: started once for the whole search) changes where the runs go, not the
    result: the same candidates, scores and best parameters to the bit."""
    res = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        p = cli("optimize", "--in", "sumo", *TINY, *KRAUSS, "--budget", "4", "--popsize", "2", "--seeds", "2",
                "--workers", workers, "--out", out)  # fmt: skip
        assert p.returncode == 0, p.stderr
        res.append(json.loads((out / "results.json").read_text()))
    assert res[0]["evaluations"] == res[1]["evaluations"] and res[0]["params"] == res[1]["params"]
    assert res[0]["sumo"]["summary"] == res[1]["sumo"]["summary"]


def test_a_smaller_budget_is_the_first_generations_of_a_larger_one(tmp_path):
    """The search with --budget B evaluates the first B candidates (whole generations) of the search with a larger
    budget, to the bit: the same seed, the same generations (examples/insumo_study.py reads the smaller budgets'
    results from the largest run so)."""
    from ringsumo import jobs

    sc = load_scenario("sumo-twin", {**SHORT, "sumo": {"speed_dev": 0.1}})
    d = netgen.write_scenario_files(sc, tmp_path, "net")["sumocfg"].parent
    ev = [
        jobs.optimize_in_sumo(sc, "fs", jobs.OptimizeOptions(budget=b), [0], d, popsize=2)["evaluations"]
        for b in (4, 6)
    ]
    assert len(ev[0]) == 4 and len(ev[1]) == 6 and ev[0] == ev[1][:4]


@pytest.mark.slow
def test_an_interrupt_keeps_the_best_candidate_and_stops_the_workers(tmp_path):
    """SIGINT during a generation on the pool: exit 130, results.json with the best of the finished generations,
    marked interrupted; the generation under way is dropped and its workers stopped."""
    import signal

    from conftest import start_cli

    out = tmp_path / "run"
    p = start_cli("optimize", "--in", "sumo", *TINY, "--set", "horizon_steps=2000", *KRAUSS, "--budget", "40",
                  "--popsize", "4", "--seeds", "2", "--workers", "2", "--out", out)  # fmt: skip
    assert p.stderr is not None
    for line in p.stderr:
        if "generation   2" in line:
            p.send_signal(signal.SIGINT)
            break
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    res = json.loads((out / "results.json").read_text())
    assert res["interrupted"] and res["interrupted_by"] == "SIGINT"
    assert res["n_evals"] % 4 == 0 and len(res["evaluations"]) == res["n_evals"] >= 8
    assert res["params"] == min(res["evaluations"], key=lambda e: e["objective"])["params"]
