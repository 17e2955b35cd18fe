"""Output directories and files written atomically: a reader never sees a half-written result."""

from __future__ import annotations

import json
import logging
import math
import os
import secrets
import shutil
import tomllib
from pathlib import Path

import numpy as np

from .errors import ConfigError

RESULT_FILE = "results.json"
_log = logging.getLogger(__name__)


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


def to_json(obj) -> str:
    """JSON with floats at full precision (repr round-trips), NaN/inf as null."""
    return json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n"


# Temporary entries are created the way a plain open() or mkdir() creates a file or folder: the kernel takes the
# process's umask off 0o666 / 0o777, so outputs are readable by colleagues wherever the umask allows it.
# (tempfile's mkstemp / mkdtemp make private 0600 / 0700 entries; reading the umask to widen them afterwards
# means setting it, os.umask being its only getter, which races with any thread or Dask task creating files.)
_NEW_FILE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
_ATTEMPTS = 100  # names tried before giving up: with 48 random bits a name, even a second try is rare


def _unique(parent: Path, prefix: str, suffix: str, create):
    for _ in range(_ATTEMPTS):
        path = Path(parent) / f"{prefix}{secrets.token_hex(6)}{suffix}"
        try:
            return create(path), path
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name {prefix}*{suffix} in {parent}")


def new_temp_file(parent, prefix: str, suffix: str = ".tmp") -> tuple[int, str]:
    """``(fd, path)`` of a new file in ``parent`` opened for writing, with the mode open() would give it."""
    fd, path = _unique(Path(parent), prefix, suffix, lambda p: os.open(p, _NEW_FILE, 0o666))
    return fd, str(path)


def new_temp_dir(parent, prefix: str) -> Path:
    """A new folder in ``parent``, with the mode mkdir() would give it."""
    return _unique(Path(parent), prefix, "", lambda p: os.mkdir(p, 0o777))[1]


def atomic_write_text(path, text: str):
    path = Path(path)
    fd, tmp = new_temp_file(path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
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
    except RecursionError:  # tomllib recurses once per level of nested arrays or tables: a few hundred is all
        raise ConfigError(field, f"cannot read TOML file {path}: arrays or tables nested too deeply") from None


def write_json(path, obj):
    return atomic_write_text(path, to_json(obj))


def write_results(out, record: dict, name: str = RESULT_FILE):
    """A run's results file (results.json; a sweep's summary.json) with its ``provenance``: which software,
    on which machine and by which command line wrote it (ringsumo.provenance.collect)."""
    from .provenance import collect

    path = write_json(Path(out) / name, {**record, "provenance": collect()})
    _log.debug(f"wrote {path} with its provenance")
    return path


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
            self.path = new_temp_dir(parent, prefix=f".{self.final.name}.partial-")
        except OSError as e:
            raise ConfigError(field, f"cannot write in {parent}: {e.strerror}") from None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            if self.final.exists():
                self.final.rmdir()  # empty, checked above
            os.replace(self.path, self.final)
            _log.debug(f"moved the finished run from {self.path.name} into {self.final}")
        else:
            shutil.rmtree(self.path, ignore_errors=True)
            _log.debug(f"removed the staging folder {self.path} ({exc_type.__name__})")
        return False
