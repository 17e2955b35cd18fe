"""The compiler settings of the compiled core, in one place, and the guard that keeps its disk cache honest.

Every kernel is ``numba.njit`` with

- ``cache=True``: compiled machine code is kept on disk, so only the first run after an install pays the
  compilation (``ringsumo warm`` does it once); numba writes the cache beside the sources, or, where
  site-packages is read-only, under ``NUMBA_CACHE_DIR`` (default: the user's cache folder);
- no ``fastmath``: IEEE arithmetic in the order written, which the agreement with SUMO to the bit needs;
- ``error_model="numpy"``: a division by zero gives inf/nan as in NumPy instead of raising, and the kernels
  need no zero checks in their inner loops;
- ``nogil=True``: a kernel releases Python's lock while it runs, so that :func:`over_rings` shares a batch's
  rings among the cores with threads, each calling the very kernel the serial run calls (no second, parallel
  compilation of any kernel, and batched results equal to the serial ones to the bit);
- a disk cache whose compiles are shared among processes (:class:`SharedCompileCache`): two processes that need
  the same uncompiled kernel at once (the pipeline's workers, pytest's, ``warm``'s) compile it once.

numba invalidates a cached function only when *its own* source file changes, not when a kernel it calls (in
another file) does. :func:`check_cache` therefore flushes every core kernel's cache entries when any core
source file differs from the one the cache was built from (a digest kept beside the cache files).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import logging
import os
import re
import time
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numba
from numba.core import event
from numba.core.caching import FunctionCache

_KERNELS: list = []  # every dispatcher made by njit below, for check_cache
_SPECIALISED: list = []  # every kernel factory made by specialise below, for check_cache
_PACKAGE = Path(__file__).resolve().parent
# The files that define kernels (tests/test_layering.py checks that no kernel lives elsewhere), relative to the
# ringsumo package and to the optimiser package (ringsumo.optimizer, wherever it was found).
CORE_SOURCES = ("_jit.py", "kernels.py", "lanes.py", "soa.py", "models/*.py", "dynamics/*.py", "envs/_kernels.py")
OPTIMIZER_CORE_SOURCES = ("loss.py", "adjoint.py", "calibration.py")


def core_files() -> list[Path]:
    spec = importlib.util.find_spec("ringsumo.optimizer")
    assert spec is not None and spec.submodule_search_locations is not None
    opt = Path(list(spec.submodule_search_locations)[0]).resolve()
    files = [p for pattern in CORE_SOURCES for p in _PACKAGE.glob(pattern)]
    files += [p for pattern in OPTIMIZER_CORE_SOURCES for p in opt.glob(pattern)]
    return sorted(files)


class SharedCompileCache(FunctionCache):
    """numba's disk cache of one kernel, whose compiles are shared among processes. numba looks an entry up and,
    missing it, compiles it; two processes that miss the same entry at once both compile it (a cold
    ``ringsumo pipeline`` compiled 37 entries twice, sumo-twin's adjoint among them: both workers start with a
    sumo-twin optimisation). Here a miss takes the entry's lock (a file beside the index, flock'd) and looks
    again: a process that finds the lock held waits for the other one's compile and loads its entry. The lock
    is held until the entry is saved, or until the compile failed (:class:`_ReleaseOnFailure`). The locks of a
    kernel and of the kernels it calls nest in the order of the calls, which has no cycles, so two processes
    cannot wait for each other. Without fcntl (not POSIX) the cache is numba's own."""

    def __init__(self, py_func: Any) -> None:
        super().__init__(py_func)
        self._held: dict[str, Any] = {}

    def _lock_path(self, sig: Any) -> Path:
        tag = hashlib.sha256(str(sig).encode()).hexdigest()[:16]
        return Path(self._cache_path) / f"{self._impl.filename_base}.{tag}.lock"

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        cres = super().load_overload(sig, target_context)
        if cres is not None:
            return cres
        try:
            import fcntl

            f = open(self._lock_path(sig), "a")  # noqa: SIM115  (held past this call: closed by release)
        except (ImportError, OSError):  # no fcntl, or a folder numba cannot write to either
            return None
        fcntl.flock(f, fcntl.LOCK_EX)  # waits while another process compiles this entry
        cres = super().load_overload(sig, target_context)  # that process's entry, if there was one
        if cres is not None:
            f.close()  # (closing the file releases its lock)
            return cres
        self._held[str(sig)] = f
        return None

    def save_overload(self, sig: Any, data: Any) -> None:
        try:
            super().save_overload(sig, data)
        finally:
            self.release(str(sig))

    def release(self, key: str | None = None) -> None:
        """The lock of the entry ``key`` (a signature's text; None: every lock this cache holds)."""
        for k in [key] if key is not None else list(self._held):
            f = self._held.pop(k, None)
            if f is not None:
                f.close()


class _ReleaseOnFailure(event.Listener):
    """A compile that raised saves nothing: its kernel's locks go with it (a failed typing of a user's controller
    in a long-lived process must not hold other processes back)."""

    def on_start(self, ev: Any) -> None:
        pass

    def on_end(self, ev: Any) -> None:
        cache = getattr(ev.data.get("dispatcher"), "_cache", None)
        # the exception the compile ended with, if any (numba's Event.is_failed says the opposite: numba 0.6x)
        if getattr(ev, "_exc_details", None) is not None and isinstance(cache, SharedCompileCache):
            cache.release()


event.register("numba:compile", _ReleaseOnFailure())


def njit(fn: Any = None, **opts: Any) -> Any:
    """numba.njit with the core's settings (see the module docstring); usable as @njit or @njit(inline=...)."""

    def wrap(f: Any) -> Any:
        d = numba.njit(cache=True, error_model="numpy", nogil=True, **opts)(f)
        d._cache = SharedCompileCache(d.py_func)  # (numba's own, with its compiles shared among processes)
        _KERNELS.append(d)
        return d

    return wrap(fn) if fn is not None else wrap


def _digest() -> str:
    """A digest of numba's version and of every core source file."""
    h = hashlib.sha256(numba.__version__.encode())
    for p in core_files():
        h.update(f"{p.parent.name}/{p.name}".encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _cache_path(py_func: Any) -> Path | None:
    """The folder numba keeps ``py_func``'s cache files in (beside the source, or under NUMBA_CACHE_DIR)."""
    try:
        return Path(FunctionCache(py_func)._cache_path)
    except RuntimeError:  # no folder numba can write for this source
        return None


def check_cache() -> None:
    """Flush the disk cache of every core kernel if the core's sources changed since it was written.

    The stamp is kept per source file, not per cache folder: the kernels of one folder are registered file by
    file as their modules are imported, and a folder-wide stamp written after the first file would have kept
    the next file's stale entries. A source file's specialised kernels (:func:`specialise`) are made on first
    use, after this check: their cache files are found by name (numba names them after the source file)."""
    digest = _digest()
    by_file: dict = {}
    for d in _KERNELS:
        cache = getattr(d, "_cache", None)
        path = getattr(cache, "_cache_path", None)
        if path is not None:
            stem = Path(d.py_func.__code__.co_filename).stem
            by_file.setdefault((Path(path), stem), []).append(cache)
    for factory in _SPECIALISED:
        path = _cache_path(factory.build)
        if path is not None:
            by_file.setdefault((path, Path(factory.build.__code__.co_filename).stem), [])
    for (path, stem), caches in by_file.items():
        tag = f"ringsumo-core-{stem}-{digest}.stamp"
        if (path / tag).exists():
            continue
        try:
            path.mkdir(parents=True, exist_ok=True)
            with _folder_lock(path):
                # under the lock, again: processes that import the core at once (pytest's workers, a pool)
                # flush once; a second flush would delete what the first process has compiled since
                if (path / tag).exists():
                    continue
                for c in caches:
                    c.flush()
                for old in path.glob(f"{stem}.*__*-*.nb[ic]"):  # the specialised kernels' entries (their names: _name)
                    old.unlink()
                for old in path.glob(f"{stem}.*.lock"):  # the entries' compile locks (SharedCompileCache), stale too
                    old.unlink()
                for old in path.glob(f"ringsumo-core-{stem}-*.stamp"):
                    old.unlink()
                for old in path.glob("ringsumo-core-????????????????.stamp"):  # the former folder-wide stamp
                    old.unlink()
                (path / tag).touch()
        except OSError:  # a cache folder we cannot write: numba will not write there either
            pass


@contextlib.contextmanager
def _folder_lock(path: Path) -> Iterator[None]:
    """An exclusive lock on a cache folder among processes (an advisory lock file; none where fcntl is not)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(path / "ringsumo-core.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class Specialised:
    """A kernel compiled per choice: ``factory[choice]`` is the numba dispatcher of ``build(*choice)``, made on
    first use and kept; ``choice`` is a tuple of small integers (the flavour, IDM form and geometry codes of
    ringsumo.kernels.Choice, say).

    ``build`` returns the kernel's Python function for that choice, a closure over the choice's integers: numba
    reads a closure's integers as constants and prunes every branch on them before it types anything (the
    dispatches of ringsumo.kernels compare those constants), so each specialisation compiles its own path and
    nothing else. The cache stays warm across processes: each specialisation gets its own name, hence its own
    index file in numba's disk cache (numba keys an entry on the bytecode and the closure's values, which are
    plain integers here). ``calls`` names the specialised kernels the function calls, by the global name it
    calls them by: each specialisation sees that name bound to the callee's specialisation for the same choice
    (or, for a :class:`PerChoice`, to the compiled function it picks in Python for the choice).
    They are bound as globals, not closed over, since numba keys its cache on a closure's contents and a
    dispatcher's key is new in every process (numba's uuid), which would recompile it in every process.

    ``check(choice)`` refuses an unknown choice in Python, before anything compiles (a ConfigError naming the
    choices), and returns the choice in words, which name the specialisation; ``what`` names the kernel in the
    line a compile prints (:class:`_CompileNotice`)."""

    def __init__(self, build: Callable, check: Callable, calls: dict | None = None, what: str = "", **opts: Any):
        self.build, self.check, self.calls, self.opts = build, check, dict(calls or {}), opts
        self.what = what or build.__name__
        self.__name__ = self.__qualname__ = build.__name__
        self._made: dict = {}
        _SPECIALISED.append(self)

    def __getitem__(self, choice: tuple) -> Any:
        d = self._made.get(choice)
        if d is None:
            d = self._made[choice] = self._make(tuple(choice))
        return d

    def _make(self, choice: tuple) -> Any:
        words = self.check(choice)
        name = re.sub(r"\W+", "_", words)
        f = self.build(*choice)
        if self.calls:
            glob = dict(f.__globals__)
            glob.update({g: callee[choice] for g, callee in self.calls.items()})
            f = types.FunctionType(f.__code__, glob, f.__name__, f.__defaults__, f.__closure__)
        f.__qualname__ = f"{self.build.__name__}__{name}"  # its own entry in the disk cache (see the class)
        d = njit(**self.opts)(f)
        _NOTICES[d] = (self, words)
        return d

    def __call__(self, *args: Any) -> Any:
        """A kernel factory runs nothing itself: inside another specialised kernel its name is bound to the
        callee's specialisation (``calls``); from Python, ``factory[choice](...)``."""
        raise TypeError(f"{self.__name__} is compiled per choice: call {self.__name__}[choice](...)")

    @property
    def made(self) -> dict:
        """The specialisations made in this process, by choice."""
        return dict(self._made)


class PerChoice:
    """A compiled function picked in Python for a kernel's choice: ``pick(choice)`` (ringsumo.models.idm.idm, the
    IDM of the choice's form). Named in a specialised kernel's ``calls``, the kernel's global of that name is bound
    to the pick for its choice, so that numba inlines that function alone: a branch on the choice's code inside an
    inlined helper had numba inline every branch's callees before it pruned the dead ones."""

    def __init__(self, pick: Callable[[tuple], Any], name: str) -> None:
        self.pick, self.__name__ = pick, name

    def __getitem__(self, choice: tuple) -> Any:
        return self.pick(tuple(choice))

    def __call__(self, *args: Any) -> Any:
        raise TypeError(f"{self.__name__} is picked per choice: name it in a specialised kernel's calls")


def specialise(
    check: Callable, calls: dict | None = None, what: str = "", **opts: Any
) -> Callable[[Callable], Specialised]:
    """Decorator: ``build`` (a function of the choice's integers returning the kernel's Python function) becomes
    a :class:`Specialised` kernel factory; ``opts`` are njit's (``parallel=True``, say)."""

    def wrap(build: Callable) -> Specialised:
        return Specialised(build, check, calls, what, **opts)

    return wrap


_NOTICES: dict = {}  # specialised dispatcher -> (its factory, its choice in words)


_log = logging.getLogger("ringsumo.compile")


class _CompileNotice(event.Listener):
    """Says, in one line, when a command has to compile a specialised kernel, before it does ("compiling
    the adjoint for sumo, sumo IDM, lanes, once, about 20 s") and the time it took after. numba signals a compile
    only where its disk cache has no entry: a cached kernel loads silently. The kernels it compiles inside
    (its callees) are part of the line. The estimate is the kernel's cold compile measured by
    benchmarks/bench_compile.py (ringsumo._compile_estimates). The lines go to the ``ringsumo.compile`` logger
    (ringsumo.progress): on stderr from the command line (not with -q), and from Python where logging is shown
    (``progress=True``, or a handler of the caller's). RINGSUMO_QUIET_COMPILE=1 silences them."""

    def __init__(self) -> None:
        self.depth = 0
        self.outer: tuple | None = None

    def on_start(self, ev: Any) -> None:
        self.depth += 1
        notice = _NOTICES.get(ev.data.get("dispatcher"))
        if self.outer is None and notice is not None:
            self.outer = (self.depth, notice, time.perf_counter())
            if not os.environ.get("RINGSUMO_QUIET_COMPILE"):
                from ._compile_estimates import ESTIMATES

                factory, words = notice
                est = ESTIMATES.get(factory.__name__)
                about = (f", about {est:.0f} s" if est >= 1.0 else ", under a second") if est else ""
                cx = " (complex numbers: a complex-step check)" if "complex" in str(ev.data.get("args")) else ""
                _log.info(f"ringsumo: compiling {factory.what} for {words}{cx}, once{about}")

    def on_end(self, ev: Any) -> None:
        if self.outer is not None and self.outer[0] == self.depth:
            _, (factory, words), t0 = self.outer
            self.outer = None
            if not os.environ.get("RINGSUMO_QUIET_COMPILE"):
                took = time.perf_counter() - t0
                _log.info(f"ringsumo: compiled {factory.what} for {words} in {took:.1f} s")
        self.depth -= 1


event.register("numba:compile", _CompileNotice())


PARALLEL_MIN_RINGS = 4  # below this the threads cost more than they save
_POOL: list = []  # the threads over_rings shares rings among, made on first use


@functools.cache
def cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def over_rings(kernel: Any, B: int, *args: Any, parallel: bool | None = None, align: int = 1) -> None:
    """``kernel(*args, b0, b1)`` (a dispatcher, or a compiled specialisation: ``specialised``) over the rings
    b0 .. b1 - 1 of a batch of B: in one call, or (``parallel``;
    None: from PARALLEL_MIN_RINGS rings on, where there is more than one core) in one contiguous block of
    rings a core, side by side in threads (the kernels release Python's lock: ``nogil``), each block starting
    at a multiple of ``align`` rings. Each ring's arithmetic is the same either way, and no two blocks write
    the same ring's outputs."""
    n = cores()
    if parallel is None:
        parallel = B >= PARALLEL_MIN_RINGS and n > 1
    if not parallel or n == 1 or B < 2:
        kernel(*args, 0, B)
        return
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL.append(ThreadPoolExecutor(n, thread_name_prefix="ringsumo-rings"))
    k = min(n, B)
    edges = sorted({min(B, -(-(B * j // k) // align) * align) for j in range(k + 1)})  # (ceil to align)
    k = len(edges) - 1

    def others() -> list:
        return [_POOL[0].submit(kernel, *args, edges[j], edges[j + 1]) for j in range(1, k)]

    # the first block runs in this thread; a kernel never called yet compiles there before the others start
    rest = others() if getattr(kernel, "signatures", True) else []
    kernel(*args, edges[0], edges[1])
    for f in rest or others():
        f.result()


def specialised(dispatcher: Any, *args: Any) -> Any:
    """The compiled specialisation of ``dispatcher`` for the types of ``args``, callable with arguments of
    those types: for a call made once a step from Python (the SUMO coupling), where the dispatcher's typing of
    every argument costs several times the kernel (for the controller's acceleration). The call is made once
    here, so that the specialisation exists; without one that matches the types exactly, the dispatcher itself
    is returned."""
    dispatcher(*args)
    sig = tuple(numba.typeof(a) for a in args)
    result = dispatcher.overloads.get(sig)
    return dispatcher if result is None else result.entry_point
