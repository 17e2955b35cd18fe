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
