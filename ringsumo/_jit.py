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
from pathlib import Path
from typing import Any

import numba

_KERNELS: list = []  # every dispatcher made by njit below, for check_cache
_TOP = Path(__file__).resolve().parent.parent
# The files that define kernels (tests/test_layering.py checks that no kernel lives elsewhere).
CORE_SOURCES = (
    "ringsumo/_jit.py",
    "ringsumo/kernels.py",
    "ringsumo/lanes.py",
    "ringsumo/models/*.py",
    "ringsumo/dynamics/*.py",
    "optimizer/loss.py",
    "optimizer/adjoint.py",
)


def core_files() -> list[Path]:
    return sorted(p for pattern in CORE_SOURCES for p in _TOP.glob(pattern))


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
        h.update(p.relative_to(_TOP).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def check_cache() -> None:
    """Flush the disk cache of every core kernel if the core's sources changed since it was written."""
    tag = f"ringsumo-core-{_digest()}.stamp"
    by_dir: dict = {}
    for d in _KERNELS:
        cache = getattr(d, "_cache", None)
        path = getattr(cache, "_cache_path", None)
        if path is not None:
            by_dir.setdefault(Path(path), []).append(cache)
    for path, caches in by_dir.items():
        if (path / tag).exists():
            continue
        try:
            for c in caches:
                c.flush()
            for old in path.glob("ringsumo-core-*.stamp"):
                old.unlink()
            path.mkdir(parents=True, exist_ok=True)
            (path / tag).touch()
        except OSError:  # a cache folder we cannot write: numba will not write there either
            pass
