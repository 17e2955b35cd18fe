"""Which commit of the code wrote a run, beside the installed version (``ringsumo.__version__``, read from the
package metadata), when the package runs from a git checkout.

``git_commit()`` is the short hash of HEAD, with ``+dirty`` when tracked files differ from it (as ``git
describe --dirty`` counts: untracked files, such as run folders written into the checkout, do not). It is None
where the package is not a checkout's (an installed wheel), where git is not installed, or where git fails.
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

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


def commit_of(root: Path) -> str | None:
    """The short commit of the checkout whose top level is ``root`` (``+dirty`` with changes), else None.

    A ``root`` inside some other repository (a virtual environment's site-packages in a project's folder) is
    not that repository's checkout of ringsumo: None."""
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != Path(root).resolve():
        return None
    head = _git(root, "rev-parse", "--short", "HEAD")
    if not head:
        return None
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    if status is None:
        return None
    return head + ("+dirty" if status else "")


@functools.cache
def git_commit() -> str | None:
    """The commit this process's ringsumo runs from (:func:`commit_of` its source root), asked once."""
    return commit_of(SOURCE_ROOT)
