"""``ringsumo pipeline``: reproduce Table 1, validate in SUMO on sumo-twin, transfer and integrator sensitivity.

Part of the CLI layer. Every stage records whether it passed and why not; the command exits 0 only when all did.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import jobs, plots
from .errors import ignore_sigint, signal_name, terminate_children
from .io import OutputDir, atomic_write_text, write_json, write_results
from .metrics import run_energy
from .models.controllers import CONTROLLERS
from .progress import Task, from_workers, shown, worker_init
from .ring import run
from .scenario import BUILTINS, FLAVOURS, Scenario

_log = logging.getLogger(__name__)

# Keane & Gao, Table 1 and text: average speed [m/s]
PAPER_TABLE1 = {
    "no control": 11.38,
    "FS optimised": 14.52,
    "linear optimised": 14.41,
    "IDM optimised": 14.47,
    "FS default": 14.06,
}
FIXED_TOL = 0.005  # the fixed rows must match to +-0.005 m/s
OPTIMISED_SLACK = 0.01  # an optimised row must reach at least the paper's value minus this
TWIN_FS_SUMO_MIN = 14.0  # FS optimised on sumo-twin must give at least this in SUMO [m/s]
TWIN_MEAN_SPEED_TOL = 0.01  # [m/s] internal (flavour sumo) and SUMO must agree on the mean speed
OPTIMISED = ("fs", "linear", "idm")
SENSITIVITY_DT = (0.05, 0.1, 0.25)


# --quick: each geometry's short run. A ring's is long enough for a wave to form, short enough for a smoke run;
# a road's holds one slow-down of the leader.
QUICK: dict[str, dict[str, float]] = {
    "ring": {"warmup_steps": 8000, "horizon_steps": 800},
    "road": {"horizon_steps": 480, "leader_cruise_s": 20.0},
}


@dataclass(frozen=True)
class PipelineConfig:
    quick: bool = False
    maxiter: int = 200
    method: str = jobs.DEFAULT_METHOD  # how every controller is optimised (jobs.METHODS)
    budget: int | None = None  # rollouts of the global search
    seed: int = 0

    def optimize(self, sc: Scenario, controller: str):
        budget = min(self.budget or 10**9, 120) if self.quick else self.budget  # quick: 5 generations
        opts = jobs.OptimizeOptions(method=self.method, budget=budget, seed=self.seed, maxiter=self.iterations)
        return jobs.optimize_scenario(sc, controller, opts)

    def scenario(self, name: str) -> Scenario:
        sc = BUILTINS[name]
        return sc.replace(**QUICK[sc.geometry]) if self.quick else sc

    @property
    def sensitivity_dts(self):
        return (0.25,) if self.quick else SENSITIVITY_DT

    @property
    def iterations(self) -> int:
        return 3 if self.quick else self.maxiter


class Stage:
    def __init__(self, name: str):
        self.name = name
        self.failures: list[str] = []
        self.t0 = time.perf_counter()
        _log.info(f"== stage: {name}")

    def check(self, ok: bool, why: str):
        if not ok:
            self.failures.append(why)
            _log.warning(f"  FAIL: {why}")

    def record(self) -> dict:
        return {"passed": not self.failures, "failures": self.failures, "wall_s": time.perf_counter() - self.t0}


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def stage_reproduce(cfg: PipelineConfig, out: Path) -> dict:
    st = Stage("reproduce Table 1 on `paper` (forward Euler, dt 0.25 s)")
    sc = cfg.scenario("paper")
    rows, params = {}, {}
    r_none = run(sc, "none")
    rows["no control"] = float(r_none.v.mean())
    r_def = run(sc, "fs", CONTROLLERS["fs"].default_params)
    rows["FS default"] = float(r_def.v.mean())
    optim = {}
    for c in OPTIMISED:
        o = cfg.optimize(sc, c)
        optim[c] = o.to_json()
        params[c] = o.params
        rows[f"{'FS' if c == 'fs' else 'linear' if c == 'linear' else 'IDM'} optimised"] = o.mean_speed
        _log.info(f"  {c}: {o.mean_speed:.4f} m/s after {o.n_evals} evaluations, {o.wall_s:.1f} s")
    r_opt = run(sc, "fs", params["fs"])
    # the fuel column (issue 23): each row's run, its fuel over the horizon (ringsumo.metrics.run_energy)
    runs = {"no control": r_none, "FS default": r_def, "FS optimised": r_opt}
    runs.update({f"{'linear' if c == 'linear' else 'IDM'} optimised": run(sc, c, params[c]) for c in ("linear", "idm")})
    fuel = {k: run_energy(r, r_none)["fuel_l_per_100km"]["all"] for k, r in runs.items()}
    plots.spacetime(
        out / "fig1_no_control.png",
        r_none.ring_x,
        r_none.v,
        sc.length,
        r_none.av_idx,
        f"Fig. 1: no control ({rows['no control']:.2f} m/s)",
        dt=sc.dt,
    )
    plots.spacetime(
        out / "fig2_fs_default.png",
        r_def.ring_x,
        r_def.v,
        sc.length,
        r_def.av_idx,
        f"Fig. 2: FS, default parameters ({rows['FS default']:.2f} m/s)",
        dt=sc.dt,
    )
    plots.spacetime(
        out / "fig3_fs_optimised.png",
        r_opt.ring_x,
        r_opt.v,
        sc.length,
        r_opt.av_idx,
        f"Fig. 3: FS, optimised parameters ({rows['FS optimised']:.2f} m/s)",
        dt=sc.dt,
    )
    plots.timeseries(
        out / "fs_optimised_timeseries.png", r_opt.v, r_opt.gaps, sc.dt, list(r_opt.av_idx), "paper: FS optimised"
    )
    order = ["no control", "FS optimised", "linear optimised", "IDM optimised", "FS default"]
    table = []
    for k in order:
        paper = PAPER_TABLE1[k]
        ours = rows[k]
        if not cfg.quick:
            if k in ("no control", "FS default"):
                st.check(abs(ours - paper) <= FIXED_TOL, f"Table 1 '{k}': {ours:.4f} m/s, paper {paper} +- {FIXED_TOL}")
            else:
                st.check(
                    ours >= paper - OPTIMISED_SLACK,
                    f"Table 1 '{k}': {ours:.4f} m/s < paper {paper} - {OPTIMISED_SLACK}",
                )
        table.append(
            {
                "row": k,
                "paper_mps": paper,
                "ours_mps": ours,
                "difference_mps": ours - paper,
                "fuel_l_per_100km": fuel[k],
            }
        )
    md = _md_table(
        ["", "paper [m/s]", "ringsumo [m/s]", "difference", "fuel [l/100 km]"],
        [
            (
                t["row"],
                f"{t['paper_mps']:.2f}",
                f"{t['ours_mps']:.4f}",
                f"{t['difference_mps']:+.4f}",
                f"{fuel[t['row']]:.3f}",
            )
            for t in table
        ],
    )
    atomic_write_text(out / "table1.md", md + "\n")
    write_json(out / "table1.json", {"scenario": sc.to_dict(), "rows": table, "optimisations": optim})
    return {
        **st.record(),
        "table": table,
        "table_md": md,
        "optimisations": optim,
        "params": {c: [float(x) for x in p] for c, p in params.items()},
    }


def twin_optimise(controller: str, cfg: PipelineConfig, out: Path) -> dict:
    """One controller optimised on sumo-twin: a task of its own, so that the validate stage and the stress
    settings start as soon as the optimisations they need are done (and the two workers share them)."""
    t0 = time.perf_counter()
    o = cfg.optimize(cfg.scenario("sumo-twin"), controller)
    return {
        "passed": True,
        "failures": [],
        "wall_s": time.perf_counter() - t0,
        "controller": controller,
        "params": [float(x) for x in o.params],
        "optimisation": o.to_json(),
    }


def stage_validate(cfg: PipelineConfig, out: Path, *optimised: dict) -> dict:
    """The controllers optimised on sumo-twin (``optimised``: the twin_optimise records) in both simulators."""
    st = Stage("validate on `sumo-twin` in SUMO (flavour sumo)")
    sc = cfg.scenario("sumo-twin")
    sumo_dir = out / "sumo" / sc.name
    from .sumo import netgen

    netgen.write_scenario_files(sc, out / "sumo", sc.name)
    results = {}
    # figures: only the ones the report shows (each costs about 0.6 s of the pipeline's 45)
    base = jobs.validate_scenario(sc, "none", np.zeros(0), out, figures=False, stem="twin_none_", sumo_dir=sumo_dir)
    results = {"none": base}
    records = {"none": base.to_json()}
    for o in optimised:
        c = o["controller"]
        results[c] = jobs.validate_scenario(
            sc, c, np.asarray(o["params"]), out, figures=c == "fs", stem=f"twin_{c}_", sumo_dir=sumo_dir
        )
        records[c] = {**results[c].to_json(), "optimisation": o["optimisation"]}
    rows = []
    b_int = base.internal["mean_speed"] if base.internal else float("nan")
    b_sumo = base.sumo["mean_speed"] if base.sumo else float("nan")
    # SUMO's own fuel (issue 23), and its saving over SUMO's none row
    b_fuel = base.energy["sumo"]["fuel_l_per_100km"]["all"] if base.energy else float("nan")
    for c, res in results.items():
        st.check(res.safe, f"sumo-twin {c}: " + "; ".join(res.failures))
        if res.internal is None or res.sumo is None:
            continue
        mi, ms = res.internal["mean_speed"], res.sumo["mean_speed"]
        fuel = res.energy["sumo"]["fuel_l_per_100km"]["all"] if res.energy else float("nan")
        # the same dynamics: SUMO must confirm the internal result (trajectory agreement itself is reported)
        st.check(
            abs(mi - ms) <= TWIN_MEAN_SPEED_TOL,
            f"sumo-twin {c}: SUMO mean speed {ms:.4f} differs from internal {mi:.4f} by more than "
            f"{TWIN_MEAN_SPEED_TOL}",
        )
        rows.append(
            (
                c,
                f"{mi:.4f}",
                f"{ms:.4f}",
                f"{mi - b_int:+.3f}",
                f"{ms - b_sumo:+.3f}",
                f"{fuel:.3f}",
                f"{100.0 * (1.0 - fuel / b_fuel):+.1f} %",
                f"{res.max_position_diff_m:.2e}",
                f"{res.max_speed_diff_mps:.2e}",
                res.collisions,
                res.teleports,
            )
        )
    fs_sumo = results["fs"].sumo if "fs" in results else None
    if not cfg.quick and fs_sumo is not None:
        st.check(
            fs_sumo["mean_speed"] >= TWIN_FS_SUMO_MIN,
            f"sumo-twin FS optimised gives {fs_sumo['mean_speed']:.3f} m/s in SUMO < {TWIN_FS_SUMO_MIN}",
        )
    md = _md_table(
        [
            "controller",
            "internal [m/s]",
            "SUMO [m/s]",
            "gain internal",
            "gain SUMO",
            "SUMO fuel [l/100 km]",
            "fuel saving SUMO",
            "max |dx| [m]",
            "max |dv| [m/s]",
            "collisions",
            "teleports",
        ],
        rows,
    )
    atomic_write_text(out / "sumo_twin_validation.md", md + "\n")
    return {
        **st.record(),
        "table_md": md,
        "results": {c: {k: v for k, v in r.items() if k != "table_md"} for c, r in records.items()},
    }


def stage_transfer(cfg: PipelineConfig, out: Path, reproduce: dict) -> dict:
    st = Stage("transfer `paper`-optimised parameters to SUMO")
    paper_params = reproduce["params"]
    sc = cfg.scenario("paper")
    from .sumo import netgen

    sumo_dir = out / "sumo" / sc.name
    netgen.write_scenario_files(sc, out / "sumo", sc.name)
    results = {}
    for c, p in [("none", np.zeros(0))] + [(c, np.asarray(paper_params[c])) for c in OPTIMISED if c in paper_params]:
        res = jobs.validate_scenario(sc, c, p, out, figures=c == "fs", stem=f"transfer_{c}_", sumo_dir=sumo_dir)
        st.check(res.safe, f"paper in SUMO, {c}: " + "; ".join(res.failures))
        results[c] = res.to_json()
    rows = [
        (
            c,
            f"{r['internal']['mean_speed']:.4f}",
            f"{r['sumo']['mean_speed']:.4f}",
            f"{r['sumo']['min_speed']:.2f}",
            f"{r['sumo']['per_vehicle_speed_std_mean']:.3f}",
            r["collisions"],
        )
        for c, r in results.items()
        if r["internal"] is not None
    ]
    md_transfer = _md_table(
        [
            "controller",
            "internal, forward Euler [m/s]",
            "SUMO [m/s]",
            "SUMO min speed [m/s]",
            "SUMO speed std per vehicle [m/s]",
            "collisions",
        ],
        rows,
    )
    atomic_write_text(out / "transfer.md", md_transfer + "\n")
    return {
        **st.record(),
        "transfer_md": md_transfer,
        "transfer": {c: {k: v for k, v in r.items() if k != "table_md"} for c, r in results.items()},
    }


# -- the ring-road transfer: three pieces that run as soon as what they need exists, and their table --------
def _road_deploy(cfg: PipelineConfig, out: Path, jobs_list) -> dict:
    """Run (scenario, controller, params, trained_on, stem) in both simulators; the simulators must agree (the
    sumo flavour is SUMO's step); what a transfer does to safety is a finding for the table, not a failure."""
    from .sumo import netgen

    st = Stage(f"road transfer: {len(jobs_list)} run(s) in both simulators")
    runs = {}
    for sc, c, params, trained_on, stem in jobs_list:
        sumo_dir = out / "sumo" / f"road_stage_{sc.name}"
        if not (sumo_dir / f"{netgen.NET_NAME}.sumocfg").exists():
            netgen.write_scenario_files(sc, out / "sumo", f"road_stage_{sc.name}")
        res = jobs.validate_scenario(sc, c, params, out, figures=stem == "road_fs_", stem=stem, sumo_dir=sumo_dir)
        st.check(res.compared and bool(res.agree), f"{sc.name} {c} ({trained_on}): simulators disagree")
        record = {k: v for k, v in res.to_json().items() if k != "table_md"}
        runs[f"{c}, trained on {trained_on}, on {sc.name}"] = {**record, "trained_on": trained_on}
    return {**st.record(), "runs": runs}


def road_train(cfg: PipelineConfig, out: Path) -> dict:
    """Optimise every controller on the open road; run no control and the road's own optima there."""
    road = cfg.scenario("road")
    params = {c: cfg.optimize(road, c).params for c in OPTIMISED}
    part = _road_deploy(
        cfg,
        out,
        [(road, "none", np.zeros(0), "-", "road_none_")]
        + [(road, c, params[c], road.name, f"road_{c}_own_") for c in OPTIMISED],
    )
    return {**part, "road_params": {c: [float(x) for x in p] for c, p in params.items()}}


def road_to_twin(cfg: PipelineConfig, out: Path, trained: dict) -> dict:
    """The road's optima deployed on sumo-twin."""
    twin = cfg.scenario("sumo-twin")
    jobs_list = [(twin, c, np.asarray(p), "road", f"road_{c}_to_twin_") for c, p in trained["road_params"].items()]
    return _road_deploy(cfg, out, jobs_list)


def twin_to_road(cfg: PipelineConfig, out: Path, validate: dict) -> dict:
    """sumo-twin's optima (the validate stage's) deployed on the open road."""
    road = cfg.scenario("road")
    jobs_list = [(road, c, np.asarray(p), "sumo-twin", f"road_{c}_") for c, p in _twin_params(validate).items()]
    return _road_deploy(cfg, out, jobs_list)


PIPELINE_GIF_FRAMES = 100  # the pipeline's animation: README-sized, about 3 s of the pool's time (150 frames: 5 s)


def animate_twin_fs(cfg: PipelineConfig, out: Path, validate: dict) -> dict:
    """An animated GIF of the ring under the FollowerStopper optimised on sumo-twin (the validate stage's run,
    recomputed internally: the sumo flavour is SUMO's run to the bit), for the report and the README."""
    import tempfile

    from .animate import animate_npz
    from .trajectories import write_npz

    t0 = time.perf_counter()
    sc = cfg.scenario("sumo-twin")
    params = _twin_params(validate).get("fs")
    if params is None:
        return {"passed": True, "failures": [], "wall_s": 0.0, "gif": None}
    r = run(sc, "fs", params)
    with tempfile.TemporaryDirectory() as tmp:
        npz = write_npz(
            Path(tmp) / "trajectories.npz", r.ring_x, r.v, r.gaps, r.av_idx, sc.dt, sc.length, sc.warmup_steps,
            sc.warmup_steps,
        )  # fmt: skip
        every = max(1, -(-sc.horizon_steps // (PIPELINE_GIF_FRAMES - 1)))
        gif = animate_npz(npz, out / "twin_fs.gif", every=every, title="sumo-twin: FS optimised")
    _log.info(f"  twin_fs.gif: {gif['frames']} frames, {gif['bytes'] / 1e6:.2f} MB")
    return {"passed": True, "failures": [], "wall_s": time.perf_counter() - t0, "gif": Path(gif["path"]).name}


# -- the stress matrix: the controllers optimised on sumo-twin under SUMO drivers that are not the twin ----------
# (label, overrides of sumo-twin). The two-lane ring holds 82 vehicles on sumo-twin's ring length: 41 a lane,
# the twin's density on each lane.
STRESS_SETTINGS: tuple[tuple[str, dict], ...] = (
    ("twin", {}),
    ("IDM, speed_dev 0.1", {"sumo": {"speed_dev": 0.1}}),
    ("IDM, reaction 0.5 s", {"sumo": {"action_step_length": 0.5}}),
    ("EIDM", {"sumo": {"human_model": "eidm"}}),
    ("Krauss, sigma 0.5", {"sumo": {"human_model": "krauss", "sigma": 0.5}}),
    ("2 lanes, LC2013", {"sumo": {"lanes": 2, "lc_model": "LC2013"}, "n_vehicles": 82}),
)
STRESS_CONTROLLERS = ("fs", "linear", "idm", "pi")
STRESS_SEEDS = {False: 3, True: 2}  # seeds a stochastic setting runs (full run, quick run)


def stress_scenario(cfg: PipelineConfig, overrides: dict) -> Scenario:
    from .scenario import scenario_from_dict

    twin = cfg.scenario("sumo-twin")
    if "n_vehicles" in overrides:  # the same ring length, more vehicles
        overrides = {**overrides, "ring_length": twin.length}
    return scenario_from_dict(overrides, twin)


def stress_setting(index: int, cfg: PipelineConfig, out: Path, *optimised: dict) -> dict:
    """One setting of the stress matrix: every twin-optimised controller and no control over its seeds."""
    from .sumo import netgen
    from .sumo.replicate import SAFETY_SUFFIX, figure_cells, replicate, write_seed_configs

    t0 = time.perf_counter()
    label, overrides = STRESS_SETTINGS[index]
    sc = stress_scenario(cfg, overrides).replace(name=f"stress{index}")
    params = {o["controller"]: o["params"] for o in optimised}
    # every controller as tuned, and the same parameters inside the safety layer (ringsumo.models.safety): the
    # layer must not be the only thing that keeps a controller safe, so both are reported
    controllers = {c: params[c] for c in STRESS_CONTROLLERS if c in params}
    controllers |= {f"{c}{SAFETY_SUFFIX}": p for c, p in list(controllers.items())}
    sumo_dir = netgen.write_scenario_files(sc, out / "sumo", f"stress{index}")["sumocfg"].parent
    seeds = list(range(STRESS_SEEDS[cfg.quick]))
    write_seed_configs(sc, sumo_dir, seeds)
    rep = replicate(sc, controllers, sumo_dir, seeds)
    failures = [f"{label}, seed {r.seed}, {r.controller}: {r.error}" for r in rep.runs if not r.ok]
    # a controller failing under a setting is a finding of the table, not a failure of the stage; a SUMO run
    # that did not finish is recorded and the others go on
    return {
        "passed": True,
        "failures": [],
        "errors": failures,
        "label": label,
        "wall_s": time.perf_counter() - t0,
        "replication": rep.to_json(),
        "params": {c: [float(x) for x in p] for c, p in controllers.items()},
        "cells": figure_cells(rep, label),
    }


def stage_stress(out: Path, parts: list) -> dict:
    """The stress matrix's table, figure and record from its settings."""
    rows = []
    cells = []
    for part in parts:
        cells += part["cells"]
        rep = part["replication"]
        for c, s in rep["summary"].items():
            interval = "-" if s["ci_low"] is None else f"[{s['ci_low']:+.3f}, {s['ci_high']:+.3f}]"
            rows.append(
                (
                    part["label"],
                    c,
                    f"{s['n_seeds']}" + (" (det.)" if s["deterministic"] else ""),
                    "-" if s["baseline_mean_speed"] is None else f"{s['baseline_mean_speed']:.3f}",
                    "-" if s["mean_gain"] is None else f"{s['mean_gain']:+.3f}",
                    interval,
                    "-" if s["min_gap"] is None else f"{s['min_gap']:.2f}",
                    "-" if s["min_ttc_s"] is None else f"{s['min_ttc_s']:.2f}",
                    s["collisions"],
                    s["hard_brakings"],
                    s["lane_changes"],
                    "-" if s.get("safety_binds") is None else f"{100 * s['safety_binds']:.1f}",
                    s["verdict"],
                )
            )
    md = _md_table(
        [
            "SUMO drivers",
            "controller",
            "seeds",
            "no control [m/s]",
            "gain [m/s]",
            "95 % interval",
            "min gap [m]",
            "min TTC [s]",
            "collisions",
            "hard brakings",
            "lane changes",
            "cap held [% AV steps]",
            "verdict",
        ],
        rows,
    )
    atomic_write_text(out / "stress.md", md + "\n")
    plots.gain_intervals(out / "stress_gains.png", cells, "controllers optimised on sumo-twin, SUMO's drivers varied")
    errors = [e for p in parts for e in p["errors"]]
    return {
        "passed": True,
        "failures": [],
        "errors": errors,
        "stress_md": md,
        "settings": [{"label": p["label"], **p["replication"]} for p in parts],
        "params": parts[0]["params"] if parts else {},
        "wall_s": sum(p["wall_s"] for p in parts),
    }


def stage_road(out: Path, parts: list, validate: dict | None) -> dict:
    """The road stage's record and table from its pieces (sumo-twin's no-control run is the validate stage's)."""
    runs: dict = {}
    for part in parts:
        runs.update(part["runs"])
    if validate is not None and "none" in validate["results"]:
        runs["none, trained on -, on sumo-twin"] = {**validate["results"]["none"], "trained_on": "-"}
    base = {
        r["scenario"]: r["sumo"]["mean_speed"]
        for k, r in runs.items()
        if k.startswith("none,") and r.get("sumo") is not None
    }

    def rank(label: str):  # no control first, then the controllers in their usual order
        c = label.split(",")[0]
        return (c != "none", OPTIMISED.index(c) if c in OPTIMISED else -1, label)

    order = sorted(runs, key=rank)
    rows = []
    for label in order:
        res = runs[label]
        if res.get("internal") is None:
            continue
        on_road = bool(res["internal"].get("platoon"))
        amp = [res[k].get("platoon", {}).get("amplification") for k in ("internal", "sumo")]
        b = base.get(res["scenario"])
        rows.append(
            (
                label.replace(", on", "; on"),
                f"{res['internal']['mean_speed']:.4f}",
                f"{res['sumo']['mean_speed']:.4f}",
                "-" if b is None else f"{res['sumo']['mean_speed'] - b:+.3f}",
                " / ".join("-" if a is None else f"{a:.3f}" for a in amp) if on_road else "-",
                f"{res['sumo']['min_gap']:.2f}",
                res["collisions"],
            )
        )
    md = _md_table(
        [
            "controller",
            "internal [m/s]",
            "SUMO [m/s]",
            "gain in SUMO",
            "amplification internal / SUMO",
            "SUMO min gap [m]",
            "collisions",
        ],
        rows,
    )
    atomic_write_text(out / "road_transfer.md", md + "\n")
    failures = [f for p in parts for f in p["failures"]]
    trained: dict = next((p["road_params"] for p in parts if "road_params" in p), {})
    return {
        "passed": not failures,
        "failures": failures,
        "wall_s": sum(p["wall_s"] for p in parts),
        "road_md": md,
        "road_params": trained,
        "runs": runs,
    }


def stage_sensitivity(cfg: PipelineConfig, out: Path) -> dict:
    """The paper's no-control baseline under each integrator and step, same physical warm-up and horizon."""
    st = Stage("integrator / dt sensitivity of the paper's baseline")
    sc = cfg.scenario("paper")
    sens = []
    for flavour in FLAVOURS:
        for dt in cfg.sensitivity_dts:
            k = 0.25 / dt
            # the havsim first-step quirk exists only in the paper's forward-Euler code
            s2 = sc.replace(
                flavour=flavour,
                dt=dt,
                warmup_steps=int(round(sc.warmup_steps * k)),
                horizon_steps=int(round(sc.horizon_steps * k)),
                stale_initial_headway=sc.stale_initial_headway and flavour == "forward-euler",
            )
            r = run(s2, "none")
            sens.append(
                {
                    "flavour": flavour,
                    "dt": dt,
                    "mean_speed": float(r.v.mean()),
                    "min_speed": float(r.v.min()),
                    "speed_std": float(r.v.std()),
                }
            )
            st.check(r.gaps.min() > 0, f"sensitivity {flavour} dt={dt}: collision (min gap {r.gaps.min():.3f} m)")
            _log.info(f"  sensitivity {flavour:15s} dt={dt:<5g} mean speed {sens[-1]['mean_speed']:.4f} m/s")
    md_sens = _md_table(
        ["flavour", "dt [s]", "mean speed [m/s]", "min speed [m/s]", "speed std [m/s]"],
        [
            (s["flavour"], s["dt"], f"{s['mean_speed']:.4f}", f"{s['min_speed']:.3f}", f"{s['speed_std']:.3f}")
            for s in sens
        ],
    )
    atomic_write_text(out / "sensitivity.md", md_sens + "\n")
    return {**st.record(), "sensitivity_md": md_sens, "sensitivity": sens}


def stage_stability(cfg: PipelineConfig, out: Path, reproduce: dict) -> dict:
    """Linear stability of the paper ring's uniform flow (ringsumo.linear_stability): no control and each
    controller optimised on it (the reproduce stage's), and no control under each flavour and step of the
    sensitivity stage (what the integrator does to the growth of a small perturbation). Instant: no run."""
    from . import linear_stability
    from .errors import ConfigError

    t0 = time.perf_counter()
    sc = cfg.scenario("paper")
    controllers: dict = {}
    rows = []
    for c, p in [("none", None)] + [(c, reproduce["params"][c]) for c in OPTIMISED if c in reproduce["params"]]:
        try:
            r = linear_stability.analyse(sc, c, p)
        except ConfigError as e:  # no uniform flow under this controller: a finding for the table
            controllers[c] = {"refused": str(e)}
            rows.append((c, "-", "-", "no equilibrium", "-", "-", "-"))
            continue
        controllers[c] = r.to_json()
        if c == "none":
            plots.eigenvalues(
                out / "stability_eigenvalues.png", r.eigenvalues, r.least_stable_eigenvalue, "paper, no control"
            )
        rows.append(
            (
                "no control" if c == "none" else f"{c} optimised",
                f"{r.equilibrium.speed_mps:.4f}",
                " ".join(f"{g:.3f}" for g in r.equilibrium.av_gap_m) or "-",
                "stable" if r.stable else "unstable",
                f"{r.growth_rate_per_s:+.3e}",
                str(r.wave_number),
                f"{r.continuous_growth_rate_per_s:+.3e}",
            )
        )
    integrator = []
    for flavour in FLAVOURS:
        for dt in SENSITIVITY_DT:
            s2 = sc.replace(flavour=flavour, dt=dt, stale_initial_headway=False)
            r = linear_stability.analyse(s2, "none")
            integrator.append(
                {
                    "flavour": flavour,
                    "dt": dt,
                    "stable": r.stable,
                    "growth_rate_per_s": r.growth_rate_per_s,
                    "continuous_growth_rate_per_s": r.continuous_growth_rate_per_s,
                    "wave_number": r.wave_number,
                }
            )
    md = _md_table(
        ["controller", "equilibrium [m/s]", "AV gap [m]", "verdict", "growth [1/s]", "waves", "ODE growth [1/s]"],
        rows,
    )
    by = {(i["flavour"], i["dt"]): i["growth_rate_per_s"] for i in integrator}
    md_int = _md_table(
        ["flavour"] + [f"dt {dt:g} s" for dt in SENSITIVITY_DT],
        [(f, *(f"{by[f, dt]:+.3e}" for dt in SENSITIVITY_DT)) for f in FLAVOURS],
    )
    ode = integrator[0]["continuous_growth_rate_per_s"]
    report = "\n".join(
        [
            "## 6. Linear stability of the paper ring",
            "",
            "The uniform flow at equilibrium linearised through the simulator's own partials (`ringsumo stability`):"
            " the growth rate of the least stable mode of one step (above 0: a small perturbation grows) and the"
            " number of waves around the ring of that mode; the controllers are the reproduce stage's optima.",
            "",
            md,
            "",
            f"No control under each flavour and step: growth rate [1/s] of the least stable mode (the ODE's"
            f" {ode:+.3e}; every flavour tends to it as dt -> 0):",
            "",
            md_int,
            "",
            "![eigenvalues, paper, no control](stability_eigenvalues.png)",
            "",
        ]
    )
    atomic_write_text(out / "stability.md", md + "\n\n" + md_int + "\n")
    return {
        "passed": True,
        "failures": [],
        "wall_s": time.perf_counter() - t0,
        "controllers": controllers,
        "integrator": integrator,
        "stability_md": md,
        "integrator_md": md_int,
        "report_md": report,
    }


def report_md(res: dict) -> str:
    """The report of the stages that finished (all of them, unless the run was interrupted)."""
    status = "PASSED" if res["passed"] else "FAILED"
    if res.get("interrupted"):
        status = f"INTERRUPTED by {res['interrupted_by']}"
    lines = [
        "# ringsumo pipeline report",
        "",
        f"{'quick smoke run (short horizons: numbers are not the paper result)' if res['quick'] else 'full run'}; "
        f"wall time {res['wall_s']:.1f} s; overall: **{status}**",
        "",
    ]
    if res.get("interrupted"):
        missing = [k for k in STAGES if k not in res]
        lines += [f"Interrupted before these stages finished: {', '.join(missing)}.", ""]
    if "reproduce" in res:
        lines += [
            "## 1. Reproduce: Table 1 of Keane & Gao on `paper` (forward Euler, dt 0.25 s)",
            "",
            res["reproduce"]["table_md"],
            "",
            "![Fig. 1](fig1_no_control.png)",
            "",
            "![Fig. 2](fig2_fs_default.png)",
            "",
            "![Fig. 3](fig3_fs_optimised.png)",
            "",
        ]
    if "validate" in res:
        lines += [
            "## 2. Validate: `sumo-twin` (human a = 0.8 m/s^2, SUMO's own IDM step) in SUMO through libsumo",
            "",
            "Controllers optimised in the internal simulator (flavour `sumo`), then deployed in SUMO. Gains are over"
            " each simulator's own no-control run.",
            "",
            res["validate"]["table_md"],
            "",
            "![FS on sumo-twin](twin_fs_spacetime_internal_vs_sumo.png)",
            "",
            "![The ring under FS optimised on sumo-twin](twin_fs.gif)",
            "",
        ]
    if "transfer" in res or "sensitivity" in res:
        lines += ["## 3. Transfer and integrator sensitivity", ""]
    if "transfer" in res:
        lines += [
            "Parameters optimised on `paper` (forward Euler) deployed in SUMO on the paper ring, where SUMO's IDM"
            " step gives no stop-and-go wave of its own:",
            "",
            res["transfer"]["transfer_md"],
            "",
        ]
    if "sensitivity" in res:
        lines += [
            "No-control mean speed of `paper` under each dynamics flavour and step (same physical warm-up and"
            " horizon):",
            "",
            res["sensitivity"]["sensitivity_md"],
            "",
        ]
    if "road" in res:
        lines += [
            "## 4. Beyond the ring: `sumo-twin` and the open road `road`, both ways, in both simulators",
            "",
            "The road: 41 vehicles with sumo-twin's drivers behind a first car that slows from 15 to 4 m/s and"
            " recovers, every 103 s. Each controller optimised on one geometry is deployed on the other (and on"
            " its own); gains are over each scenario's no-control run in SUMO; amplification is the last car's"
            " speed standard deviation over the leader's (below 1: the platoon damps the wave).",
            "",
            res["road"]["road_md"],
            "",
            "![FS optimised on sumo-twin, on the road](road_fs_spacetime_internal_vs_sumo.png)",
            "",
        ]
    if "stress" in res:
        lines += [
            "## 5. Stress: SUMO's drivers are not the model the controllers were optimised on",
            "",
            "The controllers optimised on `sumo-twin` (fs, linear, idm from stage 2, pi), deployed in SUMO under"
            " other driver settings, each over seeds, every controller paired with no control on the same seed"
            " and the same saved warm-up. Gain: mean over seeds of (controller minus no control) [m/s], with its"
            " 95 % interval (Student's t). A deterministic setting (SUMO draws no random number) runs once."
            " Verdict: `gain` (interval above 0), `no clear gain` (interval includes 0), `LOSS`, or `FAILS`"
            " (collisions).",
            "",
            res["stress"]["stress_md"],
            "",
            "![gains under each setting](stress_gains.png)",
            "",
        ]
        if res["stress"]["errors"]:
            lines += ["SUMO runs that did not finish: " + "; ".join(res["stress"]["errors"]), ""]
    if "stability" in res:
        lines += [res["stability"]["report_md"]]
    for name in STAGES:
        if name in res and res[name]["failures"]:
            lines += [f"**Stage {name} failed:** " + "; ".join(res[name]["failures"]), ""]
    return "\n".join(lines)


STAGES = ("reproduce", "validate", "transfer", "sensitivity", "road", "stress")
# The work as tasks: (function, the tasks whose results it takes). The stages are tasks of their own, except the
# road stage, whose three pieces start as soon as what each needs exists; on two cores that keeps both busy.
TWIN_TASKS = tuple(f"twin_{c}" for c in STRESS_CONTROLLERS)  # OPTIMISED's first, then pi (stress only)
TASKS: dict[str, tuple[Any, tuple[str, ...]]] = {
    **{f"twin_{c}": (functools.partial(twin_optimise, c), ()) for c in STRESS_CONTROLLERS},
    "reproduce": (stage_reproduce, ()),
    "validate": (stage_validate, tuple(f"twin_{c}" for c in OPTIMISED)),
    "sensitivity": (stage_sensitivity, ()),
    "road_train": (road_train, ()),
    "transfer": (stage_transfer, ("reproduce",)),
    "road_to_twin": (road_to_twin, ("road_train",)),
    "twin_to_road": (twin_to_road, ("validate",)),
    "animate": (animate_twin_fs, ("validate",)),
    **{f"stress_{i}": (functools.partial(stress_setting, i), TWIN_TASKS) for i in range(len(STRESS_SETTINGS))},
}
ROAD_TASKS = ("road_train", "road_to_twin", "twin_to_road")
STRESS_TASKS = tuple(f"stress_{i}" for i in range(len(STRESS_SETTINGS)))


def _worker_init(logs, level: int) -> None:
    """A pipeline worker: its log records go to the parent (ringsumo.progress.from_workers), and one thread
    for the compiled core. The workers already keep the cores busy; a batched loss spreading over both cores
    as well oversubscribes them (measured: 61 s instead of 4x s)."""
    import numba

    ignore_sigint()
    worker_init(logs, level)
    numba.set_num_threads(1)


def _run_tasks(cfg: PipelineConfig, out: Path, workers: int, done: dict) -> None:
    """Every task of TASKS, each once the tasks it needs are done; results into ``done`` as they finish (an
    interrupt leaves there what finished, and stops the running ones at once). Counted here, in the parent."""
    with Task(_log, "pipeline", len(TASKS), "tasks") as task:
        if workers <= 1:
            for name, (fn, needs) in TASKS.items():  # listed in an order that runs
                done[name] = fn(cfg, out, *(done[n] for n in needs))
                task.update(len(done), f"pipeline: {name} done ({len(done)}/{len(TASKS)} tasks)")
            return
        ctx = multiprocessing.get_context("spawn")  # fresh interpreters: no libsumo state is forked
        with from_workers(ctx) as logs:
            _in_pool(cfg, out, workers, done, ctx, logs, task)


def _in_pool(cfg: PipelineConfig, out: Path, workers: int, done: dict, ctx, logs, task: Task) -> None:
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=logs)
    futures: dict = {}
    try:
        while len(done) < len(TASKS):
            for name, (fn, needs) in TASKS.items():
                if name not in futures and all(n in done for n in needs):
                    futures[name] = ex.submit(fn, cfg, out, *(done[n] for n in needs))
            finished, _ = wait([f for k, f in futures.items() if k not in done], return_when=FIRST_COMPLETED)
            for name, f in futures.items():
                if f in finished:
                    done[name] = f.result()
                    task.update(len(done), f"pipeline: {name} done ({len(done)}/{len(TASKS)} tasks)")
    except KeyboardInterrupt:
        for name, f in futures.items():  # keep what finished, then stop the running ones at once
            if f.done() and not f.cancelled() and f.exception() is None:
                done[name] = f.result()
        terminate_children()
        raise
    finally:
        ex.shutdown(cancel_futures=True)


def _twin_params(validate: dict) -> dict:
    """The parameters each controller was optimised to on sumo-twin (the validate stage's runs)."""
    return {c: r["params"] for c, r in validate["results"].items() if c != "none" and "params" in r}


def run_pipeline(
    out,
    quick: bool = False,
    progress: bool = False,
    workers: int = 2,
    method: str = jobs.DEFAULT_METHOD,
    budget: int | None = None,
    seed: int = 0,
) -> int:
    """Run the five stages; with workers > 1 they share a process pool (the transfer to SUMO waits for Table 1,
    the ring-road transfer for sumo-twin's optimised parameters). Progress through the ``ringsumo.pipeline``
    logger (``progress``: on stderr, ringsumo.progress.shown), the workers' in this process."""
    with shown(progress):
        return _run_pipeline(out, quick, workers, method, budget, seed)


def _run_pipeline(out, quick: bool, workers: int, method: str, budget: int | None, seed: int) -> int:
    cfg = PipelineConfig(quick=quick, method=method, budget=budget, seed=seed)
    t0 = time.perf_counter()
    with OutputDir(out) as od:
        d = od.path
        write_json(
            d / "config.json",
            {
                **jobs.code_record(),
                "quick": quick,
                "method": method,
                "budget": budget,
                "seed": seed,
                "scenarios": {n: cfg.scenario(n).to_dict() for n in ("paper", "sumo-twin", "road")},
                "controllers": {c: {"x0": CONTROLLERS[c].x0, "bounds": CONTROLLERS[c].bounds} for c in OPTIMISED},
            },
        )
        for name in ("paper", "sumo-twin", "road"):
            atomic_write_text(d / f"scenario_{name}.toml", cfg.scenario(name).to_toml())
        res: dict[str, Any] = {"quick": quick}
        interrupted = None
        done: dict[str, Any] = {}
        try:
            _run_tasks(cfg, d, workers, done)
        except KeyboardInterrupt as e:
            interrupted = e
        for k in ("reproduce", "validate", "transfer", "sensitivity"):
            if k in done:
                res[k] = done[k]
        if "reproduce" in done:  # instant: in this process, from Table 1's optima
            res["stability"] = stage_stability(cfg, d, done["reproduce"])
        if "animate" in done:
            res["animation"] = done["animate"]["gif"]
        if all(k in done for k in ROAD_TASKS):
            res["road"] = stage_road(d, [done[k] for k in ROAD_TASKS], done.get("validate"))
        if all(k in done for k in STRESS_TASKS):
            res["stress"] = stage_stress(d, [done[k] for k in STRESS_TASKS])
        res["wall_s"] = time.perf_counter() - t0
        res["interrupted"] = interrupted is not None
        res["interrupted_by"] = signal_name(interrupted) if interrupted is not None else None
        res["stages_finished"] = [k for k in STAGES if k in res]
        res["passed"] = interrupted is None and all(res[k]["passed"] for k in STAGES)
        atomic_write_text(d / "report.md", report_md(res))
        write_results(d, res)
    if interrupted is not None:
        raise interrupted  # the output holds the finished stages; the command still exits as interrupted
    for k, key in (
        ("reproduce", "table_md"),
        ("validate", "table_md"),
        ("transfer", "transfer_md"),
        ("sensitivity", "sensitivity_md"),
        ("road", "road_md"),
        ("stress", "stress_md"),
    ):
        print(res[k][key])
        print()
    print(f"wrote {out}/report.md ({res['wall_s']:.1f} s)")
    failed = [k for k in STAGES if not res[k]["passed"]]
    for k in failed:
        print(f"stage {k} FAILED: " + "; ".join(res[k]["failures"]), file=sys.stderr)
    return 1 if failed else 0
