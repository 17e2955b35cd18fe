"""``ringsumo scenarios``: the built-in scenarios and the controllers."""

from __future__ import annotations

from ..errors import ConfigError
from ..models.controllers import CONTROLLERS, get_controller
from ..scenario import builtin_names, load_scenario


def add_parser(sub):
    p = sub.add_parser("scenarios", help="list the built-in scenarios and controllers")
    p.set_defaults(func=run)


def run(args):
    for name in builtin_names():
        sc = load_scenario(name)
        where = sc.geo.describe(sc)
        print(
            f"{name:10s} n={sc.n_vehicles} {where} v_eq={sc.equilibrium_speed:.3f} m/s "
            f"a={sc.human.a} flavour={sc.flavour} dt={sc.dt} warm-up {sc.warmup_steps} steps "
            f"({sc.warmup_steps * sc.dt:g} s), horizon {sc.horizon_steps} steps ({sc.horizon_steps * sc.dt:g} s) "
            f"AVs={sc.n_av} ({sc.av_placement}, {sc.av_policy} parameters)"
        )
    from ..models import external

    extra = {}
    for name in external.installed():
        try:
            extra[name] = get_controller(name)
        except ConfigError as e:  # a broken third-party package: listed, not fatal
            print(f"controller {name:7s} (cannot load: {e})")
    for name, spec in {**CONTROLLERS, **extra}.items():
        print(f"controller {name:7s} {spec.description}")
        for n, u, d, x, (lo, hi) in zip(
            spec.param_names, spec.param_units, spec.default_params, spec.x0, spec.bounds, strict=True
        ):
            print(f"    {n:8s} [{u}]  default {d:g}  start {x:g}  bounds [{lo:g}, {hi:g}]")
    print("with av_policy = per-av each AV has its own parameters, named like d1@20 (d1 of the AV that is vehicle 20)")
    return 0
