"""The calibration loop, end to end: observe drivers that are not the model, fit the model, optimise the
controller on the fit, validate where the observation came from.

1. SUMO runs the ring with humans that are not the twin (the ``[sumo]`` table: EIDM by default, Salles et al.
   2020, with its reaction time, estimation errors and jerk limits), no control, and writes FCD every step;
2. ``ringsumo calibrate`` fits the internal IDM (the ``sumo`` flavour) to the FCD (leader-replay, shared);
3. FollowerStopper is optimised in the internal simulator on the calibrated scenario, and, as the baseline,
   on the uncalibrated scenario (the sumo-twin's drivers: what the modeller would have used without data);
4. both are validated in that same SUMO setting over seeds (ringsumo.validate(..., seeds=N)), each paired with
   no control on the same seed; the table gives each gain over no control and the paired difference between
   the two, with 95 % intervals (Student's t over the seeds).

    python examples/calibration_loop.py --out /tmp/loop            # the table in docs/results/calibration.md
    python examples/calibration_loop.py --out /tmp/loop --quick    # a smaller run, to see it work

Everything it ran is in OUT: the observation (validate's folder, with fcd_sumo.xml and SUMO's files), the
calibration (results.json, calibration.png, calibrated.toml), both optimisations and loop.json / loop.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

import ringsumo

CONFIDENCE = 0.95


def observed_scenario(human_model: str, warmup_steps: int, horizon_steps: int, seed: int, reaction_s=None):
    """The ring SUMO is observed on: the sumo-twin's ring and drivers' parameters, SUMO's humans under another
    car-following model (and, with ``reaction_s``, an action step: they update their speed that seldom)."""
    base = ringsumo.load_scenario("sumo-twin")
    fields = {"sumo.human_model": human_model, "sumo.seed": seed}
    if reaction_s:
        fields["sumo.action_step_length"] = reaction_s
    sumo = ringsumo.load_scenario(base, **fields).sumo
    name = f"ring-{human_model}" + (f"-reaction{reaction_s:g}s" if reaction_s else "")
    return base.replace(name=name, warmup_steps=warmup_steps, horizon_steps=horizon_steps, sumo=sumo)


def internal_idm(sc):
    """``sc`` with its internal humans the IDM the calibration fits (ringsumo.calibration fits the flavour's IDM
    form), not SUMO's EIDM, which the internal simulator would otherwise run for an EIDM [sumo] table
    (Scenario.human_model): the loop asks what calibrating the internal IDM buys, in SUMO's setting."""
    if sc.sumo.human_model != "eidm":
        return sc
    return sc.replace(sumo=dataclasses.replace(sc.sumo, human_model="idm"))


def cli(*args) -> None:
    """One ringsumo command, as a user runs it (its output shown)."""
    cmd = [sys.executable, "-m", "ringsumo", *map(str, args)]
    print("$ ringsumo " + " ".join(map(str, args)), flush=True)
    subprocess.run(cmd, check=True)


def t_interval(x) -> tuple[float, float, float]:
    """Mean and its 95 % Student's t interval."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    m = float(x.mean())
    if x.size < 2 or float(x.std(ddof=1)) == 0.0:
        return m, m, m
    lo, hi = stats.t.interval(CONFIDENCE, x.size - 1, loc=m, scale=float(x.std(ddof=1)) / math.sqrt(x.size))
    return m, float(lo), float(hi)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--human-model", default="eidm", help="SUMO's humans (sumo.human_model; default eidm)")
    ap.add_argument("--seeds", type=int, default=8, help="SUMO seeds of the validation (default 8)")
    ap.add_argument("--budget", type=int, default=480, help="rollouts of FS's global search (default 480)")
    ap.add_argument("--reaction-s", type=float, help="sumo.action_step_length of the humans [s] (default none)")
    ap.add_argument("--mode", default="leader-replay", help="calibrate --mode (default leader-replay)")
    ap.add_argument("--segment-s", type=float, default=20.0, help="calibrate --segment-s (default 20)")
    ap.add_argument("--quick", action="store_true", help="short runs: 2 seeds, a small search")
    a = ap.parse_args(argv)
    warmup, horizon = (4000, 1200) if a.quick else (8000, 2400)  # [steps of 0.25 s]
    seeds, budget = (2, 48) if a.quick else (a.seeds, a.budget)
    out: Path = a.out
    out.mkdir(parents=True, exist_ok=False)
    sc = observed_scenario(
        a.human_model, warmup, horizon, seed=1000, reaction_s=a.reaction_s
    )  # observation seed: not a validation seed
    (out / "observed.toml").write_text(sc.to_toml())

    # 1. the observation: SUMO, no control, FCD every step
    cli("validate", "--scenario", out / "observed.toml", "--controller", "none", "--fcd", "--fcd-period", sc.dt,
        "--no-figures", "--out", out / "observation")  # fmt: skip
    fcd = out / "observation" / "fcd_sumo.xml"
    net = next((out / "observation").rglob("*.net.xml"))

    # 2. the calibration: the last half of the warm-up and the horizon (the wave has formed by then)
    t_from = 0.5 * warmup * sc.dt
    cli("calibrate", "--trajectories", fcd, "--net", net, "--scenario", out / "observed.toml", "--mode", a.mode,
        "--segment-s", a.segment_s, "--from-s", t_from, "--out", out / "calibration")  # fmt: skip
    calibrated = ringsumo.load_scenario(out / "calibration" / "calibrated.toml")
    cal = json.loads((out / "calibration" / "results.json").read_text())

    # 3. FS optimised on the calibrated scenario and on the uncalibrated twin (the internal simulator)
    fits = {}
    for name, scen in (("calibrated", calibrated), ("uncalibrated twin", sc)):
        o = ringsumo.optimize(internal_idm(scen), "fs", method="global", budget=budget, seed=0)
        fits[name] = o
        print(f"FS on the {name} scenario: {dict(zip(o.param_names, np.round(o.x, 4), strict=True))}", flush=True)

    # 4. both validated in the observed SUMO setting over the same seeds
    reps, per_seed = {}, {}
    for name, o in fits.items():
        v = ringsumo.validate(sc, "fs", o.x, seeds=list(range(seeds)))
        reps[name] = v.replication.summaries["fs"]
        runs = {(r.seed, r.controller): r for r in v.replication.runs if r.ok}
        per_seed[name] = {k: runs[k, "fs"].mean_speed - runs[k, "none"].mean_speed for k, c in runs if c == "fs"}
        print(f"  {name}: gain {reps[name].mean_gain:+.4f} m/s [{reps[name].ci_low}, {reps[name].ci_high}]", flush=True)
    both = sorted(set(per_seed["calibrated"]) & set(per_seed["uncalibrated twin"]))  # seeds both finished
    diff = t_interval([per_seed["calibrated"][k] - per_seed["uncalibrated twin"][k] for k in both])
    rows = []
    for name, s in reps.items():
        m, lo, hi = t_interval(s.gains)
        rows.append(
            f"| FS optimised on the {name} scenario | {s.baseline_mean_speed:.3f} | {s.mean_speed:.3f} | "
            f"{m:+.3f} [{lo:+.3f}, {hi:+.3f}] | {s.min_gap:.2f} | {s.collisions} |"
        )
    better = "calibrated" if diff[0] > 0 else "uncalibrated twin"
    clear = diff[1] > 0 or diff[2] < 0
    table = "\n".join(
        [
            f"SUMO humans: {sc.sumo.label()}, {seeds} seeds, horizon "
            f"{horizon * sc.dt:g} s after a {warmup * sc.dt:g} s warm-up; mean speeds [m/s] over the seeds, "
            f"gains paired with no control on the same seed, 95 % t intervals.",
            "",
            "| controller | no control | with FS | gain | min gap [m] | collisions |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            f"Paired difference (calibrated minus uncalibrated) over the {len(both)} seeds: {diff[0]:+.3f} m/s "
            f"[{diff[1]:+.3f}, {diff[2]:+.3f}]: the {better} scenario's FS gains more"
            + ("" if clear else " (the interval includes 0: not a clear difference)")
            + ".",
            "",
            f"Calibration ({a.mode}, shared, segments of {a.segment_s:g} s, {cal['observed']['steps']} steps of "
            f"{cal['observed']['n_vehicles']} vehicles): "
            + ", ".join(f"{n} = {v:.4g}" for n, v in zip(cal["param_names"], cal["params"], strict=True))
            + f"; speed RMSE {cal['rmse']['speed_mps']['before']:.3f} -> {cal['rmse']['speed_mps']['after']:.3f} m/s, "
            f"spacing RMSE {cal['rmse']['gap_m']['before']:.3f} -> {cal['rmse']['gap_m']['after']:.3f} m.",
        ]
    )
    (out / "loop.md").write_text(table + "\n")
    # what the fitted model predicts without control, beside what SUMO's drivers did (the wave or none)
    none = {k: ringsumo.simulate(s, "none").mean_speed for k, s in (("calibrated", calibrated), ("twin", sc))}
    table += (
        f"\n\nWithout control the internal simulator predicts {none['calibrated']:.3f} m/s on the calibrated "
        f"scenario and {none['twin']:.3f} m/s on the twin; SUMO's drivers ({sc.sumo.label()}) drove "
        f"{reps['calibrated'].baseline_mean_speed:.3f} m/s."
    )
    (out / "loop.md").write_text(table + "\n")
    record = {
        "human_model": a.human_model,
        "mode": a.mode,
        "segment_s": a.segment_s,
        "no_control_internal_mps": none,
        "seeds": seeds,
        "warmup_steps": warmup,
        "horizon_steps": horizon,
        "calibration": {k: cal[k] for k in ("param_names", "params", "rmse", "loss_before", "loss_after")},
        "fs": {k: {"params": [float(x) for x in o.x], "objective": float(o.fun)} for k, o in fits.items()},
        "validation": {k: s.to_json() for k, s in reps.items()},
        "difference_mps": {"mean": diff[0], "ci_low": diff[1], "ci_high": diff[2], "seeds": both},
    }
    (out / "loop.json").write_text(json.dumps(record, indent=2) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
