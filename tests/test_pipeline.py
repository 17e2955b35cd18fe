"""The pipeline as a package: its registry of stages, and a quick run's results.json and report.md as the
stage results' own to_json() and sections."""

from __future__ import annotations

import json

import pytest

from ringsumo import pipeline
from ringsumo.io import to_json

# results.json's sections, key for key: what the docs, the notebooks and the tests read (issue 32: equal before
# and after the split into a package)
SECTION_KEYS = {
    "reproduce": {"passed", "failures", "wall_s", "table", "table_md", "optimisations", "params"},
    "validate": {"passed", "failures", "wall_s", "table_md", "results"},
    "transfer": {"passed", "failures", "wall_s", "transfer_md", "transfer"},
    "sensitivity": {"passed", "failures", "wall_s", "sensitivity_md", "sensitivity"},
    "stability": {
        "passed",
        "failures",
        "wall_s",
        "controllers",
        "integrator",
        "stability_md",
        "integrator_md",
        "report_md",
    },
    "road": {"passed", "failures", "wall_s", "road_md", "road_params", "runs"},
    "stress": {"passed", "failures", "errors", "stress_md", "settings", "params", "wall_s"},
}
TOP_KEYS = {"quick", "wall_s", "interrupted", "interrupted_by", "stages_finished", "passed", "provenance"}
HEADERS = [f"## {i}. " for i in range(1, 7)]


def test_the_registry_runs_in_its_order():
    """Every task a stage needs is a task; listed in turn they run (what --workers 1 does); every stage's
    name once; the judged stages are today's six."""
    seen: set[str] = set()
    for name, (_, needs) in pipeline.TASKS.items():
        assert set(needs) <= seen, f"{name} needs {set(needs) - seen} before it"
        seen.add(name)
    for s in pipeline.REGISTRY:
        assert set(s.after) <= seen, s.name
    names = [s.name for s in pipeline.REGISTRY]
    assert len(names) == len(set(names))
    assert pipeline.STAGES == ("reproduce", "validate", "transfer", "sensitivity", "road", "stress")
    assert {s.name for s in pipeline.REGISTRY if s.recorded} == set(SECTION_KEYS) | {"animation"}


def test_the_pool_takes_the_ready_tasks_by_its_order():
    """ORDER names every task once; taken by it (what a free worker does) every task runs once, after what it
    needs; the two workers' first tasks are different kernel choices (sumo-twin's, the paper's), and the two
    longest stress settings go before the other four."""
    from ringsumo.pipeline import run as pipeline_run

    order = pipeline_run.ORDER
    assert len(order) == len(set(order)) and set(order) == set(pipeline.TASKS)
    done: dict = {}
    taken = []
    while (name := pipeline_run._next(done, ())) is not None:
        assert set(pipeline.TASKS[name][1]) <= done.keys(), name
        done[name] = None
        taken.append(name)
    assert sorted(taken) == sorted(pipeline.TASKS)
    assert taken[:2] == ["twin_fs", "reproduce"]
    stress = [t for t in taken if t.startswith("stress_")]
    assert stress[:2] == ["stress_5", "stress_3"] and len(stress) == 6
    # a task already started is not taken again, and nothing is ready while its needs run
    assert pipeline_run._next({}, {"twin_fs": None}) == "reproduce"
    assert pipeline_run._next(dict.fromkeys(pipeline.TASKS), ()) is None


@pytest.mark.slow  # a quick pipeline run: CI's slow suite (its longest test, so the only full pipeline run there)
def test_quick_run_writes_its_stage_results(cli, tmp_path, monkeypatch):
    """``ringsumo pipeline --quick`` as a user runs it, with the stage results it wrote kept (the real
    run_stages, its return value recorded): results.json and report.md are the stage results' own to_json() and
    sections, and the run's files, figures and verdicts are there."""
    from ringsumo.pipeline import run as pipeline_run

    kept: list = []
    real = pipeline_run.run_stages
    monkeypatch.setattr(pipeline_run, "run_stages", lambda *a, **k: kept.append(real(*a, **k)) or kept[-1])
    out = tmp_path / "p"
    p = cli("pipeline", "--quick", "--out", out)
    assert p.returncode == 0, p.stderr[-2000:]
    (run,) = kept
    res = json.loads((out / "results.json").read_text())
    assert res["passed"] and res["quick"] and res["stages_finished"] == list(pipeline.STAGES)
    assert set(res) == TOP_KEYS | set(run.stages)
    assert set(run.stages) == set(SECTION_KEYS) | {"animation"}
    for name, stage in run.stages.items():
        record = json.loads(to_json(stage.to_json()))  # through the file's JSON: NaN as null
        assert res[name] == record, name
        if name in SECTION_KEYS:
            assert set(record) == SECTION_KEYS[name], name
    assert res["animation"] == "twin_fs.gif" and (out / "twin_fs.gif").exists()
    report = (out / "report.md").read_text()
    assert report == pipeline.report_md(run)
    assert [h for h in HEADERS if h in report] == HEADERS
    assert report.index("## 1. ") < report.index("## 3. ") < report.index("## 6. ")
    for name in pipeline.STAGES:  # every stage's table, as its own file too
        assert run.stages[name].table_md in report, name
    assert run.stages["stability"].to_json()["report_md"] in report
    assert (out / "table1.md").read_text() == run.stages["reproduce"].table_md + "\n"
    assert "| no control |" in p.stdout  # the command prints Table 1
    assert "Table 1" in report and "fig3_fs_optimised.png" in report
    for f in (
        "fig1_no_control.png",
        "fig2_fs_default.png",
        "fig3_fs_optimised.png",
        "table1.json",
        "sumo/sumo-twin/ring.net.xml",
        "road_transfer.md",
        "road_fs_spacetime_internal_vs_sumo.png",
        "scenario_road.toml",
    ):
        assert (out / f).exists(), f
    # ring to road and back, in both simulators: every run agrees to the bit, and the table says where it went
    runs = res["road"]["runs"]
    assert {r["scenario"] for r in runs.values()} == {"road", "sumo-twin"}
    assert all(r["agree"] and r["max_position_diff_m"] == 0.0 for r in runs.values())
    assert {"fs, trained on sumo-twin, on road", "fs, trained on road, on sumo-twin"} <= set(runs)
    on_road = [r for r in runs.values() if r["scenario"] == "road"]
    assert all(r["sumo"]["platoon"]["amplification"] > 0 for r in on_road)
    assert "amplification" in report and "Beyond the ring" in report
    assert "Linear stability" in report and (out / "stability_eigenvalues.png").exists()
    assert set(res["stability"]["controllers"]) == {"none", "fs", "linear", "idm"}
