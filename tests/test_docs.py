"""docs/results.md against what the commands really write, and the README's commands against the command line,
so that neither can rot silently: a key or file added to a run without a line in the doc fails here."""

import inspect
import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from ringsumo import jobs
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
RESULTS_DOC = ROOT / "docs" / "results.md"


def _documented() -> set[str]:
    """Every `code` span of docs/results.md (keys, file names and array names are written that way), and the
    "quoted" names inside one (the keys of a small object: `{"step", "vehicle"}`)."""
    spans = re.findall(r"`([^`\n]+)`", RESULTS_DOC.read_text())
    return set(spans) | {q for s in spans for q in re.findall(r'"([^"]+)"', s)}


def _short(name):
    return load_scenario(name, {"horizon_steps": 200, "warmup_steps": 200})


def _undocumented(keys, doc):
    return sorted(k for k in keys if k not in doc)


def _files(out: Path) -> set[str]:
    """Names of the files a run wrote (folders by their files)."""
    return {p.name for p in out.rglob("*") if p.is_file()}


def _with_trajectories(job) -> dict:
    """Ask for trajectories.npz where the job offers it (a flag being added): then its arrays are checked too."""
    return {"trajectories": True} if "trajectories" in inspect.signature(job).parameters else {}


def _check_energy(e: dict, doc: set[str]):
    """The energy block and the small objects inside it."""
    assert _undocumented(e, doc) == []
    assert _undocumented(e["fuel_l_per_100km"], doc) == [] and _undocumented(e["co2_g_per_km"], doc) == []
    if e["saving_vs_no_control"] is not None:
        assert _undocumented(e["saving_vs_no_control"], doc) == []


def _check_npz(path: Path, doc: set[str]):
    with np.load(path) as z:
        assert _undocumented(z.files, doc) == []
        assert z["speed_mps"].shape == z["position_m"].shape == z["gap_m"].shape


def test_simulate_results_are_documented(tmp_path):
    doc = _documented()
    sc = _short("paper")
    rec = jobs.simulate_job(
        sc, "fs", np.array(CONTROLLERS["fs"].default_params), tmp_path, **_with_trajectories(jobs.simulate_job)
    )
    res = json.loads((tmp_path / "results.json").read_text())
    assert res == json.loads(json.dumps(rec.to_json()))  # the file is the typed record's to_json()
    assert {"scenario", "metrics", "objective", "warmup"} <= set(res)
    assert _undocumented(res, doc) == []
    assert _undocumented(res["metrics"], doc) == []
    assert _undocumented(res["warmup"], doc) == []
    _check_energy(res["energy"], doc)
    assert res["energy"]["saving_vs_no_control"] is not None
    assert _undocumented(_files(tmp_path), doc) == []
    config = json.loads((tmp_path / "config.json").read_text())
    assert _undocumented(config, doc) == [] and _undocumented(config["scenario"], doc) == []
    if (tmp_path / "trajectories.npz").exists():
        _check_npz(tmp_path / "trajectories.npz", doc)


def test_validate_results_are_documented(tmp_path):
    doc = _documented()
    sc = _short("sumo-twin")
    v = jobs.validate_job(
        sc, "fs", np.array(CONTROLLERS["fs"].default_params), tmp_path, **_with_trajectories(jobs.validate_job)
    )
    res = json.loads((tmp_path / "results.json").read_text())
    assert v.safe and res["safe"] and "max_position_diff_m" in res and "passed" not in res  # one verdict
    assert _undocumented(res, doc) == []
    assert _undocumented(res["internal"], doc) == [] and _undocumented(res["sumo"], doc) == []
    assert _undocumented(res["sumo_warmup"], doc) == []
    assert _undocumented(res["energy"], doc) == []
    _check_energy(res["energy"]["internal"], doc)
    _check_energy(res["energy"]["sumo"], doc)
    assert "spacetime_internal_vs_sumo.png" in _files(tmp_path)
    assert _undocumented(_files(tmp_path), doc) == []
    for name in ("trajectories.npz", "trajectories_sumo.npz"):
        if (tmp_path / name).exists():
            _check_npz(tmp_path / name, doc)


def test_optimize_and_gradient_results_are_documented(tmp_path):
    doc = _documented()
    sc = _short("paper")
    opts = jobs.OptimizeOptions(method="local", maxiter=2)
    res = jobs.optimize_job(sc, "idm", tmp_path, opts, figures=False)
    assert _undocumented(res, doc) == []
    assert _undocumented(res["optimization"], doc) == []
    _check_energy(res["energy"], doc)
    assert _undocumented(res["optimization"]["history"][0], doc) == []
    assert _undocumented(_files(tmp_path), doc) == []
    assert _undocumented(json.loads((tmp_path / "config.json").read_text()), doc) == []
    g = jobs.gradient_job(sc, "idm", np.array(CONTROLLERS["idm"].x0), check="cs").to_json()
    assert g["check"] == "complex_step" and _undocumented(g, doc) == []


def test_typed_results_are_documented_field_by_field():
    """Every field of the typed results that reaches results.json has its line in docs/results.md, whether or
    not a short run above happened to fill it."""
    import dataclasses

    from ringsumo.optimizer.optimize import OptimizeResult
    from ringsumo.sumo.validate import ValidationResult

    doc = _documented()
    not_written = {"trajectories", "replication", "history", "x0", "params"}
    for cls in (ValidationResult, OptimizeResult):
        names = [f.name for f in dataclasses.fields(cls) if f.name not in not_written]
        assert _undocumented(names, doc) == [], cls.__name__


def test_old_validation_results_still_read(tmp_path):
    """results.json files written before the one verdict say `passed`: they read back as `safe`."""
    from ringsumo.sumo.validate import ValidationResult

    old = {"scenario": "sumo-twin", "controller": "fs", "passed": True, "failures": [], "agree": True, "steps": 9}
    v = ValidationResult.from_json(old)
    assert v.safe and v.agree is True and v.steps == 9
    bad = ValidationResult.from_json({"scenario": "s", "controller": "fs", "passed": False})
    assert not bad.safe and bad.failures


def _readme_commands():
    """The `ringsumo ...` commands of the README's shell blocks, each as an argument list."""
    text = (ROOT / "README.md").read_text()
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                words = shlex.split(part.split("#")[0])
                if words[:1] == ["ringsumo"]:
                    cmds.append(words[1:])
    return cmds


def test_readme_commands_parse():
    """Every command the README shows in a shell block is one the command line accepts as written."""
    from ringsumo.cli import build_parser

    cmds = _readme_commands()
    assert {"simulate", "pipeline"} <= {c[0] for c in cmds}
    parser = build_parser()
    for args in cmds:
        try:
            parsed = parser.parse_args(args)
        except SystemExit as e:  # argparse reports a bad option or choice by exiting
            pytest.fail(f"README: ringsumo {' '.join(args)} does not parse ({e})")
        for value in vars(parsed).values():  # a file named in a command exists in the repository
            if isinstance(value, str) and value.endswith(".toml") and "/" in value:
                assert (ROOT / value).exists(), value


@pytest.mark.slow  # optimises and runs SUMO through a whole warm-up: CI's slow suite
def test_readme_python_block_runs(capsys):
    """The README's "From Python" example runs as printed, and its verdicts hold."""
    text = (ROOT / "README.md").read_text().split("## From Python", 1)[1]
    block = re.search(r"```python\n(.*?)```", text, flags=re.S)
    assert block is not None
    exec(compile(block.group(1), "README.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert "True True 0.0" in lines  # validate: safe, agree, max position difference


def test_stability_results_are_documented(tmp_path):
    from ringsumo.cli.stability import stability_job

    doc = _documented()
    for name in ("paper", "road"):
        out = tmp_path / name
        out.mkdir()
        res = stability_job(load_scenario(name), "fs", np.array(CONTROLLERS["fs"].default_params), out)
        assert {"stable", "growth_rate_per_s", "wave_number", "eigenvalues"} <= set(res)
        assert _undocumented(res, doc) == [] and _undocumented(res["equilibrium"], doc) == []
        if name == "road":
            assert _undocumented(res["transfer"], doc) == [] and "transfer.png" in _files(out)
        assert _undocumented(_files(out), doc) == []


def test_config_json_is_documented_without_a_run(tmp_path):
    """config.json's keys (the version and the commit among them) have their lines, checked with no simulation."""
    doc = _documented()
    jobs.write_config(tmp_path, _short("paper"), "fs", np.array(CONTROLLERS["fs"].default_params))
    config = json.loads((tmp_path / "config.json").read_text())
    assert {"ringsumo_version", "ringsumo_commit"} <= set(config)
    assert _undocumented(config, doc) == [] and _undocumented(config["scenario"], doc) == []
