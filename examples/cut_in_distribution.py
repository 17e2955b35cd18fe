"""How humans cut in ahead of an AV in SUMO's own two-lane ring: the distribution the internal simulator's cut-ins
are drawn from (ringsumo.cut_ins; the scenario's cut_in_* fields).

For each controller, tuned on ``sumo-twin`` as the pipeline tunes it, SUMO runs the stress stage's two-lane ring
(LC2013, 82 cars) with the AVs under the controller and its lane-change output on. A cut-in is a lane change
whose new follower on the target lane is an AV: the AV the changer leads in the recorded state after the step
(SUMO's output names no follower). Its gap and speed difference are read from that state (the AV's
bumper-to-bumper gap to its new leader, and the leader's speed less the AV's), the quantities the internal
cut-in sets; SUMO's own logged followerGap and speeds are kept beside them. The table gives each controller's
cut-ins per AV and 1,000 s, the gap's mean, standard deviation and quartiles, and the speed difference's; the
last row pools them: those are the defaults of ringsumo.cut_ins.

    python examples/cut_in_distribution.py --out runs/cut-ins            # fs, idm, linear, pi
"""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

import ringsumo
from ringsumo.pipeline import PipelineConfig, stress_scenario
from ringsumo.ring import RingSystem
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import SumoRing

TWO_LANES = {"sumo": {"lanes": 2, "lc_model": "LC2013"}, "n_vehicles": 82}


def cut_ins(sc, controller: str, params, files: Path, out: Path) -> list[dict]:
    """SUMO's cut-ins ahead of the AVs in one run: step, AV, gap [m], speed difference [m/s]."""
    system = RingSystem.from_scenario(sc, controller)
    opts = ["--lanechange-output", str(out), "--precision", "6"]
    with SumoRing(sc, files, options=opts) as ring:
        run = ring.run(system, params, None, sc.warmup_steps, sc.horizon_steps)
        ids = ring.ids
    index = {v: i for i, v in enumerate(ids)}
    av = {int(i) for i in run.av_idx}
    assert run.leader is not None  # (several lanes: SUMO's leader of every vehicle on its lane, recorded)
    rows = []
    for ch in ET.parse(out).getroot():
        c = index[ch.attrib["id"]]
        # state t is at SUMO's time (t + 1) dt (the insertion is the first step); the change is logged at the time
        # of the step that made it. The output names no follower: the AV whose leader the changer is in the first
        # state after the change is the one it cut in ahead of
        after = int(round(float(ch.attrib["time"]) / sc.dt))
        for t in (after - 1, after):
            if sc.warmup_steps <= t < run.v.shape[0]:  # (the AVs are handed over at the horizon's start)
                behind = [a for a in av if run.leader[t, a] == c]
                if behind:
                    break
        else:
            continue
        a = behind[0]
        rows.append(
            {
                "step": t,
                "av": a,
                "gap_m": float(run.gaps[t, a]),
                "dv_mps": float(run.v[t, c] - run.v[t, a]),
                # SUMO's own numbers of the change, logged in the step (gap to the follower less its minGap)
                "sumo_follower_gap_m": float(ch.attrib["followerGap"]),
                "sumo_dv_mps": float(ch.attrib["speed"]) - float(ch.attrib["followerSpeed"]),
            }
        )
    return rows


def summary(rows: list[dict], n_av: int, seconds: float) -> dict:
    g = np.array([r["gap_m"] for r in rows])
    d = np.array([r["dv_mps"] for r in rows])
    out: dict = {"cut_ins": len(rows), "per_av_per_1000_s": len(rows) / n_av / seconds * 1000.0}
    for name, x in (("gap_m", g), ("dv_mps", d)):
        q = np.quantile(x, [0.25, 0.5, 0.75]) if x.size else [np.nan] * 3
        out[name] = {
            "mean": float(x.mean()) if x.size else None,
            "sd": float(x.std(ddof=1)) if x.size > 1 else None,
            "quartiles": [float(v) for v in q],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--controllers", default="fs,idm,linear,pi")
    ap.add_argument("--budget", type=int, default=1000, help="rollouts of each twin search (default 1000)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=False)
    cfg = PipelineConfig(quick=False)
    twin = cfg.scenario("sumo-twin")
    sc = stress_scenario(cfg, TWO_LANES).replace(name="cutins")
    files = netgen.write_scenario_files(sc, a.out / "sumo", "cutins")["sumocfg"].parent
    seconds = sc.horizon_steps * sc.dt
    table, everything = {}, []
    for c in a.controllers.split(","):
        p = ringsumo.optimize(twin, c, budget=a.budget, progress=True).x
        rows = cut_ins(sc, c, np.asarray(p), files, a.out / f"lanechanges-{c}.xml")
        everything += rows
        table[c] = {"params": [float(x) for x in p], **summary(rows, sc.n_av, seconds), "events": rows}
        print(c, json.dumps({k: v for k, v in table[c].items() if k != "events"}), flush=True)
    pooled = summary(everything, sc.n_av * len(table), seconds)
    (a.out / "cut_ins.json").write_text(json.dumps({"controllers": table, "pooled": pooled}, indent=1))
    head = (
        "| controller | cut-ins | per AV and 1,000 s | gap mean [m] | gap sd [m] | gap quartiles [m] | dv mean [m/s] | "
        "dv sd [m/s] | dv quartiles [m/s] |\n|---|---|---|---|---|---|---|---|---|"
    )

    def row(name: str, s: dict) -> str:
        def num(x):
            return "-" if x is None else f"{x:.2f}"

        def qs(q):
            return ", ".join(num(x) for x in q)

        g, d = s["gap_m"], s["dv_mps"]
        return (
            f"| {name} | {s['cut_ins']} | {s['per_av_per_1000_s']:.2f} | {num(g['mean'])} | {num(g['sd'])} | "
            f"{qs(g['quartiles'])} | {num(d['mean'])} | {num(d['sd'])} | {qs(d['quartiles'])} |"
        )

    md = "\n".join([head, *(row(c, s) for c, s in table.items()), row("pooled", pooled)]) + "\n"
    (a.out / "cut_ins.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
