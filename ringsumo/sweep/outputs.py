"""What a sweep writes: the tidy table, the robustness matrix (parameters optimised at each point, evaluated at
the others in one batched rollout) and the penetration figure."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from ..io import atomic_write_text
from .grid import scenario_of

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
    "fuel_l_per_100km",
    "fuel_saving_percent",
    "min_gap",
    "collisions",
    "stable",
    "growth_rate_per_s",
    "wave_number",
    "objective",
    "n_evals",
    "sumo_mean_speed",
    "sumo_baseline_mean_speed",
    "sumo_fuel_l_per_100km",
    "sumo_collisions",
    "sumo_teleports",
    "sumo_safe",
    "sumo_setting",
    "sumo_seeds",
    "sumo_deterministic",
    "sumo_gain_mean",
    "sumo_gain_ci_low",
    "sumo_gain_ci_high",
    "sumo_gain_worst",
    "sumo_min_gap",
    "sumo_min_ttc_s",
    "sumo_seed_collisions",
    "sumo_hard_brakings",
    "sumo_verdict",
    "params",
    "wall_s",
    "error",
    "config",
]


# what a row holds beyond the table's columns (points.jsonl keeps them)
NOT_TABULATED = {
    "traceback",
    "optimizer_message",
    "av_indices",
    "warmup_first_collision",
    "sumo_failures",
    "sumo_max_position_diff_m",
    "stability_note",
}


def table_columns(rows: list[dict]) -> list[str]:
    """points.csv's columns: COLUMNS, with the grid's own keys (the scenario fields swept, "human.a") after
    the point's controller and n_av."""
    extra = sorted({k for r in rows for k in r} - set(COLUMNS) - NOT_TABULATED)
    return COLUMNS[:5] + extra + COLUMNS[5:]


def read_rows(jsonl: Path) -> dict:
    """The latest row of every point in points.jsonl, by id; a line cut by an interruption is ignored."""
    rows = {}
    if jsonl.exists():
        for line in jsonl.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # that point runs again
            rows[r["id"]] = r
    return rows


def plotted(rows: list[dict]) -> list[dict]:
    """The points the penetration figure draws: finished, and without a crash (internally or in SUMO)."""
    return [r for r in rows if r["status"] == "ok" and r.get("valid", True)]


class SweepTable:
    """A sweep's points, one row (dict) each as points.jsonl holds them: ``SweepTable.read(out)`` for a sweep
    directory. ``plot()`` is penetration.png's figure, ``to_frame()`` points.csv as a pandas DataFrame."""

    def __init__(self, rows: list[dict]):
        self.rows = list(rows)

    @classmethod
    def read(cls, out) -> SweepTable:
        """The points a sweep wrote into the directory ``out`` (the latest row of each, in the file's order)."""
        jsonl = Path(out) / "points.jsonl"
        if not jsonl.exists():
            raise FileNotFoundError(f"{jsonl}: no such file (is {out} a sweep's directory?)")
        return cls(list(read_rows(jsonl).values()))

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def columns(self) -> list[str]:
        return table_columns(self.rows)

    def plot(self):
        """Mean speed and flow against AV penetration (ringsumo.plots.penetration_figure) of the finished points
        without a crash, as a matplotlib Figure; ValueError where there is none."""
        from ..plots import penetration_figure

        rows = plotted(self.rows)
        if not rows:
            raise ValueError("rows: no finished point without a crash to plot")
        return penetration_figure(rows)

    def to_frame(self):
        """points.csv as a pandas DataFrame (the "pandas" extra): the same columns (``columns``) in the same
        order, one row per point; lists and objects (``params``, ``config``) as Python values, not JSON text;
        a column a row lacks is None there."""
        from ..frames import pandas

        cols = self.columns
        return pandas().DataFrame([[r.get(c) for c in cols] for r in self.rows], columns=cols)


def write_table(path: Path, rows: list[dict]):
    cols = table_columns(rows)

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in r.items()})
    atomic_write_text(path, buf.getvalue())


def _grid_order(row: dict) -> list:
    """Sort key of a row by its overrides: numbers by value (9 before 10), anything else by its text."""
    from ..plots import point_fields

    return [
        (k, (0, float(v), "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0.0, str(v)))
        for k, v in sorted(point_fields(row).items())
    ]


def robustness(rows: list[dict], out: Path) -> dict:
    """Parameters optimised at each scenario point, evaluated at every other (same controller and n_av), in one
    batched rollout per target scenario: the mean speed, and the objective the optimiser minimised (the paper's
    loss). By the objective, a point's own optimum should be the best of its column; by the mean speed alone it
    need not be (the loss also punishes speed oscillation), which the objective lets a reader tell apart from
    an optimiser that stopped short."""
    from ringsumo.optimizer.loss import objective

    from ..plots import overrides_label, point_fields, robustness_matrix, varying_keys
    from ..ring import horizon_problem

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
        rs = sorted(rs, key=_grid_order)  # rows and columns in grid order, whichever point finished first
        P = np.array([r["params"] for r in rs])
        M = np.empty((len(rs), len(rs)))
        F = np.empty_like(M)
        for j, target in enumerate(rs):
            problem = horizon_problem(scenario_of(target["config"]), c)
            X, V = problem.rollout(P)  # all source parameter sets at once, states (steps + 1, sources, n)
            M[:, j] = V.mean(axis=(0, 2))
            # the loss of the recorded states, to the bit
            F[:, j] = objective(V, problem.system.gaps(X), problem.system, problem.moved(V))
        # the data keep the points' scenario keys (JSON, machine-readable); the figure names each point by the
        # overrides that tell the points apart, the ones they share in its title
        labels = [target["config"]["scenario_key"] for target in rs]
        fields = [point_fields(target) for target in rs]
        vary = varying_keys(fields)
        shared = overrides_label(fields[0], [f for f in sorted(fields[0]) if f not in vary])
        for i in range(len(rs)):
            for j in range(len(rs)):
                csv_rows.append(
                    {
                        "controller": c,
                        "n_av": k,
                        "optimised_on": labels[i],
                        "evaluated_on": labels[j],
                        "mean_speed": M[i, j],
                        "objective": F[i, j],
                    }
                )
        name = f"robustness_{c}_nav{k}{tag}.png"
        title = f"{c}, {k} AV(s){', per-AV parameters' if tag else ''}: mean speed [m/s]"
        ticks = [overrides_label(f, vary) or "base scenario" for f in fields]
        robustness_matrix(out / name, M, ticks, title + (f"\n{shared}" if shared else ""))
        result[f"{c}/{k}{tag}"] = {
            "labels": labels,
            "mean_speed": M.tolist(),
            "objective": F.tolist(),
            # per column (evaluation point): whether the point's own parameters have the lowest objective there
            "own_optimum_best": [bool(F[j, j] <= F[:, j].min()) for j in range(len(rs))],
            "figure": name,
        }
    if csv_rows:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(csv_rows[0]))
        w.writeheader()
        w.writerows(csv_rows)
        atomic_write_text(out / "robustness.csv", buf.getvalue())
    return result


def plot_penetration(rows: list[dict], path: Path):
    from ..plots import penetration_curves

    ok = plotted(rows)
    if ok:
        penetration_curves(path, ok)
