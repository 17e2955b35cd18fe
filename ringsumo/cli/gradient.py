"""``ringsumo gradient``: the loss and its exact adjoint gradient as JSON, against complex step on request."""

from __future__ import annotations

import sys

from ..errors import ConfigError
from ..io import to_json
from .options import params_args, params_from_args, scenario_args, scenario_from_args

CS_CHECK_TOL = 1e-6  # adjoint against complex step: they agree to ~1e-9 wherever the partials are right


def add_parser(sub):
    p = sub.add_parser("gradient", help="the loss and its adjoint gradient as JSON")
    scenario_args(p, out=False)
    params_args(p)
    p.add_argument(
        "--check",
        nargs="?",
        const="cs",
        choices=["cs", "fd"],
        help="compare with an independent derivative: cs (the default) complex step, which agrees with the "
        "adjoint to rounding; fd central finite differences, which on a long rough horizon do not "
        "settle as the step shrinks (use them on short horizons)",
    )
    p.add_argument("--fd-step", type=float, default=1e-5, help="relative finite-difference step (default 1e-5)")
    p.set_defaults(func=run)


def run(args):
    sc = scenario_from_args(args)
    if args.controller == "none":
        raise ConfigError("controller", "'none' has no parameters; choose one that has (ringsumo scenarios)")
    if not args.fd_step > 0:
        raise ConfigError("fd-step", f"must be > 0 (got {args.fd_step})")
    p = params_from_args(sc, args.controller, args.params, params_from=args.params_from)
    from .. import jobs

    g = jobs.gradient_job(sc, args.controller, p, check=args.check, fd_step=args.fd_step)
    out = {"scenario": sc.name, "controller": args.controller, **g.to_json()}
    sys.stdout.write(to_json(out))
    if args.check == "cs" and not out["relative_error_norm"] <= CS_CHECK_TOL:
        # complex step differentiates the controller's own accel: a disagreement means its partials are wrong
        w = out["worst_parameter"]
        print(
            f"ringsumo gradient: failed: the adjoint gradient disagrees with complex step (relative error "
            f"{out['relative_error_norm']:.2e} > {CS_CHECK_TOL:g}), most at parameter {w['name']} "
            f"({w['relative_error']:.2e}): check the controller's partials",
            file=sys.stderr,
        )
        return 1
    return 0
