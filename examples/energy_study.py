"""Speed against fuel: FollowerStopper optimised on sumo-twin for the paper's loss (energy_weight 0) and for the
loss with the energy term at several weights, each validated in SUMO: SUMO's mean speed and SUMO's own fuel
(HBEFA4/PC_petrol_Euro-4, per step through libsumo), against no control. Writes OUT/energy.md and each
run's validate record (results.json) to OUT/w<weight>/. Uses only the public API (import ringsumo).

    python examples/energy_study.py [--out runs/energy-study] [--weights 0,100,1000,10000] [--budget 6000]

Each optimisation is the default global search (the same as `ringsumo optimize --scenario sumo-twin
--controller fs --set energy_weight=W`); about a minute a weight on two cores.
"""

import argparse
import json
from pathlib import Path

import ringsumo


def validated(sc, controller, params, out: Path) -> dict:
    """Both simulators (ringsumo.validate); the record a `ringsumo validate` run writes, kept in out/results.json."""
    v = ringsumo.validate(sc, controller, params).to_json()
    out.mkdir(exist_ok=True)
    (out / "results.json").write_text(json.dumps(v, indent=1))
    return v


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/energy-study")
    ap.add_argument("--weights", default="0,100,1000,10000", help="energy_weight values [1/g], comma-separated")
    ap.add_argument("--budget", type=int, default=6000)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    base = ringsumo.load_scenario("sumo-twin")
    none = validated(base, "none", None, out / "none")
    f0 = none["energy"]["sumo"]["fuel_l_per_100km"]["all"]
    lines = [
        "| FS optimised for | SUMO mean speed [m/s] | SUMO fuel [l/100 km] | fuel saving over no control | "
        "SUMO CO2 [g/km] | internal = SUMO fuel, vehicles |",
        "|---|---|---|---|---|---|",
        f"| no control | {none['sumo']['mean_speed']:.4f} | {f0:.4f} | - | "
        f"{none['energy']['sumo']['co2_g_per_km']['all']:.2f} | {none['energy']['fuel_equal_vehicles']} |",
    ]
    record = {"none": {k: none[k] for k in ("sumo", "energy")}}
    for w in (float(x) for x in a.weights.split(",")):
        sc = base.replace(energy_weight=w)
        o = ringsumo.optimize(sc, "fs", budget=a.budget)
        v = validated(sc, "fs", o.x, out / f"w{w:g}")
        f = v["energy"]["sumo"]["fuel_l_per_100km"]["all"]
        label = "the paper's loss" if w == 0 else f"the loss + {w:g} x fuel [g]"
        lines.append(
            f"| {label} | {v['sumo']['mean_speed']:.4f} | {f:.4f} | {100 * (1 - f / f0):+.2f} % | "
            f"{v['energy']['sumo']['co2_g_per_km']['all']:.2f} | {v['energy']['fuel_equal_vehicles']} |"
        )
        record[f"{w:g}"] = {"params": [float(p) for p in o.x], "objective": o.fun, "energy": v["energy"]}
        record[f"{w:g}"]["sumo"] = v["sumo"]
    (out / "energy.md").write_text("\n".join(lines) + "\n")
    (out / "energy.json").write_text(json.dumps(record, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
