"""How many AVs per lane a gain on SUMO's two-lane ring needs.

On the pipeline's two-lane stress setting (LC2013, 82 cars, humans change lanes) a single AV among 82 cars
gains little or loses (docs/results/robust-training.md). This script deploys controllers already tuned by
examples/robust_training.py (its study.json: (a) ``twin`` and (b) ``robust`` parameters) on the same ring with
k AVs per lane at the start, k in --per-lane, and judges each in SUMO beside no control, as robust_training.py
judges: gain over no control, least gap and time-to-collision, collisions, hard brakings, (b) also inside the
safety layer. The AVs start spread evenly along each lane (vehicle i departs on lane i mod 2;
ringsumo.sumo.netgen), and may change lanes after that as SUMO's LC2013 lets them. SUMO draws no random number
on this ring, so a SUMO seed would repeat a run to the bit; what varies the outcome is where the AVs start among
the humans, so each count runs --placements placements, the AVs' slots shifted by a share of their spacing, and
the gain's 95 % interval is over them (a t interval; collisions and hard brakings are summed over them, the
least gap and TTC the least of them).

    python examples/robust_training.py --out runs/robust-shortfall --members cut-ins --shortfall-weight 10
    python examples/lanes_av_count.py --from runs/robust-shortfall/study.json --out runs/lanes-shortfall5
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from robust_training import table_cells
from scipy import stats

from ringsumo.pipeline import STRESS_SETTINGS, PipelineConfig, stress_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SAFETY_SUFFIX, replicate, write_seed_configs

TWO_LANES = dict(STRESS_SETTINGS)["2 lanes, LC2013"]


def av_indices(n_vehicles: int, lanes: int, per_lane: int, shift: float = 0.0) -> list[int]:
    """per_lane AVs on each lane, spread evenly along it: vehicle i departs on lane i mod lanes, so lane l's
    vehicles are l, l + lanes, ...; lane l's AVs are offset by l / lanes of their spacing, so that the lanes'
    AVs do not start side by side, and all by ``shift`` in [0, 1) of it (another placement)."""
    on_lane = n_vehicles // lanes
    if not 1 <= per_lane <= on_lane - 1:
        raise SystemExit(f"--per-lane: each must be an integer in [1, {on_lane - 1}] (got {per_lane})")
    out = []
    for lane in range(lanes):
        for j in range(per_lane):
            slot = int((j + lane / lanes + shift) * on_lane / per_lane) % on_lane  # along the lane
            out.append(slot * lanes + lane)
    return sorted(out)


def pooled(cells: list[dict]) -> dict:
    """One count's runs over its placements: the mean gain and its 95 % t interval, the least gap and TTC,
    the collisions and hard brakings summed."""
    g = np.array([c["mean_gain"] for c in cells])
    half = float(stats.t.ppf(0.975, len(g) - 1) * g.std(ddof=1) / np.sqrt(len(g))) if len(g) > 1 else 0.0
    ttc = [c["min_ttc_s"] for c in cells if c["min_ttc_s"] is not None]
    return {
        "placements": len(g),
        "mean_gain": float(g.mean()),
        "ci_low": float(g.mean()) - half,
        "ci_high": float(g.mean()) + half,
        "min_gap": min(c["min_gap"] for c in cells),
        "min_ttc_s": min(ttc) if ttc else None,
        "collisions": sum(c["collisions"] for c in cells),
        "hard_brakings": sum(c["hard_brakings"] for c in cells),
    }


def verdict(s: dict) -> str:
    if s["collisions"]:
        return "FAILS: collisions"
    return "gain" if s["ci_low"] > 0 else "LOSS" if s["ci_high"] < 0 else "no clear difference"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--from", dest="study", required=True, type=Path, help="a robust_training.py study.json")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--per-lane", default="1,2,4,8", help="AVs per lane, comma-separated (default 1,2,4,8)")
    ap.add_argument("--controllers", default="", help="a subset of the study's controllers (default all)")
    ap.add_argument("--placements", type=int, default=5, help="placements of the AVs a count (default 5)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    if a.placements < 1:
        raise SystemExit(f"--placements: must be an integer >= 1 (got {a.placements})")
    try:
        per_lane = [int(k) for k in a.per_lane.split(",")]
    except ValueError:
        raise SystemExit(f"--per-lane: must be comma-separated integers (got {a.per_lane!r})") from None
    try:
        tuned = json.loads(a.study.read_text())["params"]
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"--from: not a robust_training.py study.json with its params ({e})") from None
    chosen = a.controllers.split(",") if a.controllers else list(tuned["twin"])
    cfg = PipelineConfig(quick=False)
    base = stress_scenario(cfg, TWO_LANES)
    for k in per_lane:
        av_indices(base.n_vehicles, base.sumo.lanes, k)  # every count checked before anything is written
    a.out.mkdir(parents=True, exist_ok=False)

    rows, record = [], []
    for k in per_lane:
        runs: dict[tuple[str, str], list[dict]] = {}
        for q in range(a.placements):
            idx = av_indices(base.n_vehicles, base.sumo.lanes, k, q / a.placements)
            name = f"lanes{k}-{q}"
            sc = base.replace(name=name, n_av=len(idx), av_placement="indices", av_indices=tuple(idx))
            d = netgen.write_scenario_files(sc, a.out / "sumo", name)["sumocfg"].parent
            write_seed_configs(sc, d, [0])
            for method in ("twin", "robust"):  # (no control runs with each: SUMO repeats it to the bit)
                ctrl = {c: tuned[method][c] for c in chosen}
                if method == "robust":  # (b) also inside the safety layer, as robust_training.py judges it
                    ctrl |= {f"{c}{SAFETY_SUFFIX}": p for c, p in list(ctrl.items())}
                rep = replicate(sc, ctrl, d, [0], a.workers)
                for c, s in rep.to_json()["summary"].items():
                    runs.setdefault((method, c), []).append({"av_indices": idx, **s})
        for (method, c), cells in runs.items():
            s = pooled(cells)
            cell = {"per_lane": k, "n_av": base.sumo.lanes * k, "controller": c, "method": method}
            record.append({**cell, **s, "runs": cells})
            head_cells = f"| {k} | {base.sumo.lanes * k} | {c} | {method} | {s['placements']} | "
            rows.append(head_cells + table_cells(s, verdict(s)))
            print(rows[-1], flush=True)
    head = (
        "| AVs per lane | AVs | controller | tuned | placements | gain [m/s] | 95 % interval | min gap [m] | "
        "min TTC [s] | collisions | hard brakings | verdict |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    md = f"{head}\n" + "\n".join(rows) + f"\n\nParameters from {a.study}; {base.n_vehicles} cars on 2 lanes.\n"
    (a.out / "study.md").write_text(md)
    (a.out / "study.json").write_text(json.dumps({"from": str(a.study), "params": tuned, "cells": record}, indent=1))
    print(md)


if __name__ == "__main__":
    main()
