"""Progress and logging, in one place: where a line goes, and whether long work is a bar or plain lines.

The library logs through :mod:`logging` under the ``ringsumo`` logger (each module under its own child,
``logging.getLogger(__name__)``); the package gives that logger a NullHandler, so a program that imports
ringsumo sees nothing unless it configures logging or asks (``progress=True`` on the long-running functions:
:func:`shown`). The command line installs :class:`StderrHandler` itself (:func:`to_stderr`: INFO, WARNING
under ``-q``, DEBUG under ``-v``).

Counted work (the rollouts of a search, the iterations of L-BFGS-B, SUMO's steps, the seeds of a replication,
the points of a sweep, the pipeline's tasks) is a :class:`Task`: a bar with its total and the time left where
that handler writes to a terminal, else a plain log line now and then (CI logs, files), which says the time
left too. Records logged in worker processes reach the parent's handler (:func:`from_workers`), so only the
parent draws on the terminal.
"""

from __future__ import annotations

import contextlib
import logging
import logging.handlers
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import IO, Any

ROOT = "ringsumo"  # the logger every ringsumo module's logger is a child of
QUIET, NORMAL, VERBOSE = logging.WARNING, logging.INFO, logging.DEBUG  # -q, neither, -v


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        # progress and warnings are the sentences the modules wrote, as the commands printed them before;
        # debug lines say which module speaks, since there are many of them
        msg = record.getMessage()
        return f"debug {record.name}: {msg}" if record.levelno <= logging.DEBUG else msg


class StderrHandler(logging.StreamHandler):
    """The one handler ringsumo installs (the CLI, or ``progress=True``): a record a line; while a
    :class:`Task` draws a bar on the same stream, the line is written above the bar instead of through it."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        super().__init__(stream if stream is not None else sys.stderr)
        self.setFormatter(_Formatter())
        self.bars = 0  # bars open on this stream

    @property
    def terminal(self) -> bool:
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError):  # no isatty, or a closed stream
            return False

    def emit(self, record: logging.LogRecord) -> None:
        if not self.bars:
            super().emit(record)
            return
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=self.stream)
            self.flush()
        except Exception:
            self.handleError(record)


def handler() -> StderrHandler | None:
    """The StderrHandler on the ``ringsumo`` logger, if one is installed."""
    return next((h for h in logging.getLogger(ROOT).handlers if isinstance(h, StderrHandler)), None)


@contextlib.contextmanager
def to_stderr(level: int = NORMAL, stream: IO[str] | None = None) -> Iterator[StderrHandler]:
    """ringsumo's records at ``level`` and above on stderr (or ``stream``) for the duration; the logger's
    previous state afterwards (the CLI's ``main`` may be called from Python, many times)."""
    log = logging.getLogger(ROOT)
    h = StderrHandler(stream)
    h.setLevel(level)
    before = log.level, log.propagate
    log.addHandler(h)
    log.setLevel(level)
    log.propagate = False  # a root handler the program has would print every line a second time
    try:
        yield h
    finally:
        log.removeHandler(h)
        log.setLevel(before[0])
        log.propagate = before[1]


def _shown_already() -> bool:
    """ringsumo's INFO records already reach a handler: the command line's, or the program's own logging."""
    log: logging.Logger | None = logging.getLogger(ROOT)
    if log is None or not log.isEnabledFor(logging.INFO):
        return False
    while log is not None:
        if any(not isinstance(h, logging.NullHandler) for h in log.handlers):
            return True
        log = log.parent if log.propagate else None
    return False


@contextlib.contextmanager
def shown(progress: bool) -> Iterator[None]:
    """What ``progress=True`` does on a public function: progress on stderr for the call, unless ringsumo's
    INFO records already reach a handler (the command line's, or the program's: each line once). ``False``
    leaves it to the program's logging."""
    if not progress or _shown_already():
        yield
        return
    with to_stderr(NORMAL):
        yield


def duration(seconds: float) -> str:
    """A wall time in words a person reads at a glance: 42 s, 7 min 5 s, 2 h 13 min."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {s % 3600 // 60} min"


class Task:
    """Counted work, shown as it advances (``with Task(log, label, total, unit) as t: t.update(k, line=...)``).

    With :func:`handler` writing to a terminal and ``log`` at INFO: a tqdm bar (label, k/total, the time left,
    ``status``), the lines logged at DEBUG only (``-v`` shows them above the bar). Otherwise each ``line`` is
    an INFO record, with the time left when there is a total. A total that is a bound (L-BFGS-B's ``maxiter``)
    makes the time left a bound too. Where INFO is off (a library caller, ``-q``) nothing is drawn."""

    def __init__(self, log: logging.Logger, label: str, total: int | None = None, unit: str = "") -> None:
        self.log, self.label, self.total, self.unit = log, label, total, unit
        self.done = 0
        self.t0 = time.perf_counter()
        self.bar: Any = None
        self._handler = handler()
        if self._handler is not None and self._handler.terminal and log.isEnabledFor(logging.INFO):
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                desc=label.strip(),
                unit=f" {unit}" if unit else "it",
                file=self._handler.stream,
                leave=False,
                dynamic_ncols=True,
            )
            self._handler.bars += 1

    def left(self) -> float | None:
        """The seconds left at the rate so far (None: no total, or nothing done yet)."""
        if not self.total or self.done <= 0:
            return None
        return (time.perf_counter() - self.t0) * max(0, self.total - self.done) / self.done

    def update(self, done: int, line: str | None = None, status: str = "") -> None:
        """``done``: the count reached; ``line``: this update's plain line (None: none for this one);
        ``status``: the bar's few words (the best objective so far, say)."""
        self.done = done
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
            if status:
                self.bar.set_postfix_str(status, refresh=True)
            if line is not None:
                self.log.debug(line)
        elif line is not None and self.log.isEnabledFor(logging.INFO):
            left = self.left()
            self.log.info(line if left is None else f"{line}  ({duration(left)} left)")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
            if self._handler is not None:
                self._handler.bars -= 1

    def __enter__(self) -> Task:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def optimisation(
    log: logging.Logger, tag: str, method: str, budget: int, maxiter: int, fits: int = 1
) -> Iterator[Callable[..., None] | None]:
    """The ``progress`` callback to hand ringsumo.optimizer's ``method`` (None where it takes none), as a
    :class:`Task` under ``tag``: the global search's rollouts of ``budget`` (a line every tenth generation,
    the others at DEBUG), L-BFGS-B's iterations of at most ``maxiter`` (a line each). ``fits`` optimisations
    run one after another (a calibration's per-vehicle fits) make one total."""
    if method == "global":
        with Task(log, tag, budget * fits, "rollouts") as task:
            earlier, last = 0, 0  # rollouts of the fits before this one; the last count this fit reported

            def per_generation(gen: int, f: float, m: float, n: int) -> None:
                nonlocal earlier, last
                if n < last:  # the next fit began
                    earlier += last
                last = n
                line = f"{tag} generation {gen:4d}  rollouts {n:5d}  best objective {f:.6e}  mean speed {m:.4f} m/s"
                status = f"best {f:.6g}, {m:.3f} m/s"
                if gen == 1 or gen % 10 == 0:
                    task.update(earlier + n, line, status)
                else:
                    task.update(earlier + n, status=status)
                    log.debug(line)

            yield per_generation
    elif method == "local":
        with Task(log, tag, maxiter * fits, "iterations") as task:
            count = 0

            def per_iteration(it: int, f: float, m: float) -> None:
                nonlocal count
                count += 1
                task.update(
                    count, f"{tag} iter {it:3d}  objective {f:.6e}  mean speed {m:.4f} m/s", f"{f:.6g}, {m:.3f} m/s"
                )

            yield per_iteration
    else:  # multistart reports no progress of its own
        yield None


class _Dispatch(logging.Handler):
    """A record from a worker, handled by this process's logger of the same name (its handlers, its level)."""

    def emit(self, record: logging.LogRecord) -> None:
        log = logging.getLogger(record.name)
        if log.isEnabledFor(record.levelno):
            log.handle(record)


@contextlib.contextmanager
def from_workers(ctx: Any) -> Iterator[tuple[Any, int]]:
    """The arguments of :func:`worker_init` for the workers of a pool made from ``ctx`` (a multiprocessing
    context): what they log is shown here, by this process's handlers, as it arrives."""
    queue = ctx.Queue()
    queue.cancel_join_thread()  # a worker terminated mid-write must not keep this process from exiting
    dispatch = _Dispatch()

    def listen() -> None:
        while True:
            try:
                record = queue.get()
            except (EOFError, OSError):
                return
            if record is None:
                return
            dispatch.handle(record)

    thread = threading.Thread(target=listen, name="ringsumo-worker-logs", daemon=True)
    thread.start()
    try:
        yield queue, logging.getLogger(ROOT).getEffectiveLevel()
    finally:
        try:
            queue.put_nowait(None)
        except (OSError, ValueError):
            pass
        thread.join(timeout=5.0)


def worker_init(queue: Any, level: int) -> None:
    """In a worker process (a pool's initializer): ringsumo's records at ``level`` go to the parent
    (:func:`from_workers`); nothing is drawn here."""
    log = logging.getLogger(ROOT)
    log.handlers[:] = [logging.handlers.QueueHandler(queue)]
    log.setLevel(level)
    log.propagate = False
