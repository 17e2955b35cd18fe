"""The ``ringsumo`` command: one module per command (its parser and its run) over the application layer
(ringsumo.jobs, ringsumo.pipeline, ringsumo.sweep), the options they share in ``options``. With those, the only
place that joins the simulator, the optimiser and SUMO."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys

from .. import progress, provenance
from ..errors import ConfigError, Interrupted, SimulationError, signal_name, signal_of
from . import (
    animate,
    calibrate,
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
    Parser,
    bounds_from_args,
    join_negative_values,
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
    calibrate,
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


class _Version(argparse.Action):
    """``--version``: the package's version, then the rest of what results.json records of the software and
    the machine (ringsumo.provenance.collect), one ``key: value`` a line."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        record = provenance.collect()
        lines = [f"ringsumo {record['ringsumo_version']}"]
        lines += [f"{k}: {'-' if v is None else v}" for k, v in record.items() if k not in ("ringsumo_version", "argv")]
        print("\n".join(lines))
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="ringsumo",
        description="Optimise an AV controller on a ring road with an exact adjoint, "
        "then validate it in SUMO through libsumo.",
    )
    ap.add_argument(
        "--version",
        action=_Version,
        help="the version, the git commit, numba's, numpy's, scipy's and SUMO's versions, the machine",
    )
    sub = ap.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    for p in sub.choices.values():  # every command, here once rather than in each command's module
        verbosity_args(p)
    return ap


def verbosity_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("output").add_mutually_exclusive_group()
    g.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress lines or bars, nor compile notices: warnings and errors only",
    )
    g.add_argument("-v", "--verbose", action="store_true", help="debug lines too (each names the module it comes from)")


def _level(args) -> int:
    return progress.QUIET if args.quiet else progress.VERBOSE if args.verbose else progress.NORMAL


@contextlib.contextmanager
def _quiet_compiles(quiet: bool):
    """-q silences ringsumo._jit's compile notices too (RINGSUMO_QUIET_COMPILE, which the worker processes
    inherit); the variable is put back as it was, for a caller that runs main() again."""
    before = os.environ.get("RINGSUMO_QUIET_COMPILE")
    if quiet:
        os.environ["RINGSUMO_QUIET_COMPILE"] = "1"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("RINGSUMO_QUIET_COMPILE", None)
        else:
            os.environ["RINGSUMO_QUIET_COMPILE"] = before


_log = logging.getLogger(__name__)


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def _interrupt_behind(e: BaseException) -> BaseException | None:
    """The interrupt an exception was raised while handling, if any: a signal that lands inside a library
    (matplotlib drawing a frame) can make its clean-up fail with an error of its own, which then hides it."""
    seen = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


def install_signal_handlers() -> dict:
    """SIGINT and SIGTERM become :class:`~ringsumo.errors.Interrupted` where the program is: the staging
    folders are removed on the way out, an optimisation keeps its best point, the exit status is 130 / 143.
    Returns the previous handlers."""
    return {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, signal.SIGTERM)}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(join_negative_values(argv))
    previous = install_signal_handlers()
    try:
        with progress.to_stderr(_level(args)), _quiet_compiles(args.quiet), provenance.command(argv):
            _log.debug("%s", " ".join(f"{k}={v}" for k, v in provenance.collect().items() if k != "argv"))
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
        interrupt = _interrupt_behind(e)
        if interrupt is not None:  # the interrupt came first: that is what stopped the command
            name = signal_name(interrupt)
            print(f"ringsumo {args.command}: interrupted by {name}; no partial output left", file=sys.stderr)
            return 128 + signal_of(interrupt)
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
