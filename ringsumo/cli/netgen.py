"""``ringsumo netgen``: the SUMO files of scenarios."""

from __future__ import annotations

from pathlib import Path

from ..io import OutputDir
from ..scenario import builtin_names, load_scenario
from .options import overrides_from_args


def add_parser(sub):
    p = sub.add_parser("netgen", help="generate the SUMO network, routes and sumocfg of scenarios")
    p.add_argument(
        "--scenario", action="append", help="built-in name or FILE.toml (repeatable; default: every built-in)"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a field of every scenario, e.g. --set n_vehicles=30",
    )
    p.add_argument(
        "--out",
        required=True,
        type=Path,
        help="new or empty directory; one folder per scenario in it (refresh the committed nets with "
        "`rm -r sumo_nets && ringsumo netgen --out sumo_nets`)",
    )
    p.set_defaults(func=run)


def run(args):
    overrides = overrides_from_args(args.set)
    scenarios = [load_scenario(name, overrides) for name in args.scenario or list(builtin_names())]
    from ..sumo import netgen

    with OutputDir(args.out) as out:  # like every command: a new or empty directory, nothing partial left
        written = [(sc, netgen.write_scenario_files(sc, out.path)) for sc in scenarios]
    for sc, files in written:
        print(f"{sc.name}: " + ", ".join(str(args.out / f.relative_to(out.path)) for f in files.values()))
    return 0
