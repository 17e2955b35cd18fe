"""The errors a user sees: bad input, an untrustworthy run, an interrupt."""

import re
import signal

# Line breaks (all that str.splitlines knows) and the other control characters but tab: escaped in a message, as
# repr escapes them. A field's name or a value quoted in a message is the user's text (a TOML key, a --set key,
# a file name) and may hold any of them.
_CONTROL = re.compile("[\x00-\x08\x0a-\x1f\x7f\x85\u2028\u2029]")


def one_line(text: str) -> str:
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1], text)


class ConfigError(ValueError):
    """Bad user input. ``str(err)`` is a single line that names the field and the allowed values.

    The CLI turns it into that line on stderr and exit status 2, with no traceback. ``field`` and ``message``
    keep the text as given; ``str(err)`` escapes the control characters in it, so that it stays one line.
    """

    def __init__(self, field: str, message: str):
        self.field, self.message = field, message
        super().__init__(one_line(f"{field}: {message}"))

    def __reduce__(self) -> tuple:  # rebuilt from its own arguments: a worker's bad input reaches the parent as itself
        return (type(self), (self.field, self.message))


class SimulationError(RuntimeError):
    """A run that produced something a user must not trust (collision, teleport, lost vehicle)."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised where the program happens to be (the CLI installs the handlers).

    Raised as an exception, a SIGTERM runs every ``finally`` and ``with`` on its way out: staging folders are
    removed and an optimiser can hand back the best point found so far. SIGTERM's default action kills the
    process on the spot and left hidden ``.partial-*`` folders behind.
    """

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)

    def __reduce__(self) -> tuple:
        return (type(self), (self.signum,))


def signal_of(exc: BaseException) -> int:
    """The signal behind an interrupt: a plain KeyboardInterrupt is Ctrl-C (SIGINT)."""
    return int(getattr(exc, "signum", signal.SIGINT))


def signal_name(exc: BaseException) -> str:
    return signal.Signals(signal_of(exc)).name


def ignore_sigint() -> None:
    """The initializer of worker processes: Ctrl-C reaches the whole process group, and the parent alone
    decides (it stops the workers and writes what finished) instead of every worker printing a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def terminate_children() -> None:
    """Stop this process's worker processes now: after an interrupt, an executor's shutdown alone would wait
    for the running tasks to finish."""
    import multiprocessing

    for child in multiprocessing.active_children():
        child.terminate()
