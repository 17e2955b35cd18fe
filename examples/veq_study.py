"""The IDM controller re-optimised at each equilibrium speed 5-14 m/s (Keane & Gao's robustness study) against
one IDM controller trained on an ensemble of speeds (examples/veq_ensemble.toml), on the paper's ring.
Writes OUT/veq_study.png, OUT/veq_study.md and OUT/veq_study.json.

    python examples/veq_study.py [--out runs/veq-study] [--budget 1500]
"""

import argparse
import json
from pathlib import Path

# a Figure saved on its own (matplotlib picks the Agg canvas for a PNG): no backend is chosen for the caller
from matplotlib.figure import Figure

import ringsumo

HERE = Path(__file__).resolve().parent
SPEEDS = [5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/veq-study")
    ap.add_argument("--budget", type=int, default=1500)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ens = ringsumo.load_ensemble(HERE / "veq_ensemble.toml")
    robust = ringsumo.optimize(ens, "idm", budget=a.budget)
    paper = ringsumo.load_scenario("paper")
    per_speed = {v: ringsumo.optimize(paper.replace(v_eq=v), "idm", budget=a.budget) for v in SPEEDS}
    rows = []
    for v in SPEEDS:
        sc = paper.replace(v_eq=v)
        none = float(ringsumo.simulate(sc, "none").v.mean())
        own = float(ringsumo.simulate(sc, "idm", per_speed[v].x).v.mean())
        ens_v = float(ringsumo.simulate(sc, "idm", robust.x).v.mean())
        at14 = float(ringsumo.simulate(sc, "idm", per_speed[14.0].x).v.mean())
        split = next((m.split for m in ens.members if m.scenario.equilibrium_speed == v), "-")
        rows.append(
            {"v_eq": v, "split": split, "no_control": none, "reoptimised": own, "ensemble": ens_v, "tuned_at_14": at14}
        )
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    V = [r["v_eq"] for r in rows]
    ax.plot(V, [r["no_control"] for r in rows], "k--", label="no control")
    ax.plot(V, [r["reoptimised"] for r in rows], "o-", label="IDM re-optimised at each speed")
    ax.plot(V, [r["tuned_at_14"] for r in rows], "s:", label="IDM tuned at 14 m/s only")
    ax.plot(V, [r["ensemble"] for r in rows], "^-", label="one IDM trained on 5, 8, 11, 14 m/s")
    ax.set_xlabel("equilibrium speed of the ring v_eq [m/s]")
    ax.set_ylabel("mean speed [m/s]")
    ax.set_title("paper ring, one AV: how far does a tuned controller carry?", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(out / "veq_study.png", dpi=110)
    lines = [
        "| v_eq [m/s] | ensemble split | no control | re-optimised | tuned at 14 m/s | ensemble-trained |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['v_eq']:g} | {r['split']} | {r['no_control']:.3f} | {r['reoptimised']:.3f} | "
        f"{r['tuned_at_14']:.3f} | {r['ensemble']:.3f} |"
        for r in rows
    ]
    (out / "veq_study.md").write_text("\n".join(lines) + "\n")
    (out / "veq_study.json").write_text(
        json.dumps(
            {
                "rows": rows,
                "ensemble_params": list(map(float, robust.x)),
                "per_speed_params": {str(v): list(map(float, o.x)) for v, o in per_speed.items()},
            },
            indent=1,
        )
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
