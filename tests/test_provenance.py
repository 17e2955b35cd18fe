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
