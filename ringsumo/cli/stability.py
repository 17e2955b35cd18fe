"""``ringsumo stability``: the linear stability of a scenario's uniform flow under a controller
(ringsumo.linear_stability): eigenvalues of one step, growth rate, wave number, and on a road the
head-to-tail transfer function; results.json and the figures."""

from __future__ import annotations

import math
from pathlib import Path

from ..io import OutputDir, write_results
from .options import params_args, params_from_args, scenario_args, scenario_from_args


def add_parser(sub):
    p = sub.add_parser("stability", help="linear stability of the uniform flow: eigenvalues, growth rate, |G|")
    scenario_args(p, out=False)
    params_args(p)
    p.add_argument("--out", required=True, help="output directory (must be new or empty)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


def summary_line(r) -> str:
    """One line: the equilibrium, the verdict, the least stable mode (and a road's largest amplification)."""
    verdict = "stable" if r.stable else "UNSTABLE"
    growth = r.growth_rate_per_s
    fold = f", e-folding {1.0 / growth:.4g} s" if growth > 0 else ""
    where = ""
    if r.geometry != "road":
        wl = r.length_m / r.wave_number if r.wave_number else math.inf
        where = f", wave number {r.wave_number} (wavelength {wl:.4g} m)"
    line = (
        f"{r.scenario}  controller={r.controller}  equilibrium {r.equilibrium.speed_mps:.6g} m/s  {verdict}: "
        f"growth {growth:.6g} 1/s{fold}{where}; continuous time {r.continuous_growth_rate_per_s:.6g} 1/s"
    )
    if r.transfer is not None:
        t = r.transfer
        line += (
            f"; max amplification {t.max_amplification:.4f} at {t.at_omega_rad_per_s:.4g} rad/s "
            f"({'string stable' if t.string_stable else 'not string stable'})"
        )
    return line


def stability_job(sc, controller: str, params, out: Path, figures: bool = True) -> dict:
    """Analyse, then write results.json, config.json, scenario.toml and the figures into ``out``."""
    from .. import linear_stability

    r = linear_stability.analyse(sc, controller, params)
    return write_stability(r, sc, out, figures)


def write_stability(r, sc, out: Path, figures: bool = True) -> dict:
    from .. import plots
    from ..jobs import write_config

    res = r.to_json()
    write_config(out, sc, r.controller, r.params)
    if figures:
        for kind in plots.STABILITY_FIGURES if r.transfer is not None else ("eigenvalues",):
            plots.save(plots.stability_figure(r, kind), out / f"{kind}.png")
    write_results(out, res)
    return res


def run(args):
    sc = scenario_from_args(args)
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from .. import linear_stability

    r = linear_stability.analyse(sc, args.controller, p)  # a refusal (no equilibrium) before any folder exists
    with OutputDir(args.out) as out:
        write_stability(r, sc, out.path, figures=not args.no_figures)
    print(summary_line(r))
    print(f"wrote {args.out}/results.json")
    return 0
