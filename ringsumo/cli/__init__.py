"""The ``ringsumo`` command: one module per command (its parser and its run) over the application layer
(ringsumo.jobs, ringsumo.pipeline, ringsumo.sweep), the options they share in ``options``. With those, the only
place that joins the simulator, the optimiser and SUMO."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from ..errors import ConfigError, Interrupted, SimulationError, signal_name, signal_of
from . import (
    animate,
    gradient,
    netgen,
    optimize,
    pipeline,
    scenarios,
    simulate,
    stability,
    sweep,
    validate,
    warm,
    watch,
)
from .options import (  # noqa: F401  (the helpers tests and callers import from ringsumo.cli)
    _join_negative_values,
    _Parser,
    bounds_from_args,
    overrides_from_args,
    params_from_args,
    params_from_run,
    scenario_from_args,
)

# the commands, in the order `ringsumo --help` lists them: each a module with add_parser(sub) and run(args)
COMMANDS = (
    simulate,
    gradient,
    optimize,
    netgen,
    validate,
    stability,
    pipeline,
    sweep,
    watch,
    animate,
    scenarios,
    warm,
)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    ap = _Parser(
        prog="ringsumo",
        description="Optimise an AV controller on a ring road with an exact adjoint, "
        "then validate it in SUMO through libsumo.",
    )
    ap.add_argument("--version", action="version", version=f"ringsumo {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return ap


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def install_signal_handlers() -> dict:
    """SIGINT and SIGTERM become :class:`~ringsumo.errors.Interrupted` where the program is: the staging
    folders are removed on the way out, an optimisation keeps its best point, the exit status is 130 / 143.
    Returns the previous handlers."""
    return {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, signal.SIGTERM)}


def main(argv=None) -> int:
    args = build_parser().parse_args(_join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    previous = install_signal_handlers()
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"ringsumo {args.command}: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"ringsumo {args.command}: failed: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        print(f"ringsumo {args.command}: interrupted by {signal_name(e)}; no partial output left", file=sys.stderr)
        return 128 + signal_of(e)
    except BrokenPipeError:  # the reader went away (`ringsumo scenarios | head`): nothing left to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except Exception as e:  # a bug or an environment problem: one line; the traceback on request
        if os.environ.get("RINGSUMO_DEBUG"):
            raise
        first = str(e).splitlines()[0] if str(e) else ""
        print(
            f"ringsumo {args.command}: failed: {type(e).__name__}: {first} (set RINGSUMO_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 1
    finally:  # main() called from Python (the tests, a notebook) leaves the caller's handlers as they were
        for s, h in previous.items():
            signal.signal(s, h)
