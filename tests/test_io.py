"""Output files and folders: written atomically, with the modes a plain open() / mkdir() would give them under the
umask in force when they are written, and without touching the process's umask."""

import os
import stat
import subprocess
import sys

import numpy as np
import pytest
from conftest import cli_env

from ringsumo.io import OutputDir, atomic_write_text
from ringsumo.trajectories import write_npz


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("umask", [0o027, 0o002])
def test_outputs_take_the_umask_in_force(tmp_path, umask):
    """Two umasks in one process: a mode worked out once (at import) would be right for at most one of them."""
    previous = os.umask(umask)
    try:
        with OutputDir(tmp_path / "run") as out:
            atomic_write_text(out.path / "results.json", "{}\n")
            v = np.ones((3, 2))
            write_npz(out.path / "trajectories.npz", v, v, v, [0], 0.25, 10.0, 0, 0)
    finally:
        os.umask(previous)
    run = tmp_path / "run"
    assert _mode(run) == 0o777 & ~umask
    assert sorted(p.name for p in run.iterdir()) == ["results.json", "trajectories.npz"]  # no temporary left
    for f in run.iterdir():
        assert _mode(f) == 0o666 & ~umask, f


def test_importing_the_writers_leaves_the_umask_alone():
    """os.umask is the umask's only getter, and it sets it: called at import, it raced with threads (a Dask
    worker's tasks) creating files meanwhile, which got mode 0666 / 0777."""
    code = (
        "import os\n"
        "calls = []\n"
        "real = os.umask\n"
        "os.umask = lambda m: (calls.append(m), real(m))[1]\n"
        "import ringsumo.io, ringsumo.trajectories, ringsumo.animate, ringsumo.sumo.watch, ringsumo.jobs\n"
        "print(calls)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=cli_env())
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stdout + p.stderr
