"""The command line as a user meets it: one-line errors with exit 2, atomic outputs, the subcommands."""

import json
import re
from pathlib import Path

import pytest
from conftest import run_cli, run_doc_example

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "warmup_steps=6000", "--set", "horizon_steps=300"]


def _one_line_error(p, field):
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    assert field in lines[0], lines[0]


@pytest.mark.parametrize(
    "args, field",
    [
        (["simulate", "--scenario", "nosuch"], "scenario"),
        (["simulate", "--controller", "mpc"], "controller"),
        (["simulate", "--controller", "nosuchmodule:THING"], "controller"),
        (["simulate", "--controller", "fs", "--params", "1,2,3"], "params"),
        (["simulate", "--controller", "fs", "--params", "1,a,3"], "params"),
        (["simulate", "--set", "dt=0"], "scenario.dt"),
        (["simulate", "--set", "n_vehicles=1"], "scenario.n_vehicles"),
        (["simulate", "--set", "v_eq=40"], "scenario.v_eq"),
        (["simulate", "--set", "flavour=rk4"], "scenario.flavour"),
        (["simulate", "--set", "nonsense"], "set"),
        (["optimize", "--controller", "fs", "--x0", "1.5,1,0.5,4.5,5.25,6,30,1"], "x0.U"),
        (["optimize", "--controller", "fs", "--bounds", "0:1"], "bounds"),
        (["optimize", "--controller", "none"], "controller"),
        (["gradient", "--controller", "none"], "controller"),
        (["gradient", "--controller", "fs", "--fd-step", "0"], "fd-step"),
        (["optimize", "--controller", "fs", "--maxiter", "0"], "maxiter"),
        (["optimize", "--controller", "fs", "--budget", "5"], "budget"),
        (["optimize", "--controller", "fs", "--method", "annealing"], "--method"),
        (["optimize", "--controller", "fs", "--restarts", "2"], "restarts"),
        (["pipeline", "--budget", "0"], "budget"),
        (["simulate", "--set", "human=5", "--set", "human.a=0.8"], "set.human.a"),
        (["simulate", "--set", "av_indices=5"], "scenario.av_indices"),
        (["simulate", "--controller", "fs", "--params", "0,1,0.5,4.5,5.25,6,16.4,1"], "params.d1"),
        (["simulate", "--set", "av_policy=each"], "scenario.av_policy"),
        (
            [
                "simulate",
                "--controller",
                "fs",
                "--set",
                "n_av=2",
                "--set",
                "av_placement=even",
                "--set",
                "av_policy=per-av",
                "--params",
                "1.5,1,0.5,4.5,5.25,6,16.4,1",
            ],
            "params",
        ),
    ],
)
def test_bad_input_one_line_exit_2(cli, tmp_path, args, field):
    out = tmp_path / "run"
    extra = [] if args[0] == "gradient" else ["--out", out]
    p = cli(*args, *extra)
    _one_line_error(p, field)
    assert not out.exists()
    assert not any(tmp_path.iterdir())  # no partial output anywhere


def test_unreadable_toml(cli, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("n_vehicles = = 3")
    p = cli("simulate", "--scenario", f, "--out", tmp_path / "o")
    _one_line_error(p, "scenario")


def test_previous_run_is_not_overwritten(cli, tmp_path):
    out = tmp_path / "run"
    p = cli("simulate", "--controller", "none", "--no-figures", *SHORT, "--out", out)
    assert p.returncode == 0, p.stderr
    before = (out / "results.json").read_bytes()
    p = cli("simulate", "--controller", "fs", *SHORT, "--out", out)
    _one_line_error(p, "out")
    assert (out / "results.json").read_bytes() == before


def test_simulate_writes_results_and_figures(cli, tmp_path):
    out = tmp_path / "sim"
    p = cli("simulate", "--controller", "fs", *SHORT, "--out", out)
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["collisions"]["count"] == 0 and res["mean_speed"] > 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["scenario"]["warmup_steps"] == 6000 and cfg["controller"] == "fs"
    assert (out / "spacetime.png").stat().st_size > 10_000 and (out / "timeseries.png").exists()
    # the resolved scenario re-runs exactly
    again = out.parent / "again"
    p = cli("simulate", "--controller", "fs", "--scenario", out / "scenario.toml", "--no-figures", "--out", again)
    assert p.returncode == 0, p.stderr
    assert json.loads((again / "results.json").read_text())["objective"] == res["objective"]
    assert not [f for f in out.parent.iterdir() if f.name.startswith(".")]  # staging dir moved away


def test_gradient_check_json(cli):
    p = cli("gradient", "--controller", "idm", *SHORT, "--check", "fd")
    assert p.returncode == 0, p.stderr
    g = json.loads(p.stdout)
    assert len(g["gradient"]) == 5 and len(g["finite_difference"]) == 5
    assert g["relative_error_norm"] < 1e-5
    assert "caveat" in g


def test_gradient_check_is_complex_step_by_default(cli):
    p = cli("gradient", "--controller", "fs", *SHORT, "--check")
    assert p.returncode == 0, p.stderr
    g = json.loads(p.stdout)
    assert g["check"] == "complex_step" and len(g["complex_step"]) == 8
    assert g["relative_error_norm"] < 1e-9
    assert g["worst_parameter"]["name"] in g["param_names"]


def test_version_negative_numbers_and_params_from(cli, tmp_path):
    from ringsumo import __version__

    p = cli("--version")
    assert p.returncode == 0 and p.stdout.splitlines()[0] == f"ringsumo {__version__}"  # then the provenance
    # numbers that start with a minus sign are values, not options
    p = cli(
        "simulate",
        "--controller",
        "linear",
        *SHORT,
        "--params",
        "-1,0.6,16,0.2,0.4,30,70",
        "--no-figures",
        "--out",
        tmp_path / "neg",
    )
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "neg" / "results.json").read_text())["params"][0] == -1.0
    config = json.loads((tmp_path / "neg" / "config.json").read_text())
    assert config["ringsumo_version"] == __version__  # the version --version prints: one definition
    p = cli(
        "optimize",
        "--controller",
        "linear",
        *SHORT,
        "--method",
        "local",
        "--maxiter",
        "2",
        "--bounds",
        "-1:2,.4:.8,15:22,.15:.4,.3:.6,10:70,50:200",
        "--no-figures",
        "--out",
        tmp_path / "opt",
    )
    assert p.returncode == 0, p.stderr
    opt = json.loads((tmp_path / "opt" / "results.json").read_text())
    # the printed parameters are the stored ones, at full precision
    printed = [float(t.split("=")[1]) for t in p.stdout.split("params ")[1].split(", ")]
    assert printed == opt["params"]
    # a run's parameters carry into the next command exactly
    p = cli(
        "simulate",
        "--controller",
        "linear",
        *SHORT,
        "--params-from",
        tmp_path / "opt",
        "--no-figures",
        "--out",
        tmp_path / "again",
    )
    assert p.returncode == 0, p.stderr
    again = json.loads((tmp_path / "again" / "results.json").read_text())
    assert again["params"] == opt["params"] and again["objective"] == opt["objective"]
    p = cli("simulate", "--controller", "fs", *SHORT, "--params-from", tmp_path / "opt", "--out", tmp_path / "x")
    _one_line_error(p, "params-from")


def test_optimize_writes_results(cli, tmp_path):
    out = tmp_path / "opt"
    p = cli(
        "optimize", "--controller", "fs", *SHORT, "--maxiter", "3", "--method", "local", "--no-figures", "--out", out
    )
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    for k in ("params", "objective", "mean_speed", "n_evals", "wall_s", "message"):
        assert k in res
    assert res["objective"] <= res["optimization"]["history"][0]["objective"] + 1e-9 and res["n_evals"] >= 1
    assert "iter" in p.stderr and res["method"] == "local"


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_optimize_global_is_the_default_and_reproducible(cli, tmp_path):
    """The default method: CMA-ES over batched rollouts, then adjoint L-BFGS-B; progress per generation; the
    same seed gives the same parameters to the bit, another seed other ones."""
    runs = {}
    for name, extra in (("a", []), ("b", []), ("c", ["--seed", "3"])):
        out = tmp_path / name
        p = cli("optimize", "--controller", "fs", *SHORT, "--budget", "240", "--no-figures", "--out", out, *extra)
        assert p.returncode == 0, p.stderr
        runs[name] = json.loads((out / "results.json").read_text())
        if name == "a":
            assert "generation" in p.stderr and "rollouts" in p.stderr
    a, b, c = runs["a"], runs["b"], runs["c"]
    assert a["method"] == "global" and a["optimization"]["n_rollouts"] == 240
    assert a["optimization"]["n_gradients"] >= 1 and a["n_evals"] == 240 + a["optimization"]["n_gradients"]
    assert a["params"] == b["params"] and a["objective"] == b["objective"]
    assert c["params"] != a["params"]  # (never worse than local: tests/test_adjoint.py)
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["method"] == "global" and cfg["budget"] == 240 and cfg["seed"] == 0


def test_optimize_per_av(cli, tmp_path):
    out = tmp_path / "opt"
    per_av = ["--set", "n_av=2", "--set", "av_placement=even", "--set", "av_policy=per-av"]
    p = cli(
        "optimize",
        "--controller",
        "idm",
        *SHORT,
        *per_av,
        "--maxiter",
        "2",
        "--budget",
        "240",
        "--no-figures",
        "--out",
        out,
    )
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    names = res["optimization"]["param_names"]
    assert len(res["params"]) == 10 and names[0] == "v0@0" and names[5] == "v0@20"
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["param_names"] == names and len(cfg["bounds"]) == 10
    # the run directory re-runs: its scenario file and parameters give the same mean speed
    p = cli(
        "simulate",
        "--controller",
        "idm",
        "--scenario",
        out / "scenario.toml",
        "--params",
        ",".join(repr(v) for v in res["params"]),
        "--no-figures",
        "--out",
        tmp_path / "again",
    )
    assert p.returncode == 0, p.stderr
    again = json.loads((tmp_path / "again" / "results.json").read_text())
    assert again["metrics"]["mean_speed"] == res["metrics"]["mean_speed"]


def test_validate_command(cli, tmp_path):
    out = tmp_path / "val"
    p = cli("validate", "--scenario", "sumo-twin", "--controller", "idm", *SHORT, "--out", out)
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["safe"] and res["max_position_diff_m"] <= 1e-6
    for k in ("internal", "sumo", "max_position_diff_m", "max_speed_diff_mps", "collisions", "teleports"):
        assert k in res
    assert (out / "table.md").exists() and (out / "sumo" / "ring.net.xml").exists()


def test_validate_collision_exits_1(cli, tmp_path):
    out = tmp_path / "crash"
    p = cli(
        "validate",
        "--scenario",
        "sumo-twin",
        "--controller",
        "linear",
        "--params=-50,5,22,0.4,0.3,1,2",
        "--set",
        "warmup_steps=6000",
        "--set",
        "horizon_steps=400",
        "--no-figures",
        "--out",
        out,
    )
    assert p.returncode == 1
    assert "FAILED" in p.stderr and "collision" in p.stderr
    assert json.loads((out / "results.json").read_text())["safe"] is False


def test_help_and_module_entry(cli):
    p = run_cli("--help")  # `python -m ringsumo` in a fresh interpreter: the module entry itself
    assert p.returncode == 0 and "usage" in p.stdout and "pipeline" in p.stdout
    for sub in ("simulate", "gradient", "optimize", "netgen", "validate", "pipeline"):
        p = cli(sub, "--help")
        assert p.returncode == 0 and "usage" in p.stdout


def test_readme_python_example_runs_as_written():
    """The README's Python example, executed as it stands."""
    namespace = run_doc_example()
    r, v, o = namespace["r"], namespace["v"], namespace["o"]
    assert r.collisions == 0 and r.v.shape == (301, 41)
    assert v.safe and v.agree and v.max_position_diff_m == 0.0
    assert o.success and len(o.x) == 5 and o.nfev >= 240
    assert namespace["s"].wave_number == 1 and not namespace["s"].stable


def test_validate_reports_safe_and_agree_apart(cli, tmp_path):
    """A forward-Euler run in SUMO is safe but not meant to agree; the summary says so instead of PASSED."""
    out = tmp_path / "val"
    p = cli("validate", "--scenario", "paper", "--controller", "fs", *SHORT, "--no-figures", "--out", out)
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["safe"] is True and res["agree"] is None and res["max_position_diff_m"] > 0.1
    assert "agreement not expected" in p.stdout and "PASSED" not in p.stdout
    out = tmp_path / "twin"
    p = cli("validate", "--scenario", "sumo-twin", "--controller", "fs", *SHORT, "--no-figures", "--out", out)
    res = json.loads((out / "results.json").read_text())
    assert res["safe"] is True and res["agree"] is True and "the simulators agree" in p.stdout


def test_outputs_honour_the_umask(tmp_path):
    """Files 0644 and folders 0755 under umask 022: colleagues can read a run."""
    import os
    import stat
    import subprocess
    import sys

    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run(
        [sys.executable, "-m", "ringsumo", "simulate", *SHORT, "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        preexec_fn=lambda: os.umask(0o022),
        cwd=ROOT,
    )
    assert p.returncode == 0, p.stderr
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    for f in out.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == (0o755 if f.is_dir() else 0o644), f


def test_scenarios_lists_start_values_bounds_and_horizons(cli):
    p = cli("scenarios")
    assert p.returncode == 0, p.stderr
    assert "warm-up 25000 steps (6250 s), horizon 5000 steps (1250 s)" in p.stdout
    assert "dx1      [m]  default 4.5  start 4.5  bounds [3, 7]" in p.stdout
    assert "v0       [m/s]  default 33.33  start 33.33  bounds [15, 35]" in p.stdout


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_optimizer_that_does_not_converge_says_so_on_stderr(cli, tmp_path):
    p = cli("optimize", "--controller", "idm", "--method", "local", "--maxiter", "2", *SHORT, "--out", tmp_path / "a")
    assert p.returncode == 0, p.stderr  # the result is valid, only not converged
    warning = [l for l in p.stderr.splitlines() if "warning" in l]
    assert len(warning) == 1 and "ITERATIONS REACHED LIMIT" in warning[0] and "--maxiter" in warning[0]
    # FollowerStopper's line search fails where its speed command jumps: the hint names the other methods
    p = cli("optimize", "--scenario", "sumo-twin", "--controller", "fs", "--method", "local", "--out", tmp_path / "b")
    res = json.loads((tmp_path / "b" / "results.json").read_text())
    warning = [l for l in p.stderr.splitlines() if "warning" in l]
    if res["optimization"]["success"]:
        assert not warning
    else:
        assert len(warning) == 1 and "--method global" in warning[0] and "--restarts" in warning[0]


def test_simulate_with_collisions_says_why_in_one_line(cli, tmp_path):
    # forward Euler at a 1.5 s step overshoots: the humans run into each other
    args = ["--controller", "none", "--set", "dt=1.5", "--set", "warmup_steps=1000", "--set", "horizon_steps=300"]
    p = cli("simulate", *args, "--out", tmp_path / "c", "--no-figures")
    res = json.loads((tmp_path / "c" / "results.json").read_text())
    assert res["collisions"]["count"] > 0
    assert p.returncode == 1
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "collision" in lines[0] and "results.json" in lines[0], p.stderr


def test_sweep_out_that_is_a_file_is_one_line(cli, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[sweep]\nscenario = 'paper'\ncontrollers = ['fs']\nn_av = [1]\n")
    (tmp_path / "out").write_text("a file where the sweep wants its directory")
    _one_line_error(cli("sweep", f, "--out", tmp_path / "out"), "out")


def test_an_unexpected_error_is_one_line_with_the_traceback_on_request(monkeypatch, capsys):
    """A bug or an environment failure still ends in one line (exit 1); RINGSUMO_DEBUG=1 shows the traceback."""
    from ringsumo import cli as cli_module

    def broken(args):
        raise RuntimeError("disk on fire\nsecond line")

    monkeypatch.setattr(cli_module.scenarios, "run", broken)
    monkeypatch.delenv("RINGSUMO_DEBUG", raising=False)
    assert cli_module.main(["scenarios"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "RuntimeError: disk on fire" in err and "RINGSUMO_DEBUG" in err
    monkeypatch.setenv("RINGSUMO_DEBUG", "1")
    with pytest.raises(RuntimeError):
        cli_module.main(["scenarios"])


def test_an_interrupt_hidden_by_a_failing_clean_up_is_still_the_interrupt(monkeypatch, capsys):
    """A signal inside a library's drawing made its clean-up raise an error of its own (seen once in CI from
    tests/test_animate.py's Ctrl-C: ValueError, exit 1); the command still says it was interrupted, exit 130."""
    import signal

    from ringsumo import cli as cli_module
    from ringsumo.errors import Interrupted

    def drawing(args):
        try:
            raise Interrupted(signal.SIGINT)
        finally:
            raise ValueError("Invalid bounding box")

    monkeypatch.setattr(cli_module.scenarios, "run", drawing)
    assert cli_module.main(["scenarios"]) == 130
    assert capsys.readouterr().err == "ringsumo scenarios: interrupted by SIGINT; no partial output left\n"


def test_netgen_refuses_a_non_empty_out_and_takes_set(cli, tmp_path):
    out = tmp_path / "nets"
    p = cli("netgen", "--scenario", "paper", "--set", "n_vehicles=30", "--out", out)
    assert p.returncode == 0, p.stderr
    routes = (out / "paper" / "ring.rou.xml").read_text()
    assert routes.count("<vehicle ") == 30
    before = (out / "paper" / "ring.net.xml").read_bytes()
    p = cli("netgen", "--scenario", "paper", "--out", out)
    _one_line_error(p, "out")
    assert (out / "paper" / "ring.net.xml").read_bytes() == before  # untouched
    p = cli("netgen", "--scenario", "paper", "--set", "n_vehicles=1", "--out", tmp_path / "n2")
    _one_line_error(p, "n_vehicles")
    assert not (tmp_path / "n2").exists()


@pytest.mark.slow  # (compiles groups in processes of their own: the quick suite's longest test)
def test_warm_by_group_in_processes_side_by_side(cli):
    """``warm --for`` compiles (here: loads) the named groups' units, each place's forward run first and the rest
    in spawned processes; every unit of the groups is reported once, on a progress line of its own."""
    from ringsumo.warm import units_of

    r = cli("warm", "--for", "stability,calibrate", "--jobs", "2")
    assert r.returncode == 0, r.stderr
    line = r.stdout.strip().splitlines()[-1]
    assert "2 processes" in line
    progress = [ln for ln in r.stderr.splitlines() if ln.startswith("warm: ")]
    expected = units_of(("stability", "calibrate"))
    assert f"{len(expected)} units" in line and len(progress) == len(expected)
    names = [re.match(r"warm: (.+) [0-9.]+ s \(\d+/\d+, ", ln).group(1) for ln in progress]
    assert sorted(names) == sorted(f"{u} on {p}" for _, u, p in expected)
    runs = sum(1 for _, u, _ in expected if u == "run")
    assert all(n.startswith("run on ") for n in names[:runs])  # the forward runs first


@pytest.mark.parametrize("args,field", [(["--for", "simulate,nope"], "for:"), (["--jobs", "0"], "jobs:")])
def test_warm_bad_input_one_line_exit_2(cli, args, field):
    r = cli("warm", *args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and field in r.stderr, r.stderr
