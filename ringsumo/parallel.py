"""Independent tasks on a local process pool or a Dask scheduler, results as they finish.

One place for the choice, used by the SUMO replications (ringsumo.sumo.replicate) and, kept open across calls
(:func:`pool`), by the search in SUMO (ringsumo.jobs.optimize_in_sumo). Workers are fresh
interpreters (spawn): libsumo allows one simulation a process, and no libsumo state may be forked.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Generator, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from .errors import ConfigError, ignore_sigint, terminate_children


def map_unordered(
    fn: Callable[[Any], Any],
    items: Iterable[Any],
    workers: int = 1,
    scheduler: str = "",
    field: str = "scheduler",
    pool_for_one: bool = False,
) -> Generator[Any, None, None]:
    """fn(item) for every item: in this process (workers = 1, no scheduler), on ``workers`` processes, or on
    the Dask scheduler at ``scheduler`` (an address such as tcp://127.0.0.1:8786). Results come in completion
    order; fn must be importable by name (a module-level function). ``pool_for_one``: a worker process even for
    one worker or one item (a sweep keeps its points out of the calling process). Closing the iterator early (an
    interrupt in the caller) stops the running workers at once."""
    items = list(items)
    if not scheduler and (not items or (not pool_for_one and (workers <= 1 or len(items) <= 1))):
        for it in items:
            yield fn(it)
        return
    with pool(max(1, min(workers, len(items))), scheduler, field, processes_for_one=pool_for_one) as pmap:
        yield from pmap(fn, items)


def _dask_client(scheduler: str, field: str):
    """(a Dask client of ``scheduler``, Dask's as_completed), or a ConfigError naming ``field``."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError(field, "needs Dask: pip install 'ringsumo[dask]'") from None
    try:
        return Client(scheduler, timeout="20s"), dask_completed
    except (OSError, TimeoutError, ValueError) as e:
        raise ConfigError(field, f"cannot reach Dask scheduler {scheduler}: {e}") from None


@contextlib.contextmanager
def pool(workers: int = 1, scheduler: str = "", field: str = "scheduler", processes_for_one: bool = False):
    """``with pool(2) as pmap: for r in pmap(fn, items): ...``: :func:`map_unordered`, but the worker processes
    (or the Dask client) start once and serve every call inside the block (a search maps each generation: a
    fresh pool a generation would pay the workers' start, imports and kernel loading again and again). One
    worker and no scheduler: every call runs in this process, unless ``processes_for_one``. An interrupt in a
    call, or a call's results closed early, stops the workers at once."""
    if scheduler:
        client, dask_completed = _dask_client(scheduler, field)

        def on_dask(fn, items):
            futs = [client.submit(fn, it, pure=False) for it in items]
            for f in dask_completed(futs):
                yield f.result()

        try:
            yield on_dask
        finally:
            client.close()
        return
    if workers <= 1 and not processes_for_one:
        yield lambda fn, items: (fn(it) for it in items)
        return
    import multiprocessing

    ex = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=ignore_sigint
    )
    interrupted = False

    def on_pool(fn, items):
        nonlocal interrupted
        futs = [ex.submit(fn, it) for it in items]
        try:
            for f in as_completed(futs):
                yield f.result()
        except (KeyboardInterrupt, GeneratorExit):
            interrupted = True
            terminate_children()
            raise

    try:
        yield on_pool
    except KeyboardInterrupt:
        interrupted = True
        terminate_children()
        raise
    finally:
        if not interrupted:
            ex.shutdown(cancel_futures=True)
