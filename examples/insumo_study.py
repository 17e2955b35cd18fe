"""(c) tuned by a search in SUMO itself, against (a) tuned on the twin and (b) trained across driver models.

For FollowerStopper under three SUMO settings of examples/robust_training.py (two lanes; EIDM with a 0.5 s
reaction time; Krauss dawdling at sigma 0.5):

- (a) ``twin``: tuned on ``sumo-twin`` by the internal simulator (global search, --budget-internal rollouts);
- (b) ``robust``: tuned by the internal simulator on robust_training.py's ensemble (the twin, Krauss sigma 0 and
  sigma 0.5 twice, the hard-braking term on), the same budget; also inside the safety layer;
- (c) ``in SUMO``: ``ringsumo optimize --in sumo`` on that setting (CMA-ES from FollowerStopper's default start,
  every candidate SUMO runs on the --train-seeds from saved warm-ups), at the largest of --budgets; each smaller
  budget's result is the best of that run's first candidates (a search with the smaller --budget evaluates
  exactly those: the same seed, the same generations; tests/test_insumo.py checks it).

All are then judged as robust_training.py judges (a) and (b): ringsumo.sumo.replicate over the seeds 0 .. --seeds
- 1 (the first only where SUMO draws no random number), beside no control on the same seeds: gain with its 95 %
interval, least gap and time-to-collision, collisions, hard brakings. (c) is judged on seeds it was not tuned on
(--train-seeds differ from them), so its gain is not in-sample; its gain on its own train seeds is given too.
Training wall time: (a) and (b) their searches, (c) its warm-ups and search up to that budget.

    python examples/insumo_study.py --out runs/insumo                  # budgets 60 and 120, train seeds 100-102
    python examples/insumo_study.py --out runs/insumo-q --budgets 10,20 --budget-internal 240   # a quick look
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from robust_training import BRAKE_WEIGHT, HELD_OUT, MEMBER_SETS, robust_ensemble

import ringsumo
from ringsumo.cli import main as ringsumo_main
from ringsumo.pipeline import STRESS_SETTINGS, PipelineConfig, stress_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SAFETY_SUFFIX, replicate, write_seed_configs

CONTROLLER = "fs"
SETTINGS = (STRESS_SETTINGS[5], HELD_OUT[1], STRESS_SETTINGS[4])  # two lanes; EIDM, reaction 0.5 s; Krauss 0.5
assert [s[0] for s in SETTINGS] == ["2 lanes, LC2013", "EIDM, reaction 0.5 s", "Krauss, sigma 0.5"]


def set_args(overrides: dict, prefix: str = "") -> list[str]:
    """A scenario's overrides as ``--set KEY=VALUE`` arguments (nested tables by dots, TOML values)."""
    out = []
    for k, v in overrides.items():
        if isinstance(v, dict):
            out += set_args(v, f"{prefix}{k}.")
        else:
            out += ["--set", f"{prefix}{k}={json.dumps(v)}"]
    return out


def best_within(res: dict, budget: int) -> dict:
    """The best candidate among the first ``budget`` a search in SUMO evaluated (whole generations), and the wall
    time the search had spent when its last generation ended (warm-ups included)."""
    size = res["popsize"]
    n = (budget // size) * size
    ev = res["evaluations"][:n]
    k = int(np.argmin([np.inf if e["objective"] is None else e["objective"] for e in ev]))
    history = res["optimization"]["history"]
    wall = res["warmup_s"] + history[n // size - 1]["wall_s"]
    base = float(np.mean([b["mean_speed"] for b in res["sumo"]["baseline"]]))
    return {
        "params": ev[k]["params"],
        "objective": ev[k]["objective"],
        "candidates": n,
        "train_s": wall,
        "train_seed_gain": None if ev[k]["mean_speed"] is None else ev[k]["mean_speed"] - base,
    }


def fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="a new folder for the runs and the table")
    ap.add_argument("--budgets", default="60,120", help="candidates of (c)'s search in SUMO (default 60,120)")
    ap.add_argument("--train-seeds", default="100,101,102", help="SUMO seeds of (c)'s every evaluation")
    ap.add_argument("--popsize", type=int, help="(c)'s candidates a generation (default pycma's: 10 for fs)")
    ap.add_argument("--seeds", type=int, default=3, help="SUMO seeds of the judgement (default 3: 0, 1, 2)")
    ap.add_argument("--budget-internal", type=int, default=1000, help="rollouts of (a)'s and (b)'s searches")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--members", choices=tuple(MEMBER_SETS), default="reaction", help="(b)'s train members")
    ap.add_argument("--steps", metavar="WARMUP,HORIZON", help="shorter runs everywhere (a smoke test of the script)")
    ap.add_argument("--tables-from", metavar="DIR", type=Path, help="write DIR/study.md again from DIR/study.json")
    a = ap.parse_args()
    if a.tables_from:
        study = json.loads((a.tables_from / "study.json").read_text())
        if "popsize" not in study:  # (written before study.json kept it)
            study["popsize"] = json.loads((a.tables_from / "search0" / "results.json").read_text())["popsize"]
        md = render(study, study.pop("cells"))
        (a.tables_from / "study.md").write_text(md)
        print(md)
        return
    steps = {}
    if a.steps:
        w, h = (int(x) for x in a.steps.split(","))
        steps = {"warmup_steps": w, "horizon_steps": h}
    if a.out is None:
        ap.error("--out is required (or --tables-from)")
    budgets = sorted(int(b) for b in a.budgets.split(","))
    a.out.mkdir(parents=True, exist_ok=False)
    cfg = PipelineConfig(quick=False)
    twin = cfg.scenario("sumo-twin").replace(**steps)

    tuned: dict[str, list[float]] = {}
    train_s: dict[str, float] = {}
    for method, target in (("twin", twin), ("robust", robust_ensemble(twin, BRAKE_WEIGHT, members=a.members))):
        t0 = time.perf_counter()
        r = ringsumo.optimize(target, CONTROLLER, budget=a.budget_internal, progress=True)
        train_s[method] = time.perf_counter() - t0
        tuned[method] = [float(x) for x in r.x]
        print(f"({method}) {CONTROLLER}: {train_s[method]:.1f} s, params {tuned[method]}", flush=True)

    record: list[dict] = []
    for k, (label, overrides) in enumerate(SETTINGS):
        sc = stress_scenario(cfg, overrides).replace(name=f"insumo{k}", **steps)
        if "n_vehicles" in overrides:  # stress_scenario keeps the twin's ring length with more vehicles
            overrides = {**overrides, "ring_length": sc.length}
        overrides = {**overrides, **steps}
        run_dir = a.out / f"search{k}"
        argv = ["optimize", "--in", "sumo", "--scenario", "sumo-twin", *set_args(overrides)]
        argv += ["--controller", CONTROLLER, "--budget", str(budgets[-1]), "--seeds", a.train_seeds + ","]
        argv += ["--workers", str(a.workers), "--out", str(run_dir)]
        argv += ["--popsize", str(a.popsize)] if a.popsize else []
        print("ringsumo " + " ".join(argv), flush=True)
        status = ringsumo_main(argv)
        if status not in (0, 1):  # 1: the best candidate collides (a finding of the table)
            raise SystemExit(f"ringsumo optimize --in sumo exited {status}")
        res = json.loads((run_dir / "results.json").read_text())
        if budgets[0] < res["popsize"]:
            raise SystemExit(f"budget {budgets[0]} is less than one generation ({res['popsize']} candidates)")
        assert res["scenario"] == "sumo-twin" and res["sumo_setting"] == sc.sumo.label()
        insumo = {f"in SUMO, {b}": best_within(res, b) for b in budgets}

        d = netgen.write_scenario_files(sc, a.out / "sumo", f"insumo{k}")["sumocfg"].parent
        seeds = list(range(a.seeds if sc.sumo.stochastic else 1))
        write_seed_configs(sc, d, seeds)
        methods = [
            ("twin", CONTROLLER, tuned["twin"], train_s["twin"], None),
            ("robust", CONTROLLER, tuned["robust"], train_s["robust"], None),
            ("robust", f"{CONTROLLER}{SAFETY_SUFFIX}", tuned["robust"], train_s["robust"], None),
            *((m, CONTROLLER, c["params"], c["train_s"], c) for m, c in insumo.items()),
        ]
        for method, name, params, wall, c in methods:
            s = replicate(sc, {name: params}, d, seeds, workers=a.workers).to_json()["summary"][name]
            record.append(
                {"setting": label, "method": method, "controller": name, "params": params, "train_s": wall}
                | ({} if c is None else {"candidates": c["candidates"], "train_seed_gain": c["train_seed_gain"]})
                | s
            )
            print(row(record[-1]), flush=True)
        popsize = res["popsize"]

    meta = {
        "budgets": budgets,
        "budget_internal": a.budget_internal,
        "popsize": popsize,
        "train_seeds": a.train_seeds,
        "seeds": a.seeds,
        "tuned": tuned,
        "train_s": train_s,
    }
    (a.out / "study.json").write_text(json.dumps({**meta, "cells": record}, indent=1))
    md = render(meta, record)
    (a.out / "study.md").write_text(md)
    print(md)


def row(c: dict) -> str:
    """One cell of the table: a method's controller under a setting."""
    ci = "-" if c["ci_low"] is None else f"[{c['ci_low']:+.3f}, {c['ci_high']:+.3f}]"
    train_gain = fmt(c["train_seed_gain"], "+.3f") if "candidates" in c else "-"
    return (
        f"| {c['setting']} | {c['controller']} | {c['method']} | {c['n_seeds']} | {fmt(c['mean_gain'], '+.3f')} | "
        f"{ci} | {train_gain} | {fmt(c['min_gap'], '.2f')} | {fmt(c['min_ttc_s'], '.2f')} | {c['collisions']} | "
        f"{c['hard_brakings']} | {c['train_s']:.0f} | {c['verdict']} |"
    )


def render(meta: dict, record: list[dict]) -> str:
    """study.md: the table, the settings, and (b) against (c) per setting and budget (the issue's targets)."""
    budgets = meta["budgets"]
    head = (
        "| SUMO drivers | controller | tuned | seeds | gain [m/s] | 95 % interval | gain on its train seeds [m/s] "
        "| min gap [m] | min TTC [s] | collisions | hard brakings | training [s] | verdict |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = []
    for label, _ in SETTINGS:
        cells = {r["method"]: r for r in record if r["setting"] == label and r["controller"] == CONTROLLER}
        b = cells["robust"]
        for m in (f"in SUMO, {x}" for x in budgets):
            c = cells[m]
            if b["mean_gain"] is None or c["mean_gain"] is None:
                continue
            gap, ratio = b["mean_gain"] - c["mean_gain"], c["train_s"] / b["train_s"]
            lines.append(
                f"- {label}, (c) at {c['candidates']} candidates: (b) minus (c) {gap:+.3f} m/s (no more than 0.3 "
                f"m/s below: {'yes' if gap >= -0.3 else 'no'}); (c)'s training {c['train_s']:.0f} s is "
                f"{ratio:.1f} x (b)'s {b['train_s']:.0f} s (at least 20 x: {'yes' if ratio >= 20 else 'no'})"
            )
    settings = (
        f"(a) and (b): {meta['budget_internal']} rollouts a search, (b) with brake_weight {BRAKE_WEIGHT:g} s^4/m^2. "
        f"(c): `ringsumo optimize --in sumo`, CMA-ES from FollowerStopper's default start, popsize "
        f"{meta['popsize']}, train seeds {meta['train_seeds']} (the first only where SUMO draws no random number), "
        f"budgets {', '.join(map(str, budgets))} candidates. Judged on seeds 0 .. {meta['seeds'] - 1}."
    )
    rows = [row(c) for c in record]
    return f"{head}\n" + "\n".join(rows) + f"\n\n{settings}\n\n" + "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
