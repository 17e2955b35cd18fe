"""``ringsumo pipeline``: the paper's scenario optimised, validated in SUMO, stressed and reported."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import ConfigError, signal_name, signal_of
from .options import check_method_args, method_args

# rollouts an optimisation in the pipeline: few enough for its nine optimisations to keep within the pipeline's
# time target with the road stage, as many as keep Table 1 and sumo-twin as good as more did (docs/benchmarks.md)
PIPELINE_BUDGET = 1000


def add_parser(sub):
    p = sub.add_parser(
        "pipeline", help="reproduce Table 1, validate on sumo-twin in SUMO, transfer, sensitivity, road and stress"
    )
    p.add_argument("--out", help="output directory (default runs/<timestamp>)")
    p.add_argument("--quick", action="store_true", help="short horizons, for smoke runs")
    p.add_argument("--workers", type=int, default=2, help="processes for the independent stages (default 2)")
    method_args(p, budget=PIPELINE_BUDGET)
    p.set_defaults(func=run)


def run(args):
    from .. import pipeline

    out = args.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}"
    if args.workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (got {args.workers})")
    check_method_args(args)
    try:
        return pipeline.run_pipeline(
            out,
            quick=args.quick,
            workers=args.workers,
            method=args.method,
            budget=args.budget,
            seed=args.seed,
        )
    except KeyboardInterrupt as e:  # run_pipeline kept the finished stages before passing it on
        kept = (
            f"the stages that finished are in {out}/results.json and report.md (marked interrupted)"
            if (Path(out) / "results.json").exists()
            else "no partial output left"
        )
        print(f"ringsumo pipeline: interrupted by {signal_name(e)}; {kept}", file=sys.stderr)
        return 128 + signal_of(e)
