"""Which software, on which machine, wrote a run: :func:`collect` builds the record every results.json holds
(``provenance``, docs/results.md) and ``ringsumo --version`` prints.

The commit is HEAD's when the package runs from a git checkout, with whether tracked files differ from it (as
``git describe --dirty`` counts: untracked files, such as run folders written into the checkout, do not). It
is None where the package is not a checkout's (an installed wheel), where git is not installed, or where git
fails. ``git_commit()`` is the same in one word, for config.json: the short hash, ``+dirty`` with changes.
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
import subprocess
import sys
from collections.abc import Iterator, Sequence
from importlib import metadata
from pathlib import Path

from .version import VERSION

# the folder that holds the ringsumo package: a checkout's top level when the package runs from one
SOURCE_ROOT = Path(__file__).resolve().parent.parent
GIT_TIMEOUT_S = 10.0


def _git(root: Path, *args: str) -> str | None:
    try:
        p = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=False
        )
    except (OSError, subprocess.SubprocessError):  # no git on PATH, or it hung
        return None
    return p.stdout.strip() if p.returncode == 0 else None


def checkout_of(root: Path) -> tuple[str, bool] | None:
    """(HEAD's full hash, whether tracked files differ from it) of the checkout whose top level is ``root``,
    else None. A ``root`` inside some other repository (a virtual environment's site-packages in a project's
    folder) is not that repository's checkout of ringsumo: None."""
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != Path(root).resolve():
        return None
    head = _git(root, "rev-parse", "HEAD")
    if not head:
        return None
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    if status is None:
        return None
    return head, bool(status)


def commit_of(root: Path) -> str | None:
    """The short commit of the checkout whose top level is ``root`` (``+dirty`` with changes), else None."""
    state = checkout_of(root)
    if state is None:
        return None
    short = _git(root, "rev-parse", "--short", state[0])
    return None if short is None else short + ("+dirty" if state[1] else "")


@functools.cache
def git_commit() -> str | None:
    """The commit this process's ringsumo runs from (:func:`commit_of` its source root), asked once."""
    return commit_of(SOURCE_ROOT)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str | None:
    """The processor's model name (Linux: /proc/cpuinfo; elsewhere what ``platform`` knows), else None."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Hardware", "cpu model") and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or None


def _usable_cpus() -> int | None:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count()


@functools.cache
def _static() -> dict[str, object]:
    """The part of the record that does not change while the process runs (git and the packages, asked once)."""
    state = checkout_of(SOURCE_ROOT)
    # SUMO as the coupling reads it (ringsumo.sumo.runner.sumo_version: libsumo's distribution), here without
    # importing libsumo or checking the pin, so that a run without SUMO still records the rest
    sumo = _version("libsumo") or _version("eclipse-sumo")
    return {
        "ringsumo_version": VERSION,
        "git_commit": None if state is None else state[0],
        "git_dirty": None if state is None else state[1],
        "numba_version": _version("numba"),
        "numpy_version": _version("numpy"),
        "scipy_version": _version("scipy"),
        "sumo_version": sumo,
        "python_version": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": _usable_cpus(),
    }


_COMMANDS: list[list[str]] = []  # the command lines ringsumo.cli.main runs, innermost last


@contextlib.contextmanager
def command(argv: Sequence[str]) -> Iterator[None]:
    """While ``ringsumo.cli.main`` runs ``argv``: the record's ``argv`` is ``["ringsumo", *argv]``, also where
    main() was called from Python (a test, a notebook), whose own sys.argv is another program's."""
    _COMMANDS.append(["ringsumo", *argv])
    try:
        yield
    finally:
        _COMMANDS.pop()


def collect() -> dict[str, object]:
    """Which software, on which machine and by which command line, is running: results.json's ``provenance``
    (docs/results.md lists the keys). Anything that cannot be found is None; nothing here raises."""
    return {**_static(), "argv": list(_COMMANDS[-1] if _COMMANDS else sys.argv)}
