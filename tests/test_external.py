"""Controllers from outside the package: examples/my_controller installed (pip, into a folder of its own) and
run through the commands, found by its entry point; a module path; wrong partials caught by gradient --check."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "warmup_steps=6000", "--set", "horizon_steps=300"]


@pytest.fixture(scope="session")
def site(tmp_path_factory):
    """examples/my_controller installed by pip into a folder the commands below get on their PYTHONPATH."""
    target = tmp_path_factory.mktemp("site")
    p = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target)]
        + [str(ROOT / "examples" / "my_controller")],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return target


def test_installed_controller_is_listed_with_its_parameters(site):
    p = run_cli("scenarios", path=[site])
    assert p.returncode == 0, p.stderr
    assert "controller ctg" in p.stdout and "k_gap" in p.stdout and "[1/s^2]" in p.stdout


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_installed_controller_through_simulate_gradient_optimize_validate(site, tmp_path):
    p = run_cli("simulate", "--controller", "ctg", *SHORT, "--no-figures", "--out", tmp_path / "s", path=[site])
    assert p.returncode == 0, p.stderr
    sim = json.loads((tmp_path / "s" / "results.json").read_text())
    assert sim["controller"] == "ctg" and sim["collisions"]["count"] == 0

    p = run_cli("gradient", "--controller", "ctg", *SHORT, "--check", path=[site])
    assert p.returncode == 0, p.stderr
    g = json.loads(p.stdout)
    assert g["check"] == "complex_step" and g["relative_error_norm"] < 1e-8
    assert g["loss"] == sim["objective"]  # the same run, the same controller code

    p = run_cli(
        "optimize", "--controller", "ctg", "--method", "local", "--maxiter", "5", *SHORT, "--no-figures",
        "--out", tmp_path / "o", path=[site],
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    opt = json.loads((tmp_path / "o" / "results.json").read_text())
    assert opt["objective"] <= sim["objective"]
    assert opt["optimization"]["param_names"] == ["s0", "h", "k_gap", "k_speed"]

    p = run_cli(
        "validate", "--scenario", "sumo-twin", "--controller", "ctg", "--params-from", tmp_path / "o", *SHORT,
        "--no-figures", "--out", tmp_path / "v", path=[site],
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    v = json.loads((tmp_path / "v" / "results.json").read_text())
    assert v["safe"] and v["agree"] and v["max_position_diff_m"] == 0.0


def test_module_path_without_installing(tmp_path):
    src = ROOT / "examples" / "my_controller" / "src"
    p = run_cli("gradient", "--controller", "my_controller:CONTROLLER", *SHORT, "--check", path=[src])
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["param_names"] == ["s0", "h", "k_gap", "k_speed"]


WRONG = """
from ringsumo.models.external import ExternalController, re

def accel(gap, v, vl, p):
    return p[0] * (gap - 2.0 - 1.2 * v) + p[1] * (vl - v)

def partials(gap, v, vl, p, dp):
    dp[0] = gap - 2.0 - 1.2 * v
    dp[1] = 2.0 * (vl - v)  # wrong: the factor 2
    a = p[0] * (gap - 2.0 - 1.2 * v) + p[1] * (vl - v)
    return a, p[0], -1.2 * p[0] - p[1], p[1]

CONTROLLER = ExternalController("wrong", accel, partials, ("k1", "k2"), ("1/s^2", "1/s"), (0.1, 0.5),
                                ((0.01, 1.0), (0.1, 2.0)))
"""


def test_gradient_check_names_the_parameter_whose_partial_is_wrong(tmp_path):
    (tmp_path / "wrong_ctrl.py").write_text(WRONG)
    p = run_cli("gradient", "--controller", "wrong_ctrl:CONTROLLER", *SHORT, "--check", path=[tmp_path])
    assert p.returncode == 1, p.stderr
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert "disagrees with complex step" in lines[0] and "parameter k2" in lines[0], lines[0]


def test_an_object_that_is_not_a_controller_is_one_line(tmp_path):
    (tmp_path / "notctrl.py").write_text("CONTROLLER = 42\n")
    p = run_cli("simulate", "--controller", "notctrl:CONTROLLER", "--out", tmp_path / "o", path=[tmp_path])
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert p.returncode == 2 and len(lines) == 1 and "not a ringsumo ExternalController" in lines[0], p.stderr
