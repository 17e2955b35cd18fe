"""docs/results.md against what the commands really write, the commands of the README and the site's pages
against the command line, the README's outputs against the commands' and its links against the files, the
generated references against the code, and the wall times kept in one place: so that none can rot silently
(a key or file added to a run without a line in the doc fails here)."""

import importlib.util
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
    # the file is the typed record's to_json(), and which software wrote it (ringsumo.provenance)
    assert {k: v for k, v in res.items() if k != "provenance"} == json.loads(json.dumps(rec.to_json()))
    assert _undocumented(res["provenance"], doc) == []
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


def test_optimize_in_sumo_results_are_documented(tmp_path):
    """optimize --in sumo (real SUMO, a short horizon, two generations of two candidates on two seeds)."""
    doc = _documented()
    sc = load_scenario("sumo-twin", {"horizon_steps": 100, "warmup_steps": 300, "sumo": {"speed_dev": 0.1}})
    opts = jobs.OptimizeOptions(budget=4)
    res = jobs.optimize_in_sumo_job(sc, "fs", tmp_path, opts, [0, 1], popsize=2)
    assert res["in"] == "sumo" and _undocumented(res, doc) == []
    assert _undocumented(res["optimization"], doc) == []
    _check_energy(res["energy"], doc)
    assert _undocumented(res["sumo"], doc) == [] and _undocumented(res["sumo"]["summary"], doc) == []
    assert _undocumented(res["sumo"]["per_seed"][0], doc) == [] and _undocumented(res["sumo"]["baseline"][0], doc) == []
    assert _undocumented(res["evaluations"][0], doc) == []
    seeds = {f for f in _files(tmp_path) if re.fullmatch(r"ring\.seed\d+\.sumocfg", f)}
    assert len(seeds) == 2 and "ring.seed<K>.sumocfg" in doc
    assert _undocumented(_files(tmp_path) - seeds, doc) == []
    assert _undocumented(json.loads((tmp_path / "config.json").read_text()), doc) == []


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


# the documents a user reads: the README and the site's pages (the hooks that build it are code, not pages)
DOCS = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").rglob("*.md") if "hooks" not in p.parts)]


def _commands(path: Path):
    """The `ringsumo ...` commands of a document's shell blocks, each as an argument list."""
    text = path.read_text()
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                words = shlex.split(part.split("#")[0])
                if words[:1] == ["ringsumo"]:
                    cmds.append(words[1:])
    return cmds


def test_documented_commands_parse():
    """Every command the README or a page of the site shows in a shell block is one the command line accepts as
    written (the README's set-up commands among them)."""
    from ringsumo.cli import build_parser

    assert {"simulate", "pipeline"} <= {c[0] for c in _commands(ROOT / "README.md")}
    cmds = [(path, c) for path in DOCS for c in _commands(path)]
    # the commands the README used to show before they moved into the site: still shown, and still checked
    assert {"calibrate", "sweep", "watch", "animate", "gradient", "validate", "stability"} <= {c[0] for _, c in cmds}
    parser = build_parser()
    for path, args in cmds:
        try:
            parsed = parser.parse_args(args)
        except SystemExit as e:  # argparse reports a bad option or choice by exiting
            pytest.fail(f"{path.relative_to(ROOT)}: ringsumo {' '.join(args)} does not parse ({e})")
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


# -- the README: its outputs, its numbers, its links ----------------------------------------------------------


def _outputs(path: Path = ROOT / "README.md") -> list[tuple[list[str], str]]:
    """A document's commands shown with their output: a shell block of one command, then a text block."""
    pairs = re.findall(r"```bash\n(ringsumo [^\n]*)\n```\n\n```text\n(.*?)\n```", path.read_text(), flags=re.S)
    return [(shlex.split(cmd)[1:], out) for cmd, out in pairs]


def _readme_outputs() -> list[tuple[list[str], str]]:
    return _outputs()


def _output_cases():
    """Every command shown with its output in the README or a page of the site, each distinct one once."""
    seen: dict[tuple[str, str], list[str]] = {}
    for path in DOCS:
        for args, out in _outputs(path):
            seen.setdefault((shlex.join(args), out), args)
    # validate runs SUMO over the whole warm-up and horizon: CI's slow suite; the others take a second or two
    return [
        pytest.param(args, out, id=f"{args[0]}-{k}", marks=[pytest.mark.slow] if args[0] == "validate" else [])
        for k, ((_, out), args) in enumerate(seen.items())
    ]


def test_readme_shows_three_commands_with_their_output():
    assert [args[0] for args, _ in _readme_outputs()] == ["simulate", "validate", "stability"]


@pytest.mark.parametrize(("args", "shown"), _output_cases())
def test_shown_output_is_what_the_command_prints(args, shown, tmp_path, monkeypatch, capsys):
    """Each command the README or a page shows with its output prints exactly that, every digit (run in a fresh
    folder, so that its relative --out is new)."""
    from ringsumo.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(args) == 0
    assert capsys.readouterr().out.strip() == shown.strip()


def _prose(text: str) -> str:
    """Markdown without its code blocks, code spans, link targets and comments (the site's snippet markers): the
    words a reader takes as stated."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    text = re.sub(r"`[^`]*`", "", text)  # (a span may run over a line break)
    return re.sub(r"\]\([^)]*\)", "]", text)


def test_every_number_in_the_readme_prose_is_checked():
    """The README states no figure of its own outside the blocks checked above: each number left in its prose
    is one this test derives from the code (the paper's ring, the Python the package requires) or one of the
    checked outputs."""
    import tomllib

    from ringsumo.scenario import BUILTINS

    text = (ROOT / "README.md").read_text()
    paper = BUILTINS["paper"]
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    derived = {str(paper.n_vehicles), f"{paper.v_eq:g}", requires.removeprefix(">=")}
    shown = set(re.findall(r"\d+(?:\.\d+)?", " ".join(out for _, out in _readme_outputs())))
    prose = _prose(text).replace("Table 1", "")  # the paper's table, by its name
    numbers = set(re.findall(r"(?<![\w.])\d+(?:[.,]\d+)*", prose))
    assert numbers, "the README's prose has its ring's numbers"
    assert sorted(numbers - derived - shown) == []
    assert f"{paper.n_vehicles} IDM cars" in prose and f"{paper.v_eq:g} m/s equilibrium" in prose


def _slug(heading: str) -> str:
    """The anchor MkDocs (and GitHub) give a heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_readme_links_resolve():
    """Every relative link of the README names a file of the repository, and an anchor a heading in it."""
    links = re.findall(r"\]\(([^)\s]+)\)", _prose_links((ROOT / "README.md").read_text()))
    local = [u for u in links if "://" not in u]
    assert len(local) >= 20
    for link in local:
        path, _, anchor = link.partition("#")
        target = ROOT / path
        assert target.is_file(), link
        if anchor:
            headings = re.findall(r"^#+ (.+)$", target.read_text(), flags=re.M)
            assert anchor in {_slug(h) for h in headings}, link


def _prose_links(text: str) -> str:
    return re.sub(r"```.*?```", "", text, flags=re.S)


# -- the wall times: in one place ------------------------------------------------------------------------------

# a duration of wall time or simulated time, as prose states one (15 s, 2.5 minutes)
DURATION = re.compile(r"(?<![\w.])\d+(?:[.,]\d+)?\s?(?:s|ms|min|minutes?|seconds?|hours?)\b")


def test_wall_times_live_in_the_benchmarks_page():
    """How long the commands, the suites and CI take is stated once, in docs/benchmarks.md ("What a new user
    waits for"): the documents a newcomer reads first state none (they used to disagree: the quick suite was
    "about a minute" in one, "about 5 minutes" in another), and CI's script points there too."""
    newcomer = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "docs" / "getting-started.md"]
    newcomer.append(ROOT / "docs" / "guide" / "contributing.md")
    for path in newcomer:
        assert DURATION.findall(_prose(path.read_text())) == [], path.name
    comments = "\n".join(line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith("#"))
    assert DURATION.findall(comments) == []
    table = (ROOT / "docs" / "benchmarks.md").read_text().split("## What a new user waits for", 1)[1]
    assert DURATION.findall(table.split("\n## ", 1)[0]), "the benchmarks page has the figures"


# -- the generated references ----------------------------------------------------------------------------------


def _hook(name: str):
    """One of the site's build hooks (docs/hooks/NAME.py), imported as the build imports it."""
    spec = importlib.util.spec_from_file_location(f"docs_hook_{name}", ROOT / "docs" / "hooks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _reference_hook():
    return _hook("reference")


def test_executed_pages_show_what_each_block_printed_and_stop_the_build_on_an_error():
    execute = _hook("execute")
    page = "Text.\n\n```python\nx = 6 * 7\nprint(x)\n```\n\nMore.\n\n```python\nprint(x + 1)\n```\n"
    out = execute.execute(page, "t.md")
    assert out == page.replace("print(x)\n```\n", "print(x)\n```\n\n```text\n42\n```\n").replace(
        "print(x + 1)\n```\n", "print(x + 1)\n```\n\n```text\n43\n```\n"
    )  # one namespace for the page, each output under its block
    with pytest.raises(execute.TutorialError, match="t.md: block 2 failed: NameError"):
        execute.execute("```python\nx = 1\n```\n\n```python\nprint(y)\n```\n", "t.md")


def test_cli_reference_has_every_command_and_option():
    """The generated CLI page holds every command of the parser and every option of each."""
    import argparse

    from ringsumo.cli import COMMANDS, build_parser

    md = _reference_hook().cli_markdown()
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert len(sub.choices) == len(COMMANDS)
    for name, parser in sub.choices.items():
        section = md.split(f"\n## {name}\n", 1)[1].split("\n## ", 1)[0]
        for action in parser._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"`{option}`" in section, (name, option)
    assert "`multistart`" in md.split("\n## optimize\n", 1)[1].split("\n## ", 1)[0]  # --method's choices


def _rows(md: str, prefix: str) -> dict[str, list[str]]:
    rows = {}
    for line in md.splitlines():
        m = re.match(rf"\| `{re.escape(prefix)}(\w+)` \|(.*)\|$", line)
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", m.group(2))] if m else []
        if len(cells) == 5:  # a field's row (type, default, unit, allowed, what it is), not a built-in's
            rows[m.group(1)] = cells
    return rows


def test_scenario_reference_has_every_field_with_its_default_unit_and_check():
    """The generated scenario page lists every field of Scenario, its human table and its [sumo] table, with
    the default the dataclass has and the unit, range and meaning its row in the field table gives (the table the
    validator walks), and under each field the rules that check it against others."""
    import dataclasses

    from ringsumo.scenario import IDMParams, Scenario
    from ringsumo.sumo_settings import SumoSettings

    md = _reference_hook().scenario_markdown()
    tables = {"": Scenario, "human.": IDMParams, "sumo.": SumoSettings}
    for prefix, cls in tables.items():
        rows = _rows(md, prefix)
        for f in dataclasses.fields(cls):
            assert f.name in rows, f"{prefix}{f.name}"
            assert rows[f.name][4], f"{prefix}{f.name}: says what it is"
            if isinstance(f.default, float | int) and not isinstance(f.default, bool):
                assert rows[f.name][1] == f"`{f.default}`", f"{prefix}{f.name}"
    scenario_rows = _rows(md, "")
    assert scenario_rows["dt"][2] == "s" and scenario_rows["dt"][3] == "(0, 2]"  # unit, and the table's range
    assert scenario_rows["v_eq"][2] == "m/s" and scenario_rows["energy_weight"][2] == "1/g"
    assert scenario_rows["warmup_steps"][3] == "[0, 10000000]"  # MAX_STEPS
    assert scenario_rows["leader_brake"][3] == "road, stop-and-go profile only: > 0"  # read there only
    assert "road: " in scenario_rows["av_indices"][3]  # the road's own rule (RoadGeometry.rules)
    assert "[1, n_vehicles - 1]" in scenario_rows["n_av"][3]  # a rule (SCENARIO_RULES)
    assert _rows(md, "human.")["a"][2] == "m/s^2"
    assert _rows(md, "sumo.")["speed_dev"][3] == "[0, 0.5]"
    assert "multiple of dt" in _rows(md, "sumo.")["action_step_length"][3]  # the scenario's rule of sumo.*
    unchecked = sorted(k for k, v in scenario_rows.items() if not v[3] and k not in ("human", "sumo"))
    assert unchecked == []


def test_sweep_reference_has_every_key():
    """The generated sweep page lists every key a [sweep] table may hold, with its default and range."""
    from ringsumo.sweep.spec import SWEEP_KEYS

    rows = _rows(_reference_hook().sweep_markdown(), "sweep.")
    assert set(rows) == SWEEP_KEYS
    assert rows["budget"][1] == "`2000`" and rows["budget"][3] == ">= 24"
    assert rows["n_av"][3] == "non-empty; each >= 1"


def test_results_doc_names_every_builtin_controller():
    """docs/results.md's `controller` line lists every built-in (it once left out pi and mlp)."""
    line = next(x for x in RESULTS_DOC.read_text().splitlines() if x.startswith("| `controller` |"))
    assert [c for c in CONTROLLERS if f"`{c}`" not in line] == []
