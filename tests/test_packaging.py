"""What the install puts into site-packages: ringsumo and its subpackages, with the optimiser inside it."""

import sysconfig
import tomllib
from importlib import metadata
from pathlib import Path

import ringsumo.optimizer

ROOT = Path(__file__).resolve().parents[1]


def test_every_source_package_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "ringsumo").rglob("__init__.py")}
    assert found | {"ringsumo.optimizer"} == listed
    assert cfg["package-dir"] == {"ringsumo.optimizer": "optimizer"}


def test_the_optimizer_is_ringsumo_optimizer():
    assert Path(ringsumo.optimizer.__path__[0]).name == "optimizer"
    import sys

    from ringsumo.optimizer import loss  # noqa: F401

    assert "optimizer" not in sys.modules  # never also loaded under a generic top-level name


def test_an_installed_wheel_holds_no_top_level_optimizer():
    # the installed distribution itself (a build leaves a ringsumo.egg-info in the checkout, which lists sources)
    dists = list(metadata.Distribution.discover(name="ringsumo", path=[sysconfig.get_paths()["purelib"]]))
    assert dists, "ringsumo is not installed in this environment"
    files = [str(f) for f in dists[0].files or ()]
    if "ringsumo/kernels.py" not in files:  # an editable install lists no sources
        import pytest

        pytest.skip("editable install: the wheel's contents are checked by a regular install (CI)")
    assert "ringsumo/optimizer/adjoint.py" in files
    assert not [f for f in files if f.startswith("optimizer/")]


SUMO_PACKAGES = ("eclipse-sumo", "libsumo", "sumolib", "traci")


def test_the_sumo_pin_and_the_run_time_check_agree():
    """pyproject.toml pins every SUMO package to the release line check_version accepts (runner.SUMO_PIN)."""
    import re

    from ringsumo.sumo.runner import SUMO_PIN, SUPPORTED_SUMO

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = {}
    for d in deps:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)\s*(.*)", d)
        assert m is not None, d
        pins[m.group(1).lower()] = m.group(2).replace(" ", "")
    assert {p: pins.get(p) for p in SUMO_PACKAGES} == dict.fromkeys(SUMO_PACKAGES, SUMO_PIN)
    assert SUMO_PIN == "~={}.{}.0".format(*SUPPORTED_SUMO)


def test_check_version_accepts_exactly_the_pinned_release_line(monkeypatch):
    import pytest

    from ringsumo.errors import SimulationError
    from ringsumo.sumo import runner

    for ok in ((1, 28, 0), (1, 28, 5)):
        monkeypatch.setattr(runner, "sumo_version", lambda ok=ok: ok)
        assert runner.check_version() == ok
    for bad in ((1, 27, 9), (1, 29, 0), (1, 20, 0), (2, 0, 0)):
        monkeypatch.setattr(runner, "sumo_version", lambda bad=bad: bad)
        with pytest.raises(SimulationError) as e:
            runner.check_version()
        message = str(e.value)
        assert "\n" not in message
        assert f"SUMO {'.'.join(map(str, bad))} is installed" in message
        assert "supports SUMO 1.28.x only (>= 1.28.0, < 1.29)" in message


def test_the_image_holds_the_examples_and_installs_the_rl_extra_on_a_cpu_torch():
    """docker/Dockerfile (no Docker engine in CI, so read, not built): examples/ copied in; the rl extra behind
    a build argument that is off by default; install.sh puts a CPU torch in before the project, so the extra's
    torch requirement is met before pip could reach for a CUDA build, and refuses a CUDA torch afterwards."""
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    assert "COPY examples ./examples" in dockerfile
    assert "ARG RL=0" in dockerfile and "--build-arg RL=1" in dockerfile
    assert "ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu" in dockerfile
    install = (ROOT / "docker" / "install.sh").read_text()
    torch_first = install.index("pip install --no-cache-dir torch --index-url")
    assert torch_first < install.index('pip install --no-cache-dir "$spec"') < install.index("torch.version.cuda")


def test_the_version_is_written_once_and_said_alike():
    """pyproject.toml's version is the one definition: the installed package reports it (ringsumo.__version__
    reads the package metadata), and the files that cannot read pyproject, CITATION.cff and the changelog's
    latest release, say the same. A stale editable install fails here: reinstall it."""
    import re

    import ringsumo

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert ringsumo.__version__ == metadata.version("ringsumo") == version
    assert re.search(r"^version: (\S+)$", (ROOT / "CITATION.cff").read_text(), re.M).group(1) == version
    releases = re.findall(r"^## \[(\d[^\]]*)\]", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert releases[0] == version  # the latest release heading, above the older ones
    assert "Unreleased" not in (ROOT / "CHANGELOG.md").read_text().split(f"## [{version}]", 1)[0]
