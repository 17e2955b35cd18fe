"""Which code wrote a run: config.json's ringsumo_version from the package metadata and ringsumo_commit from
git where the package runs from a checkout (ringsumo.provenance). No simulation runs here."""

import json
import shutil
import subprocess
from importlib import metadata

import numpy as np
import pytest

import ringsumo
from ringsumo import jobs, provenance
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.scenario import load_scenario

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(root, *args):
    subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t.invalid", "-C", str(root), *args],
        check=True,
        capture_output=True,
    )


@pytest.fixture
def checkout(tmp_path):
    root = tmp_path / "repo"
    (root / "pkg").mkdir(parents=True)
    (root / "pkg" / "a.py").write_text("x = 1\n")
    _git(root, "init", "-q")
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "first")
    return root


def _head(root):
    return subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()


def test_commit_of_a_clean_and_a_dirty_checkout(checkout):
    head = _head(checkout)
    assert provenance.commit_of(checkout) == head
    (checkout / "run-output.json").write_text("{}")  # untracked files (a run folder) leave it clean
    assert provenance.commit_of(checkout) == head
    (checkout / "pkg" / "a.py").write_text("x = 2\n")  # a tracked file changed
    assert provenance.commit_of(checkout) == head + "+dirty"


def test_no_commit_off_a_checkout(checkout, tmp_path, monkeypatch):
    plain = tmp_path / "site-packages"
    plain.mkdir()
    assert provenance.commit_of(plain) is None  # not in any repository
    assert provenance.commit_of(checkout / "pkg") is None  # inside another repository, not its top level
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))  # git not found
    assert provenance.commit_of(checkout) is None


def test_config_json_records_the_version_and_the_commit(tmp_path):
    sc = load_scenario("paper")
    jobs.write_config(tmp_path, sc, "fs", np.array(CONTROLLERS["fs"].default_params))
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["ringsumo_version"] == ringsumo.__version__ == metadata.version("ringsumo")
    assert config["ringsumo_commit"] == provenance.git_commit() == provenance.commit_of(provenance.SOURCE_ROOT)
    if (provenance.SOURCE_ROOT / ".git").exists():  # the tests run from a checkout (a clone or a worktree)
        assert config["ringsumo_commit"] is not None
        assert config["ringsumo_commit"].removesuffix("+dirty") == _head(provenance.SOURCE_ROOT)


SHORT = ["--set", "warmup_steps=200", "--set", "horizon_steps=200", "--no-figures"]


def _full_head(root):
    return subprocess.run(
        ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()


def test_checkout_of_a_clean_and_a_dirty_checkout_and_off_one(checkout, tmp_path):
    assert provenance.checkout_of(checkout) == (_full_head(checkout), False)
    (checkout / "pkg" / "a.py").write_text("x = 3\n")
    assert provenance.checkout_of(checkout) == (_full_head(checkout), True)
    (tmp_path / "plain").mkdir()
    assert provenance.checkout_of(tmp_path / "plain") is None


def test_results_json_of_a_real_run_names_the_commit_the_versions_and_the_command(cli, tmp_path):
    import os
    import platform

    import numba
    import scipy

    out = tmp_path / "run"
    args = ["simulate", "--controller", "fs", *SHORT, "--out", str(out)]
    p = cli(*args)
    assert p.returncode == 0, p.stderr
    rec = json.loads((out / "results.json").read_text())["provenance"]
    assert rec["ringsumo_version"] == ringsumo.__version__
    if (provenance.SOURCE_ROOT / ".git").exists():  # the tests run from a checkout (a clone or a worktree)
        assert rec["git_commit"] == _full_head(provenance.SOURCE_ROOT)
        assert isinstance(rec["git_dirty"], bool)
    assert rec["numba_version"] == numba.__version__ and rec["numpy_version"] == np.__version__
    assert rec["scipy_version"] == scipy.__version__
    assert rec["sumo_version"] == metadata.version("libsumo") and rec["sumo_version"].startswith("1.28")
    assert rec["python_version"] == platform.python_version()
    assert rec["cpu_count"] == os.cpu_count() and 1 <= rec["cpus_usable"] <= rec["cpu_count"]
    assert rec["cpu_model"]  # /proc/cpuinfo or platform named it
    assert rec["argv"] == ["ringsumo", *args]


def test_version_prints_the_provenance_a_line_an_item(cli):
    import numba

    p = cli("--version")
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0] == f"ringsumo {ringsumo.__version__}"
    items = dict(line.split(": ", 1) for line in lines[1:])
    assert items["numba_version"] == numba.__version__ and items["numpy_version"] == np.__version__
    assert items["sumo_version"] == metadata.version("libsumo")
    if (provenance.SOURCE_ROOT / ".git").exists():
        assert items["git_commit"] == _full_head(provenance.SOURCE_ROOT)
        assert items["git_dirty"] in ("True", "False")
    assert "argv" not in items
