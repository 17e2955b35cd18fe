"""The compiler settings of the compiled core, in one place, and the guard that keeps its disk cache honest.

Every kernel is ``numba.njit`` with

- ``cache=True``: compiled machine code is kept on disk, so only the first run after an install pays the
  compilation (``ringsumo warm`` does it once); numba writes the cache beside the sources, or, where
  site-packages is read-only, under ``NUMBA_CACHE_DIR`` (default: the user's cache folder);
- no ``fastmath``: IEEE arithmetic in the order written, which the agreement with SUMO to the bit needs;
- ``error_model="numpy"``: a division by zero gives inf/nan as in NumPy instead of raising, and the kernels
  need no zero checks in their inner loops.

numba invalidates a cached function only when *its own* source file changes, not when a kernel it calls (in
another file) does. :func:`check_cache` therefore flushes every core kernel's cache entries when any core
source file differs from the one the cache was built from (a digest kept beside the cache files).
"""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path
from typing import Any

import numba

_KERNELS: list = []  # every dispatcher made by njit below, for check_cache
_PACKAGE = Path(__file__).resolve().parent
# The files that define kernels (tests/test_layering.py checks that no kernel lives elsewhere), relative to the
# ringsumo package and to the optimiser package (ringsumo.optimizer, wherever it was found).
CORE_SOURCES = ("_jit.py", "kernels.py", "lanes.py", "models/*.py", "dynamics/*.py", "envs/_kernels.py")
OPTIMIZER_CORE_SOURCES = ("loss.py", "adjoint.py", "calibration.py")


def core_files() -> list[Path]:
    spec = importlib.util.find_spec("ringsumo.optimizer")
    assert spec is not None and spec.submodule_search_locations is not None
    opt = Path(list(spec.submodule_search_locations)[0]).resolve()
    files = [p for pattern in CORE_SOURCES for p in _PACKAGE.glob(pattern)]
    files += [p for pattern in OPTIMIZER_CORE_SOURCES for p in opt.glob(pattern)]
    return sorted(files)


def njit(fn: Any = None, **opts: Any) -> Any:
    """numba.njit with the core's settings (see the module docstring); usable as @njit or @njit(inline=...)."""

    def wrap(f: Any) -> Any:
        d = numba.njit(cache=True, error_model="numpy", **opts)(f)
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


def check_cache() -> None:
    """Flush the disk cache of every core kernel if the core's sources changed since it was written.

    The stamp is kept per source file, not per cache folder: the kernels of one folder are registered file by
    file as their modules are imported, and a folder-wide stamp written after the first file would have kept
    the next file's stale entries."""
    digest = _digest()
    by_file: dict = {}
    for d in _KERNELS:
        cache = getattr(d, "_cache", None)
        path = getattr(cache, "_cache_path", None)
        if path is not None:
            stem = Path(d.py_func.__code__.co_filename).stem
            by_file.setdefault((Path(path), stem), []).append(cache)
    for (path, stem), caches in by_file.items():
        tag = f"ringsumo-core-{stem}-{digest}.stamp"
        if (path / tag).exists():
            continue
        try:
            for c in caches:
                c.flush()
            for old in path.glob(f"ringsumo-core-{stem}-*.stamp"):
                old.unlink()
            for old in path.glob("ringsumo-core-????????????????.stamp"):  # the former folder-wide stamp
                old.unlink()
            path.mkdir(parents=True, exist_ok=True)
            (path / tag).touch()
        except OSError:  # a cache folder we cannot write: numba will not write there either
            pass


def specialised(dispatcher: Any, *args: Any) -> Any:
    """The compiled specialisation of ``dispatcher`` for the types of ``args``, callable with arguments of
    those types: for a call made once a step from Python (the SUMO coupling), where the dispatcher's typing of
    every argument costs several times the kernel (measured: 17 us a call through the dispatcher, 3 us
    through the specialisation, for the controller's acceleration). The call is made once here, so that the
    specialisation exists; without one that matches the types exactly, the dispatcher itself is returned."""
    dispatcher(*args)
    sig = tuple(numba.typeof(a) for a in args)
    result = dispatcher.overloads.get(sig)
    return dispatcher if result is None else result.entry_point
