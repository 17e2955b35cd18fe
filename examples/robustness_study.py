"""Does a controller trained on an ensemble hold up better off its training scenario than one trained on a
single ring? Both FollowerStoppers optimised by the default (global) method, then validated in SUMO on every
member of examples/ensemble.toml (heterogeneous drivers; train and held-out human accelerations and driver
draws). Writes the table to OUT/robustness.md and everything to OUT/.

    python examples/robustness_study.py [--out runs/robustness-study] [--budget 6000]

About three minutes on two cores with the default budget.
"""

import argparse
import json
from pathlib import Path

import ringsumo

# validating every member of an ensemble in SUMO, with and without control, has no public entry yet: it is the
# job `ringsumo validate FILE.toml` runs (files per member under its folder), called here as the command does
from ringsumo import jobs

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/robustness-study")
    ap.add_argument("--budget", type=int, default=6000)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ens = ringsumo.load_ensemble(HERE / "ensemble.toml")
    single = ringsumo.optimize(ringsumo.load_scenario("sumo-twin"), "fs", budget=a.budget)
    robust = ringsumo.optimize(ens, "fs", budget=a.budget)
    rows = {}
    for label, o in (("trained on sumo-twin", single), ("trained on the ensemble", robust)):
        d = out / label.replace(" ", "_")
        d.mkdir(exist_ok=True)
        rows[label] = jobs.validate_ensemble_job(ens, "fs", o.x, d)
        rows[label]["params"] = [float(v) for v in o.x]
    members = ens.members
    lines = [
        "| member | split | " + " | ".join(f"gain in SUMO, FS {k} [m/s]" for k in rows) + " |",
        "|---|---|" + "---|" * len(rows),
    ]
    for j, m in enumerate(members):
        lines.append(
            f"| {m.label} | {m.split} | "
            + " | ".join(f"{r['members'][j]['sumo_gain']:+.3f}" for r in rows.values())
            + " |"
        )
    lines.append(
        "| **worst held-out** | holdout | "
        + " | ".join(f"**{r['worst_holdout_sumo_gain']:+.3f}**" for r in rows.values())
        + " |"
    )
    agree = all(m["agree"] for r in rows.values() for m in r["members"])
    lines.append("")
    lines.append(
        f"Internal `sumo` flavour and SUMO agree on every member: {agree}. Parameters: "
        + "; ".join(f"{k}: {r['params']}" for k, r in rows.items())
    )
    (out / "robustness.md").write_text("\n".join(lines) + "\n")
    (out / "robustness.json").write_text(
        json.dumps({k: {kk: vv for kk, vv in r.items() if kk != "table_md"} for k, r in rows.items()}, indent=1)
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
