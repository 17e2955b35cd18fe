"""Output directories and files written atomically: a reader never sees a half-written result."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from .errors import ConfigError

RESULT_FILE = "results.json"


def _clean(o):
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def stderr_progress(msg: str):
    """Progress lines go to stderr, so stdout keeps only results (tables, JSON)."""
    print(msg, file=sys.stderr, flush=True)


def to_json(obj) -> str:
    """JSON with floats at full precision (repr round-trips), NaN/inf as null."""
    return json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n"


# The process's umask, read once: mkstemp and mkdtemp create private (0600 / 0700) entries, and outputs are
# for colleagues too, so they get the modes a plain open() or mkdir() would give.
_UMASK = os.umask(0)
os.umask(_UMASK)
FILE_MODE, DIR_MODE = 0o666 & ~_UMASK, 0o777 & ~_UMASK


def atomic_write_text(path, text: str):
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:  # an interrupt too: no hidden temporary file is left behind
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_toml(path, field: str) -> dict:
    """A TOML file as a dict; a missing or malformed file is a one-line ConfigError naming ``field``."""
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(field, f"file {path} not found") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(field, f"cannot read TOML file {path}: {str(e).splitlines()[0]}") from None


def write_json(path, obj):
    return atomic_write_text(path, to_json(obj))


class OutputDir:
    """A run's output directory, filled in a hidden staging directory and moved into place when complete.

    Refuses a directory that already holds a run (or anything else): a previous result is never mixed with
    or overwritten by a new one. On failure the staging directory is removed, so no partial run is left.
    """

    def __init__(self, out, field: str = "out"):
        self.final = Path(out)
        if self.final.exists():
            if not self.final.is_dir():
                raise ConfigError(field, f"{self.final} exists and is not a directory; choose a new directory")
            if (self.final / RESULT_FILE).exists():
                raise ConfigError(field, f"{self.final} holds a previous run ({RESULT_FILE}); choose a new directory")
            if any(self.final.iterdir()):
                raise ConfigError(field, f"{self.final} is not empty; choose a new or empty directory")
        parent = self.final.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:  # also a file standing where a directory should be
            raise ConfigError(field, f"cannot create {parent}: {e.strerror}") from None
        try:
            self.path = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.final.name}.partial-"))
        except OSError as e:
            raise ConfigError(field, f"cannot write in {parent}: {e.strerror}") from None
        os.chmod(self.path, DIR_MODE)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            if self.final.exists():
                self.final.rmdir()  # empty, checked above
            os.replace(self.path, self.final)
        else:
            shutil.rmtree(self.path, ignore_errors=True)
        return False
