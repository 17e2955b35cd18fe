"""Ctrl-C (SIGINT) and SIGTERM as a user sends them to the real command: exit 130 / 143, one line saying so,
no hidden partial folder, and an interrupted optimize, sweep or pipeline keeps what finished."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import start_cli

ROOT = Path(__file__).resolve().parents[1]


def _signal_when(p, marker: str, sig, timeout: float = 300.0):
    """Read stderr until a progress line contains ``marker`` (the run is under way), then send ``sig``."""
    seen = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = p.stderr.readline()
        if not line:
            break
        seen.append(line)
        if marker in line:
            p.send_signal(sig)
            out, err = p.communicate(timeout=120)
            return out, "".join(seen) + err
    p.kill()
    pytest.fail(f"the run never printed {marker!r}:\n{''.join(seen)}")


def _last_line(err: str) -> str:
    lines = [l for l in err.splitlines() if l.strip()]
    assert "Traceback" not in err, err
    return lines[-1]


def _no_partial(folder: Path):
    assert not [p.name for p in folder.iterdir() if ".partial-" in p.name or p.name.endswith(".tmp")]


@pytest.mark.slow  # a real optimisation in its own interpreter, stopped by a signal: 6-7 s
def test_sigterm_optimize_keeps_the_best_so_far(tmp_path):
    p = start_cli("optimize", "--scenario", "paper", "--controller", "fs", "--out", "o", "--no-figures", cwd=tmp_path)
    out, err = _signal_when(p, "generation   10", signal.SIGTERM)
    assert p.returncode == 143, err
    assert "interrupted by SIGTERM" in _last_line(err) and "o/results.json" in _last_line(err)
    _no_partial(tmp_path)
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["interrupted"] is True and res["interrupted_by"] == "SIGTERM"
    assert res["optimization"]["success"] is False
    assert res["n_evals"] >= 240  # ten generations of 24 were evaluated before the signal
    # the parameters kept re-run to the objective recorded (the best point evaluated, at full precision)
    q = subprocess.run(
        [sys.executable, "-m", "ringsumo", "gradient", "--scenario", "paper", "--controller", "fs"]
        + ["--params-from", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert q.returncode == 0, q.stderr
    assert json.loads(q.stdout)["loss"] == res["objective"]


@pytest.mark.slow  # as above, the local method and SIGINT: about 4 s
def test_sigint_local_optimize_keeps_the_best_so_far(tmp_path):
    p = start_cli(
        "optimize", "--scenario", "paper", "--controller", "idm", "--method", "local", "--out", "o", cwd=tmp_path
    )
    _, err = _signal_when(p, "iter   2", signal.SIGINT)
    assert p.returncode == 130, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["interrupted_by"] == "SIGINT" and res["method"] == "local"
    start = res["optimization"]["history"][0]["objective"]
    assert res["objective"] <= start  # the best evaluated point, at least as good as the first iterate
    _no_partial(tmp_path)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_validate_leaves_nothing(tmp_path, sig, code):
    p = start_cli("validate", "--scenario", "sumo-twin", "--controller", "fs", "--out", "v", cwd=tmp_path)
    _, err = _signal_when(p, "step 5000/", sig)  # SUMO is running
    assert p.returncode == code, err
    assert f"interrupted by {signal.Signals(sig).name}" in _last_line(err)
    assert not (tmp_path / "v").exists()
    assert list(tmp_path.iterdir()) == []  # no hidden staging folder either


@pytest.mark.slow
def test_sigterm_sweep_keeps_finished_points_and_resumes(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        "[sweep]\n"
        'scenario = "paper"\ncontrollers = ["idm"]\nn_av = [1, 2, 3, 4, 5, 6]\nmode = "optimize"\n'
        "starts = 1\nmaxiter = 30\nworkers = 1\n"
        "[sweep.grid]\nhorizon_steps = [2000]\n"
    )
    p = start_cli("sweep", f, "--out", "s", cwd=tmp_path)
    _, err = _signal_when(p, "[1/6]", signal.SIGTERM)
    assert p.returncode == 143, err
    assert "resume" in _last_line(err)
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["interrupted_by"] == "SIGTERM"
    assert 1 <= summary["ok"] < 6 and len(summary["missing"]) == 6 - summary["ok"]
    assert (tmp_path / "s" / "points.csv").exists()
    _no_partial(tmp_path / "s")


@pytest.mark.slow
def test_sigterm_pipeline_keeps_finished_stages(tmp_path):
    p = start_cli("pipeline", "--quick", "--out", "p", cwd=tmp_path)
    _, err = _signal_when(p, "== stage: transfer", signal.SIGTERM)  # reproduce has finished by then
    assert p.returncode == 143, err
    assert "stages that finished" in _last_line(err)
    res = json.loads((tmp_path / "p" / "results.json").read_text())
    assert res["interrupted"] is True and res["passed"] is False
    assert "reproduce" in res["stages_finished"] and "transfer" not in res["stages_finished"]
    report = (tmp_path / "p" / "report.md").read_text()
    assert "INTERRUPTED by SIGTERM" in report and "| no control |" in report
    _no_partial(tmp_path)
