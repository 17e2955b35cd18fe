"""``ringsumo sweep FILE.toml``: a grid over penetration x controller x scenario fields, optimised (multi-start,
lockstep-batched) or evaluated at given parameters, optionally validated in SUMO; local process pool or Dask.

Part of the CLI layer. The sweep file:

    [sweep]
    scenario = "sumo-twin"          # built-in or TOML file: the base of every point
    controllers = ["fs", "idm"]
    n_av = [1, 2, 4, 8]             # AVs per ring (penetration = n_av / n_vehicles)
    av_placement = "even"           # even | random (av_seed) | tail-of-jam (one AV; with more, even)
    mode = "optimize"               # optimize | evaluate
    method = "local"                # local: multi-start L-BFGS-B | global: CMA-ES then L-BFGS-B (as `optimize`)
    starts = 2                      # local: the paper's x0 plus random starts, run in lockstep
    budget = 2000                   # global: rollouts per point
    maxiter = 60
    seed = 0
    validate = [1, 4]               # n_av values whose points are also run in SUMO (true: all, false: none)
    workers = 2                     # local processes; or
    scheduler = ""                  # a Dask scheduler address, e.g. "tcp://127.0.0.1:8786"
    robustness = true               # parameters optimised at each grid point, evaluated at the others

    [sweep.grid]                    # any scenario field (dotted for the IDM), a list of values each
    "human.a" = [0.8, 0.9]

    [sweep.params]                  # mode = "evaluate": the parameters of each controller
    fs = [1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 16.4, 1.0]

With ``av_policy = "per-av"`` (in the base scenario or the grid), optimised points give each AV its own
parameters; evaluate-mode parameters are one controller vector, used by every AV.

Results: ``points.jsonl`` (one line per finished point, appended as points finish, so an interrupted sweep
resumes without redoing them), ``points.csv`` (tidy: one row per point with the config that made it),
``robustness.csv`` and the plots. A point that fails is recorded with its error; the sweep goes on.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .ensemble import nest
from .errors import ConfigError
from .io import atomic_write_text, read_toml, stderr_progress, to_json, write_json
from .models.controllers import CONTROLLERS, get_controller
from .scenario import load_scenario, scenario_from_dict

SWEEP_KEYS = {
    "scenario",
    "controllers",
    "n_av",
    "av_placement",
    "mode",
    "method",
    "starts",
    "budget",
    "maxiter",
    "seed",
    "validate",
    "workers",
    "scheduler",
    "robustness",
    "grid",
    "params",
    "name",
}


@dataclass(frozen=True)
class SweepSpec:
    base: str
    controllers: tuple[str, ...]
    n_av: tuple[int, ...]
    av_placement: str = "even"
    mode: str = "optimize"
    method: str = "local"
    budget: int = 2000
    starts: int = 2
    maxiter: int = 60
    seed: int = 0
    validate: tuple[int, ...] = ()
    workers: int = 2
    scheduler: str = ""
    robustness: bool = True
    grid: tuple[tuple[str, tuple], ...] = ()
    params: dict = field(default_factory=dict)

    def digest(self) -> str:
        d = {
            k: getattr(self, k)
            for k in (
                "base",
                "controllers",
                "n_av",
                "av_placement",
                "mode",
                "starts",
                "maxiter",
                "seed",
                "grid",
                "params",
            )
        }
        if self.method != "local":  # (local sweeps keep the digest they had before the switch existed)
            d.update(method=self.method, budget=self.budget)
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=list).encode()).hexdigest()[:16]


def _err(fld, msg):
    raise ConfigError(f"sweep.{fld}", msg)


def load_sweep(path) -> SweepSpec:
    path = Path(path)
    data = read_toml(path, "sweep")
    s = data.get("sweep")
    if not isinstance(s, dict):
        raise ConfigError("sweep", "the file needs a [sweep] table")
    unknown = sorted(set(s) - SWEEP_KEYS)
    if unknown:
        _err(unknown[0], f"unknown key; allowed: {', '.join(sorted(SWEEP_KEYS))}")
    base = s.get("scenario", "paper")
    if str(base).endswith(".toml") and not Path(base).is_absolute():
        base = str(path.parent / base)
    load_scenario(base)  # a bad base fails here, before any work
    for key in ("controllers", "n_av"):
        if key in s and not isinstance(s[key], list):
            _err(key, f"must be a list (got {s[key]!r})")
    for key in ("params", "grid"):
        if key in s and not isinstance(s[key], dict):
            _err(key, f"must be a table (got {s[key]!r})")
    if "validate" in s and not isinstance(s["validate"], (bool, list)):
        _err("validate", f"must be true, false or a list of n_av values (got {s['validate']!r})")
    if not isinstance(s.get("seed", 0), int) or isinstance(s.get("seed", 0), bool):
        _err("seed", f"must be an integer (got {s.get('seed')!r})")
    ctrls = tuple(s.get("controllers", ["fs"]))
    for c in ctrls:
        if c not in CONTROLLERS or c == "none":
            _err("controllers", f"each must be one of fs, linear, idm (got {c!r})")
    n_av = tuple(s.get("n_av", [1]))
    if not n_av or not all(isinstance(k, int) and k >= 1 for k in n_av):
        _err("n_av", f"must be a list of integers >= 1 (got {list(n_av)!r})")
    mode = s.get("mode", "optimize")
    if mode not in ("optimize", "evaluate"):
        _err("mode", f"must be optimize or evaluate (got {mode!r})")
    params = dict(s.get("params", {}))
    if mode == "evaluate":
        for c in ctrls:
            if c not in params:
                _err(f"params.{c}", "mode = 'evaluate' needs the parameters of every controller")
            get_controller(c).check_params(params[c], f"sweep.params.{c}")
    grid = s.get("grid", {})
    if not isinstance(grid, dict):
        _err("grid", "must be a table of field = [values]")
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            _err(f"grid.{k}", "must be a non-empty list of values")
    val = s.get("validate", False)
    validate = n_av if val is True else () if val is False else tuple(val)
    method = s.get("method", "local")
    if method not in ("local", "global"):
        _err("method", f"must be local or global (got {method!r})")
    for key, lo in (("starts", 1), ("maxiter", 1), ("workers", 1), ("budget", 24)):
        v = s.get(key, SweepSpec.__dataclass_fields__[key].default)
        if not isinstance(v, int) or v < lo:
            _err(key, f"must be an integer >= {lo} (got {v!r})")
    spec = SweepSpec(
        base=str(base),
        controllers=ctrls,
        n_av=n_av,
        av_placement=s.get("av_placement", "even"),
        mode=mode,
        method=method,
        budget=s.get("budget", 2000),
        starts=s.get("starts", 2),
        maxiter=s.get("maxiter", 60),
        seed=s.get("seed", 0),
        validate=validate,
        workers=s.get("workers", 2),
        scheduler=str(s.get("scheduler", "")),
        robustness=bool(s.get("robustness", True)),
        grid=tuple((k, tuple(v)) for k, v in grid.items()),
        params=params,
    )
    for p in points(spec):  # every grid point must be a valid scenario: fail now, not in a worker
        scenario_of(p)
    return spec


def points(spec: SweepSpec) -> list[dict]:
    keys = [k for k, _ in spec.grid]
    combos = list(itertools.product(*[v for _, v in spec.grid])) or [()]
    out = []
    for c in spec.controllers:
        for k in spec.n_av:
            for combo in combos:
                fields = dict(zip(keys, combo, strict=True))
                p = {
                    "controller": c,
                    "n_av": k,
                    "fields": fields,
                    "base": spec.base,
                    "mode": spec.mode,
                    "av_placement": spec.av_placement,
                    "starts": spec.starts,
                    "maxiter": spec.maxiter,
                    "seed": spec.seed,
                    "params": spec.params.get(c),
                    "validate": k in spec.validate,
                }
                if spec.method != "local":
                    p.update(method=spec.method, budget=spec.budget)
                p["scenario_key"] = json.dumps(fields, sort_keys=True)
                p["id"] = hashlib.sha256(json.dumps(p, sort_keys=True).encode()).hexdigest()[:12]
                out.append(p)
    return out


def scenario_of(point: dict):
    base = load_scenario(point["base"])
    placement = point["av_placement"]
    if placement == "tail-of-jam" and point["n_av"] > 1:
        placement = "even"
    overrides = {"n_av": point["n_av"], "av_placement": placement, **nest(point["fields"], "sweep.grid")}
    sc = scenario_from_dict(overrides, base)
    return sc.replace(name=f"{base.name}-{point['id']}")


def run_point(point: dict) -> dict:
    """Optimise or evaluate one grid point (and validate it in SUMO if asked). Never raises: errors become rows."""
    t0 = time.perf_counter()
    row = {
        "id": point["id"],
        "controller": point["controller"],
        "n_av": point["n_av"],
        **point["fields"],
        "config": point,
    }
    try:
        from optimizer.multistart import multistart, random_starts

        from .metrics import summarize
        from .simulate import horizon_problem, run, warmup

        sc = scenario_of(point)
        spec = get_controller(point["controller"])
        w = warmup(sc)
        base = run(sc, "none")
        row.update(
            penetration=point["n_av"] / sc.n_vehicles,
            n_vehicles=sc.n_vehicles,
            ring_length=sc.length,
            baseline_mean_speed=float(base.v.mean()),
            baseline_flow_veh_per_h=sc.n_vehicles / sc.length * float(base.v.mean()) * 3600,
            av_indices=[int(i) for i in w.av_idx],
            warmup_first_collision=w.first_collision,
        )
        if point["mode"] == "optimize":
            problem = horizon_problem(sc, spec.name, w.av_idx)
            if point.get("method", "local") == "global":
                from optimizer.global_search import global_optimize

                best = global_optimize(problem, budget=point["budget"], seed=point["seed"], maxiter=point["maxiter"])
            else:
                starts = random_starts(problem.spec.bounds, point["starts"], point["seed"], problem.spec.x0)
                best, _ = multistart(problem, starts, maxiter=point["maxiter"])
            params = best.params
            row.update(objective=best.objective, n_evals=best.n_evals, optimizer_message=best.message)
        else:
            params = np.asarray(point["params"], dtype=float)
            if sc.av_policy == "per-av":  # one vector given in the sweep file, the same for every AV
                params = np.tile(params, len(w.av_idx))
        r = run(sc, spec.name, params)
        m = summarize(r.v, r.gaps, sc.length, sc.n_vehicles)
        row.update(
            params=[float(x) for x in params],
            mean_speed=m["mean_speed"],
            flow_veh_per_h=m["flow_veh_per_h"],
            min_gap=m["min_gap"],
            collisions=m["collisions"]["count"],
            gain_mps=m["mean_speed"] - row["baseline_mean_speed"],
        )
        if point["validate"]:
            import tempfile

            from .sumo import netgen
            from .sumo.validate import validate

            with tempfile.TemporaryDirectory() as d:
                files = netgen.write_scenario_files(sc, d, "net")
                v = validate(sc, spec.name, params, files["sumocfg"].parent)
                vb = validate(sc, "none", np.zeros(0), files["sumocfg"].parent)
            row.update(
                sumo_mean_speed=v.get("sumo", {}).get("mean_speed"),
                sumo_baseline_mean_speed=vb.get("sumo", {}).get("mean_speed"),
                sumo_collisions=v.get("collisions"),
                sumo_teleports=v.get("teleports"),
                sumo_passed=v["passed"],
                sumo_failures=v["failures"],
                sumo_max_position_diff_m=v.get("max_position_diff_m"),
            )
        # a point whose result crashed (internally or in SUMO) is kept in the table but not in the curves
        row["valid"] = row["collisions"] == 0 and row.get("sumo_passed", True)
        row["status"] = "ok"
    except Exception as e:  # recorded, the sweep goes on
        row.update(status="error", error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc(limit=3))
    row["wall_s"] = time.perf_counter() - t0
    return row


# -- execution -----------------------------------------------------------------------------------------
def _rows(jsonl: Path) -> dict:
    """The latest row of every point in the results file; a line cut by an interruption is ignored."""
    rows = {}
    if jsonl.exists():
        for line in jsonl.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # that point runs again
            rows[r["id"]] = r
    return rows


def _terminate_partial_line(jsonl: Path):
    """An interrupted write leaves a line without its newline: end it, so the next row starts a line of its own."""
    if jsonl.exists() and jsonl.stat().st_size:
        with open(jsonl, "rb") as f:
            f.seek(-1, os.SEEK_END)
            last = f.read(1)
        if last != b"\n":
            with open(jsonl, "ab") as f:
                f.write(b"\n")


def _executor(spec: SweepSpec, workers: int | None):
    if spec.scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("sweep.scheduler", "needs Dask: pip install 'ringsumo[dask]'") from None
        try:
            client = Client(spec.scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise ConfigError("sweep.scheduler", f"cannot reach Dask scheduler {spec.scheduler}: {e}") from None
        return client, lambda todo: _dask_results(client, todo)
    import multiprocessing

    ex = ProcessPoolExecutor(max_workers=workers or spec.workers, mp_context=multiprocessing.get_context("spawn"))

    def results(todo):
        futs = [ex.submit(run_point, p) for p in todo]
        for f in as_completed(futs):
            yield f.result()

    return ex, results


def _dask_results(client, todo):
    from distributed import as_completed as dask_completed

    futs = [client.submit(run_point, p, pure=False) for p in todo]
    for f in dask_completed(futs):
        yield f.result()


def run_sweep(path, out, workers: int | None = None, progress=None) -> dict:
    progress = progress or stderr_progress
    spec = load_sweep(path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "sweep.json"
    if meta.exists():
        prev = json.loads(meta.read_text())
        if prev.get("digest") != spec.digest():
            raise ConfigError("out", f"{out} holds a different sweep; choose a new directory")
    else:
        write_json(meta, {"digest": spec.digest(), "file": str(path), "spec": spec.__dict__})
    jsonl = out / "points.jsonl"
    done = {i: r for i, r in _rows(jsonl).items() if r.get("status") == "ok"}
    _terminate_partial_line(jsonl)
    all_points = points(spec)
    todo = [p for p in all_points if p["id"] not in done]
    progress(f"sweep: {len(all_points)} points, {len(done)} already finished, {len(todo)} to run")
    t0 = time.perf_counter()
    rows = list(done.values())
    if todo:
        ex, results = _executor(spec, workers)
        try:
            with open(jsonl, "a") as f:
                for row in results(todo):
                    f.write(json.dumps(json.loads(to_json(row))) + "\n")
                    f.flush()
                    os.fsync(f.fileno())
                    rows.append(row)
                    progress(
                        f"  [{len(rows)}/{len(all_points)}] {row['controller']} n_av={row['n_av']} "
                        + (f"mean speed {row['mean_speed']:.3f} m/s" if row["status"] == "ok" else row["error"])
                    )
        finally:
            if spec.scheduler:
                ex.close()
            else:
                ex.shutdown(cancel_futures=True)  # on Ctrl-C, queued points are not run behind our back
    wall = time.perf_counter() - t0
    latest = _rows(jsonl)  # the latest row of a point supersedes a failed earlier attempt
    rows = [latest[p["id"]] for p in all_points if p["id"] in latest]
    write_table(out / "points.csv", rows)
    failed = [{"id": r["id"], "error": r.get("error")} for r in rows if r["status"] != "ok"]
    failed += [{"id": p["id"], "error": "no result recorded"} for p in all_points if p["id"] not in latest]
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
    }
    if spec.robustness and spec.mode == "optimize":
        summary["robustness"] = robustness(rows, out)
    plot_penetration(rows, out / "penetration.png")
    write_json(out / "summary.json", summary)
    return summary


COLUMNS = [
    "id",
    "status",
    "valid",
    "controller",
    "n_av",
    "penetration",
    "n_vehicles",
    "ring_length",
    "mean_speed",
    "flow_veh_per_h",
    "baseline_mean_speed",
    "baseline_flow_veh_per_h",
    "gain_mps",
    "min_gap",
    "collisions",
    "objective",
    "n_evals",
    "sumo_mean_speed",
    "sumo_baseline_mean_speed",
    "sumo_collisions",
    "sumo_teleports",
    "sumo_passed",
    "params",
    "wall_s",
    "error",
    "config",
]


def write_table(path: Path, rows: list[dict]):
    extra = sorted(
        {k for r in rows for k in r}
        - set(COLUMNS)
        - {
            "traceback",
            "optimizer_message",
            "av_indices",
            "warmup_first_collision",
            "sumo_failures",
            "sumo_max_position_diff_m",
        }
    )
    cols = COLUMNS[:5] + extra + COLUMNS[5:]
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in r.items()})
    atomic_write_text(path, buf.getvalue())


def robustness(rows: list[dict], out: Path) -> dict:
    """Parameters optimised at each scenario point, evaluated at every other (same controller and n_av), in one
    batched rollout per target scenario."""
    from .plots import robustness_matrix
    from .simulate import horizon_problem

    ok = [r for r in rows if r["status"] == "ok"]
    groups: dict = {}
    for r in ok:
        # per-AV parameters move between scenarios AV by AV: only where the AVs are the same vehicles
        per_av = scenario_of(r["config"]).av_policy == "per-av"
        tag = "_per-av_" + "-".join(map(str, r["av_indices"])) if per_av else ""
        groups.setdefault((r["controller"], r["n_av"], tag), []).append(r)
    result = {}
    csv_rows = []
    for (c, k, tag), rs in sorted(groups.items()):
        if len(rs) < 2:
            continue
        P = np.array([r["params"] for r in rs])
        M = np.empty((len(rs), len(rs)))
        for j, target in enumerate(rs):
            sc = scenario_of(target["config"])
            # all source parameter sets at once
            M[:, j] = horizon_problem(sc, c).rollout(P)[1].mean(axis=(0, 2))
        labels = [target["config"]["scenario_key"] for target in rs]
        for i in range(len(rs)):
            for j in range(len(rs)):
                csv_rows.append(
                    {
                        "controller": c,
                        "n_av": k,
                        "optimised_on": labels[i],
                        "evaluated_on": labels[j],
                        "mean_speed": M[i, j],
                    }
                )
        name = f"robustness_{c}_nav{k}{tag}.png"
        robustness_matrix(out / name, M, labels, f"{c}, {k} AV(s): mean speed [m/s]")
        result[f"{c}/{k}{tag}"] = {"labels": labels, "mean_speed": M.tolist(), "figure": name}
    if csv_rows:
        import io

        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(csv_rows[0]))
        w.writeheader()
        w.writerows(csv_rows)
        atomic_write_text(out / "robustness.csv", buf.getvalue())
    return result


def plot_penetration(rows: list[dict], path: Path):
    from .plots import penetration_curves

    ok = [r for r in rows if r["status"] == "ok" and r.get("valid", True)]
    if ok:
        penetration_curves(path, ok)
