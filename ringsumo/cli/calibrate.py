"""``ringsumo calibrate``: fit the human drivers' IDM to observed trajectories; results.json, a figure of observed
against fitted trajectories and calibrated.toml, the scenario with the fitted drivers."""

from __future__ import annotations

from ..io import OutputDir
from .options import calibration_args, calibration_options_from_args, scenario_args, scenario_from_args


def add_parser(sub):
    p = sub.add_parser("calibrate", help="fit the human drivers' IDM to observed trajectories (adjoint gradient)")
    scenario_args(p, controller=False, out=False)
    p.add_argument("--out", required=True, help="output directory (must be new or empty)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figure")
    calibration_args(p)
    p.set_defaults(func=run)


def run(args):
    sc = scenario_from_args(args)
    opts = calibration_options_from_args(args)
    from ..calibration import check_options, run_calibration

    check_options(sc, opts)  # before anything is created
    with OutputDir(args.out) as out:
        r = run_calibration(sc, args.trajectories, opts, out.path, net=args.net, figures=not args.no_figures)
    rec = r.record
    shown = ", ".join(f"{n}={v:.6g}" for n, v in zip(rec["param_names"][:10], rec["params"][:10], strict=True))
    more = f" (+{len(rec['params']) - 10} more)" if len(rec["params"]) > 10 else ""
    print(
        f"{sc.name}  {rec['mode']}  {len(rec['fitted_vehicles'])} vehicle(s)  {shown}{more}\n"
        f"loss {rec['loss_before']:.6g} -> {rec['loss_after']:.6g}  speed RMSE "
        f"{rec['rmse']['speed_mps']['before']:.4g} -> {rec['rmse']['speed_mps']['after']:.4g} m/s  spacing RMSE "
        f"{rec['rmse']['gap_m']['before']:.4g} -> {rec['rmse']['gap_m']['after']:.4g} m"
    )
    print(f"wrote {args.out}/results.json and {args.out}/calibrated.toml")
    return 0
