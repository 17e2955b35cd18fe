"""Running a sweep: one point (optimised or evaluated, optionally in SUMO), on a local process pool or Dask,
appending every finished point to points.jsonl so that an interrupted sweep resumes."""

from __future__ import annotations

import json
import logging
import os
import time
import traceback
from pathlib import Path

import numpy as np

from ..errors import ConfigError, signal_name
from ..io import to_json, write_json, write_results
from ..models.controllers import get_controller
from ..parallel import map_unordered
from ..progress import Task, shown
from .grid import GridPoint, points, scenario_of
from .outputs import plot_penetration, read_rows, robustness, write_table
from .spec import load_sweep

_log = logging.getLogger(__name__)
STABILITY_MAX_N = 300  # [-] beyond this a ring with AVs may need dense eigenvalues, O(n^3): not per point


def stability_fields(sc, controller: str, params, av_idx) -> dict:
    """The linear stability of the point's uniform flow (ringsumo.linear_stability): verdict, growth rate and
    wave number of the least stable mode, or why there is none (no equilibrium under the controller)."""
    from ..errors import ConfigError
    from ..linear_stability import analyse

    none = {"stable": None, "growth_rate_per_s": None, "wave_number": None}
    if sc.n_vehicles > STABILITY_MAX_N and controller != "none":
        return {**none, "stability_note": f"not analysed: {sc.n_vehicles} vehicles with AVs (dense, O(n^3))"}
    try:
        r = analyse(sc, controller, params, av_idx)
    except ConfigError as e:
        return {**none, "stability_note": str(e)}
    return {"stable": r.stable, "growth_rate_per_s": r.growth_rate_per_s, "wave_number": r.wave_number}


def run_point(point: GridPoint | dict) -> dict:
    """Optimise or evaluate one grid point (and validate it in SUMO if asked). Never raises: errors become rows."""
    t0 = time.perf_counter()
    pt = point if isinstance(point, GridPoint) else GridPoint.from_dict(point)
    row = {"id": pt.id, "controller": pt.controller, "n_av": pt.n_av, **pt.fields, "config": pt.to_dict()}
    try:
        from ..metrics import run_energy, summarize
        from ..ring import horizon_problem, run, warmup

        sc = scenario_of(pt)
        spec = get_controller(pt.controller)
        w = warmup(sc)
        base = run(sc, "none")
        row.update(
            penetration=pt.n_av / sc.n_vehicles,
            n_vehicles=sc.n_vehicles,
            ring_length=sc.length,
            baseline_mean_speed=float(base.v.mean()),
            baseline_flow_veh_per_h=sc.n_vehicles / sc.flow_length * float(base.v.mean()) * 3600,
            av_indices=[int(i) for i in w.av_idx],
            warmup_first_collision=w.first_collision,
        )
        if pt.mode == "optimize":
            from ringsumo.optimizer import minimize

            problem = horizon_problem(sc, spec.name, w.av_idx)
            options = {"budget": pt.budget} if pt.method == "global" else {"starts": pt.starts}
            best = minimize(problem, pt.method, seed=pt.seed, maxiter=pt.maxiter, **options)
            params = best.params
            row.update(objective=best.objective, n_evals=best.n_evals, optimizer_message=best.message)
        else:
            params = np.asarray(pt.params, dtype=float)
            if sc.av_policy == "per-av":  # one vector given in the sweep file, the same for every AV
                params = np.tile(params, len(w.av_idx))
        r = run(sc, spec.name, params)
        m = summarize(r.v, r.gaps, sc.flow_length, sc.n_vehicles)
        e = run_energy(r, base)
        row.update(
            params=[float(x) for x in params],
            mean_speed=m["mean_speed"],
            flow_veh_per_h=m["flow_veh_per_h"],
            min_gap=m["min_gap"],
            collisions=m["collisions"]["count"],
            gain_mps=m["mean_speed"] - row["baseline_mean_speed"],
            fuel_l_per_100km=e["fuel_l_per_100km"]["all"],
            fuel_saving_percent=e["saving_vs_no_control"]["fuel_percent"],
        )
        row.update(stability_fields(sc, spec.name, params, w.av_idx))
        if pt.validate:
            row.update(sumo_fields(sc, spec.name, params))
        # a point whose result crashed (internally or in SUMO) is kept in the table but not in the curves
        row["valid"] = row["collisions"] == 0 and row.get("sumo_safe", True)
        row["status"] = "ok"
    except Exception as e:  # recorded, the sweep goes on
        row.update(status="error", error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc(limit=3))
    row["wall_s"] = time.perf_counter() - t0
    return row


def sumo_fields(sc, controller: str, params) -> dict:
    """A validated point's SUMO columns: the controller and no control validated in SUMO and, where the
    scenario's [sumo] table gives seeds, SUMO over them, paired, the gain with its interval (in this worker)."""
    import tempfile

    from ..sumo import netgen
    from ..sumo.validate import validate

    row: dict = {}
    with tempfile.TemporaryDirectory() as d:
        files = netgen.write_scenario_files(sc, d, "net")
        v = validate(sc, controller, params, files["sumocfg"].parent)
        vb = validate(sc, "none", np.zeros(0), files["sumocfg"].parent)
        if sc.sumo.seeds:
            from ..sumo.replicate import replicate

            rep = replicate(sc, {controller: params}, files["sumocfg"].parent, sc.sumo.seeds)
            g = rep.summaries[controller]
            row.update(
                sumo_setting=sc.sumo.label(),
                sumo_seeds=len(sc.sumo.seeds),
                sumo_deterministic=rep.deterministic,
                sumo_gain_mean=g.mean_gain,
                sumo_gain_ci_low=g.ci_low,
                sumo_gain_ci_high=g.ci_high,
                sumo_gain_worst=g.worst_gain,
                sumo_min_gap=g.min_gap,
                sumo_min_ttc_s=g.min_ttc_s,
                sumo_seed_collisions=g.collisions,
                sumo_hard_brakings=g.hard_brakings,
                sumo_verdict=g.verdict,
            )
    row.update(
        sumo_mean_speed=v.sumo["mean_speed"] if v.sumo else None,
        sumo_fuel_l_per_100km=v.energy["sumo"]["fuel_l_per_100km"]["all"] if v.energy else None,
        sumo_baseline_mean_speed=vb.sumo["mean_speed"] if vb.sumo else None,
        sumo_collisions=v.collisions,
        sumo_teleports=v.teleports,
        sumo_safe=v.safe,
        sumo_failures=v.failures,
        sumo_max_position_diff_m=v.max_position_diff_m,
    )
    return row


def _terminate_partial_line(jsonl: Path):
    """An interrupted write leaves a line without its newline: end it, so the next row starts a line of its own."""
    if jsonl.exists() and jsonl.stat().st_size:
        with open(jsonl, "rb") as f:
            f.seek(-1, os.SEEK_END)
            last = f.read(1)
        if last != b"\n":
            with open(jsonl, "ab") as f:
                f.write(b"\n")


def run_sweep(path, out, workers: int | None = None, progress: bool = False) -> dict:
    """Run the sweep file ``path`` into ``out`` (resuming the points a previous run there finished): the
    summary, also written as summary.json. ``progress``: show it on stderr (ringsumo.progress.shown)."""
    with shown(progress):
        return _run_sweep(path, out, workers)


def _run_sweep(path, out, workers: int | None) -> dict:
    spec = load_sweep(path)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # also a file standing where the directory should be
        raise ConfigError("out", f"cannot create the sweep directory {out}: {e.strerror}") from None
    meta = out / "sweep.json"
    if meta.exists():
        prev = json.loads(meta.read_text())
        if prev.get("digest") != spec.digest():
            raise ConfigError("out", f"{out} holds a different sweep; choose a new directory")
    else:
        write_json(meta, {"digest": spec.digest(), "file": str(path), "spec": spec.to_dict()})
    jsonl = out / "points.jsonl"
    done = {i: r for i, r in read_rows(jsonl).items() if r.get("status") == "ok"}
    _terminate_partial_line(jsonl)
    all_points = points(spec)
    todo = [p for p in all_points if p.id not in done]
    _log.info(f"sweep: {len(all_points)} points, {len(done)} already finished, {len(todo)} to run")
    t0 = time.perf_counter()
    rows = list(done.values())
    interrupted = None
    if todo:
        results = map_unordered(
            run_point, todo, workers or spec.workers, spec.scheduler, field="sweep.scheduler", pool_for_one=True
        )
        try:
            with open(jsonl, "a") as f, Task(_log, "sweep", len(all_points), "points") as task:
                task.update(len(rows))
                for row in results:
                    f.write(json.dumps(json.loads(to_json(row))) + "\n")
                    f.flush()
                    os.fsync(f.fileno())
                    rows.append(row)
                    task.update(
                        len(rows),
                        f"  [{len(rows)}/{len(all_points)}] {row['controller']} n_av={row['n_av']} "
                        + (f"mean speed {row['mean_speed']:.3f} m/s" if row["status"] == "ok" else row["error"]),
                    )
        except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: stop the points, then write what finished
            interrupted = e
        finally:
            results.close()  # stops the workers still running (an interrupt) or closes the Dask client
    wall = time.perf_counter() - t0
    latest = read_rows(jsonl)  # the latest row of a point supersedes a failed earlier attempt
    rows = [latest[p.id] for p in all_points if p.id in latest]
    write_table(out / "points.csv", rows)
    failed = [{"id": r["id"], "error": r.get("error")} for r in rows if r["status"] != "ok"]
    if interrupted is None:
        failed += [{"id": p.id, "error": "no result recorded"} for p in all_points if p.id not in latest]
    summary = {
        "points": len(all_points),
        "ok": sum(r["status"] == "ok" for r in rows),
        "failed": failed,
        "invalid": [
            {
                "id": r["id"],
                "controller": r["controller"],
                "n_av": r["n_av"],
                "collisions": r.get("collisions"),
                "sumo_failures": r.get("sumo_failures"),
            }
            for r in rows
            if r["status"] == "ok" and not r.get("valid", True)
        ],
        "wall_s": wall,
        "interrupted": interrupted is not None,  # rerun the same command to run the points still missing
        "interrupted_by": signal_name(interrupted) if interrupted is not None else None,
        "missing": [p.id for p in all_points if p.id not in latest],
    }
    if spec.robustness and spec.mode == "optimize":
        summary["robustness"] = robustness(rows, out)
    plot_penetration(rows, out / "penetration.png")
    write_results(out, summary, "summary.json")
    if interrupted is not None:
        raise interrupted  # the tables hold what finished; the caller still learns that it was stopped
    return summary
