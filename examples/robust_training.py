"""Controllers tuned on one driver model against controllers tuned across models, judged in SUMO.

For each controller: (a) tuned on ``sumo-twin`` (the IDM twin), (b) tuned by the internal simulator on an
ensemble that mixes human models: the twin, SUMO's Krauss with sigma 0, Krauss dawdling at sigma 0.5 (two
seeds of its own random numbers: ringsumo.models.krauss) and SUMO's IDM with a 0.5 s reaction time
(ringsumo.models.action_step, on the ballistic step SUMO then runs), with the loss's hard-braking term on
(``--members krauss``: the first four alone, the study before the reaction time was in the internal
simulator; ``--members cut-ins``: also the twin with humans cutting in ahead of the AV, ringsumo.cut_ins, as
often as in SUMO's two-lane ring; ``--members eidm``: also SUMO's EIDM drivers with their random terms,
ringsumo.models.eidm, searched without the adjoint's polish; ``--train-safety``: (b) tuned inside the safety
layer). Both are then
deployed in SUMO under the pipeline's stress settings and two held out of it (three lanes; EIDM with a 0.5 s
reaction time), each with no control beside it on the same seeds, (b) also inside the safety layer. The table
gives per setting, controller and method the gain over no control with its 95 % interval over the seeds, the
least gap and time-to-collision, collisions and hard brakings; and each method's training wall time.

    python examples/robust_training.py --out runs/robust            # fs, idm, pi
    python examples/robust_training.py --out runs/robust-q --quick  # fs only, short budget, one seed less
    python examples/robust_training.py --out runs/robust4 --members krauss   # without the reaction-time member
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import ringsumo
from ringsumo.ensemble import Ensemble, Member
from ringsumo.pipeline import STRESS_SETTINGS, PipelineConfig, stress_scenario
from ringsumo.sumo import netgen
from ringsumo.sumo.replicate import SAFETY_SUFFIX, replicate, write_seed_configs

HELD_OUT = (
    ("3 lanes, LC2013", {"sumo": {"lanes": 3, "lc_model": "LC2013"}, "n_vehicles": 123}),
    ("EIDM, reaction 0.5 s", {"sumo": {"human_model": "eidm", "action_step_length": 0.5}}),
)
KRAUSS = {"human_model": "krauss"}
# the train members: the twin, Krauss without and with dawdling (the dawdling's own seeds, not SUMO's)
DAWDLING = [{"sumo": {**KRAUSS, "sigma": 0.5, "seed": k}} for k in (0, 1)]
# SUMO's IDM deciding every 0.5 s: on the ballistic step, which SUMO switches to with an action step, the internal
# humans are SUMO's to the bit (Scenario.human_model "idm-action")
REACTION = {"flavour": "sumo-ballistic", "sumo": {"action_step_length": 0.5}}
# the twin with humans cutting in ahead of the AV as often as SUMO's two-lane ring has them (ringsumo.cut_ins: 26
# per AV and 1,000 s, the gaps and speeds measured there by examples/cut_in_distribution.py)
CUT_INS = {"cut_ins": 32}
# SUMO's EIDM drivers with SUMO's default random terms, with noise of their own (ringsumo.models.eidm; one seed): the
# stress stage's EIDM setting in distribution. EIDM has no partials, so a member set with it is searched without the
# adjoint's polish (optimizer.adjoint.differentiates)
EIDM = {"sumo": {"human_model": "eidm", "seed": 0}}
MEMBER_SETS = {
    "reaction": ({}, {"sumo": KRAUSS}, *DAWDLING, REACTION),
    "krauss": ({}, {"sumo": KRAUSS}, *DAWDLING),
    "cut-ins": ({}, {"sumo": KRAUSS}, *DAWDLING, REACTION, CUT_INS),
    "eidm": ({}, {"sumo": KRAUSS}, *DAWDLING, REACTION, CUT_INS, EIDM),
}
BRAKE_WEIGHT = 1.0e3  # [s^4/m^2] the loss's hard-braking term in (b) (Scenario.brake_weight)


def robust_ensemble(
    base,
    brake_weight: float = BRAKE_WEIGHT,
    ttc_weight: float = 0.0,
    members: str = "reaction",
    aggregate: str = "mean",
    level: float = 1.0,
    regret: bool = False,
    shortfall_weight: float = 0.0,
    safety: bool = False,
) -> Ensemble:
    from ringsumo.scenario import scenario_from_dict

    b = base.replace(brake_weight=brake_weight, ttc_weight=ttc_weight, safety=safety)
    chosen = enumerate(MEMBER_SETS[members])
    members = [Member("train", j, m, scenario_from_dict(m, b).replace(name=f"robust-train{j}")) for j, m in chosen]
    return Ensemble(b, members, aggregate, level, regret, shortfall_weight)


def table_cells(s: dict, verdict: str = "") -> str:
    """A summary's gain, its 95 % interval, least gap and time-to-collision, collisions, hard brakings and
    verdict (``s["verdict"]`` unless given) as the last cells of a Markdown table row."""

    def fmt(x, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    ci = "-" if s["ci_low"] is None else f"[{s['ci_low']:+.3f}, {s['ci_high']:+.3f}]"
    return (
        f"{fmt(s['mean_gain'], '+.3f')} | {ci} | {fmt(s['min_gap'], '.2f')} | {fmt(s['min_ttc_s'], '.2f')} | "
        f"{s['collisions']} | {s['hard_brakings']} | {verdict or s['verdict']} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--controllers", default="fs,idm,pi")
    ap.add_argument("--budget", type=int, default=1000, help="rollouts of each global search (default 1000)")
    ap.add_argument("--seeds", type=int, default=3, help="SUMO seeds of a stochastic setting (default 3)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="fs only, budget 240, two seeds")
    ap.add_argument("--brake-weight", type=float, default=BRAKE_WEIGHT, help="(b)'s brake_weight [s^4/m^2]")
    ap.add_argument("--ttc-weight", type=float, default=0.0, help="(b)'s ttc_weight [m^2/s^4] (ttc_min 1.5 s)")
    ap.add_argument(
        "--members", choices=tuple(MEMBER_SETS), default="reaction", help="(b)'s train members (default reaction)"
    )
    ap.add_argument(
        "--aggregate",
        choices=("mean", "worst", "cvar"),
        default="mean",
        help="how (b) joins its members' losses (ringsumo.ring.Members; default mean)",
    )
    ap.add_argument("--level", type=float, default=1.0, help="CVaR's level alpha in (0, 1]: the worst share joined")
    ap.add_argument(
        "--regret", action="store_true", help="join each member's loss less its loss without control (Members)"
    )
    ap.add_argument(
        "--shortfall-weight",
        type=float,
        default=0.0,
        help="w >= 0: also w times the mean of the members' regrets above 0 (implies --regret; Members)",
    )
    ap.add_argument(
        "--train-safety",
        action="store_true",
        help="tune (b) inside the safety layer (every member's safety = true; the adjoint runs through the layer)",
    )
    a = ap.parse_args()
    a.regret = a.regret or a.shortfall_weight > 0
    if a.quick:
        a.controllers, a.budget, a.seeds = "fs", 240, 2
    a.out.mkdir(parents=True, exist_ok=False)
    controllers = a.controllers.split(",")
    cfg = PipelineConfig(quick=False)
    twin = cfg.scenario("sumo-twin")
    ens = robust_ensemble(
        twin,
        a.brake_weight,
        a.ttc_weight,
        a.members,
        a.aggregate,
        a.level,
        a.regret,
        a.shortfall_weight,
        a.train_safety,
    )

    tuned: dict[str, dict[str, list[float]]] = {"twin": {}, "robust": {}}
    train_s: dict[str, dict[str, float]] = {"twin": {}, "robust": {}}
    for c in controllers:
        for method, target in (("twin", twin), ("robust", ens)):
            t0 = time.perf_counter()
            r = ringsumo.optimize(target, c, budget=a.budget, progress=True)
            train_s[method][c] = time.perf_counter() - t0
            tuned[method][c] = [float(x) for x in r.x]
            print(f"{method} {c}: {train_s[method][c]:.1f} s, params {tuned[method][c]}", flush=True)

    rows, record = [], []
    for k, (label, overrides) in enumerate((*STRESS_SETTINGS, *HELD_OUT)):
        sc = stress_scenario(cfg, overrides).replace(name=f"robust{k}")
        d = netgen.write_scenario_files(sc, a.out / "sumo", f"robust{k}")["sumocfg"].parent
        seeds = list(range(a.seeds if sc.sumo.stochastic else 1))
        write_seed_configs(sc, d, seeds)
        for method in ("twin", "robust"):
            ctrl = dict(tuned[method])
            if method == "robust":  # (b) also inside the safety layer
                ctrl |= {f"{c}{SAFETY_SUFFIX}": p for c, p in tuned[method].items()}
            rep = replicate(sc, ctrl, d, seeds, workers=a.workers).to_json()
            for name, s in rep["summary"].items():
                record.append({"setting": label, "method": method, "controller": name, **s})
                rows.append(f"| {label} | {name} | {method} | {s['n_seeds']} | {table_cells(s)}")
            print(rows[-1], flush=True)
    head = (
        "| SUMO drivers | controller | tuned | seeds | gain [m/s] | 95 % interval | min gap [m] | min TTC [s] | "
        "collisions | hard brakings | verdict |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )
    wall = "\n".join(f"- {m}: " + ", ".join(f"{c} {s:.0f} s" for c, s in train_s[m].items()) for m in train_s)
    terms = (
        f"(b)'s train members: {a.members} ({len(ens.members)}), joined by {a.aggregate}"
        + (f" at level {a.level:g}" if a.aggregate == "cvar" else "")
        + (" of their regrets (loss less the member's loss without control)" if a.regret else "")
        + (f", plus {a.shortfall_weight:g} x the mean of the regrets above 0" if a.shortfall_weight else "")
        + f"; its loss terms: brake_weight {a.brake_weight:g} s^4/m^2, ttc_weight {a.ttc_weight:g} m^2/s^4"
        + (
            "; (b) tuned inside the safety layer (its rows without +safety: the same parameters without it)"
            if a.train_safety
            else ""
        )
    )
    budget = f"Training wall time (budget {a.budget} rollouts a search)"
    md = f"{head}\n" + "\n".join(rows) + f"\n\n{terms}. {budget}:\n{wall}\n"
    (a.out / "study.md").write_text(md)
    (a.out / "study.json").write_text(
        json.dumps(
            {
                "budget": a.budget,
                "brake_weight": a.brake_weight,
                "ttc_weight": a.ttc_weight,
                "members": a.members,
                "aggregate": a.aggregate,
                "level": a.level,
                "regret": a.regret,
                "shortfall_weight": a.shortfall_weight,
                "train_safety": a.train_safety,
                "params": tuned,
                "train_s": train_s,
                "cells": record,
            },
            indent=1,
        )
    )
    print(md)


if __name__ == "__main__":
    main()
