"""The figures, built from short real runs (internal simulator, SUMO through libsumo, sweep points) and checked
on their matplotlib objects: time in seconds, the AV in the legend, the internal-vs-SUMO difference panels
on an honest axis, readable sweep legends, no wide empty margins, the PNG written."""

import json

import numpy as np
import pytest

import ringsumo
from ringsumo import plots
from ringsumo.models.controllers import CONTROLLERS

PNG = b"\x89PNG\r\n\x1a\n"
DIFF_LABEL = "SUMO \u2212 internal"


def _short(name):
    return ringsumo.load_scenario(name, horizon_steps=200, warmup_steps=200)


def _legend_texts(fig):
    legends = [a.get_legend() for a in fig.axes if a.get_legend()] + list(fig.legends)
    return [t.get_text() for lg in legends for t in lg.get_texts()]


def _content_fraction(fig):
    """How much of the figure, in width and in height, its drawn content spans."""
    fig.canvas.draw()
    box = fig.get_tightbbox(fig.canvas.get_renderer())  # inches
    w, h = fig.get_size_inches()
    return box.width / w, box.height / h


def _written(path):
    data = path.read_bytes()
    assert data[:8] == PNG and len(data) > 20_000
    return True


@pytest.fixture(scope="module")
def paper_run():
    sc = _short("paper")
    return sc, ringsumo.simulate(sc, "fs")


def _both_simulators(name, tmp_path):
    """Both simulators on a short horizon: the trajectories validate() hands to the figure (ring coordinates)."""
    from ringsumo.sumo import netgen
    from ringsumo.sumo.validate import validate

    sc = _short(name)
    files = netgen.write_scenario_files(sc, tmp_path, name)
    res = validate(sc, "fs", np.array(CONTROLLERS["fs"].default_params), files["sumocfg"].parent)
    tr, w = res.trajectories, sc.warmup_steps
    (Xi, Vi, _), (Xs, Vs, _) = tr.internal, tr.sumo  # (positions, speeds, gaps)
    return sc, res, (Xi[w:], Vi[w:]), (Xs[w:], Vs[w:]), tr.av_idx


def test_spacetime_in_seconds_with_the_av_in_the_legend(paper_run, tmp_path):
    sc, r = paper_run
    fig = plots.spacetime_figure(r.x, r.v, sc.length, r.av_idx, "paper: fs", dt=sc.dt)
    ax, cbar = fig.axes  # the diagram and its colour bar, nothing else
    assert ax.get_xlabel() == "time [s]" and cbar.get_ylabel() == "speed [m/s]"
    assert ax.get_xlim() == pytest.approx((0.0, sc.horizon_steps * sc.dt))
    assert _legend_texts(fig) == [f"AV (vehicle {int(r.av_idx[0])})"]
    # the raster is made at the axes' final pixel height and stays there (the layout is frozen)
    (img,) = ax.images
    assert img.get_array().shape[0] == round(ax.get_window_extent().height)
    wf, hf = _content_fraction(fig)
    assert wf > 0.95 and hf > 0.95
    assert _written(plots.spacetime(tmp_path / "st.png", r.x, r.v, sc.length, r.av_idx, "paper: fs", dt=sc.dt))


def test_timeseries_in_seconds(paper_run, tmp_path):
    sc, r = paper_run
    fig = plots.timeseries_figure(r.v, r.gaps, sc.dt, list(r.av_idx), "paper: fs")
    speed, gap = fig.axes
    assert gap.get_xlabel() == "time [s]" and speed.get_ylabel() == "speed [m/s]"
    t = speed.lines[0].get_xdata()
    assert t[0] == 0.0 and t[-1] == pytest.approx(sc.horizon_steps * sc.dt)
    assert _legend_texts(fig) == ["humans", f"AV (vehicle {int(r.av_idx[0])})", "ring mean"]
    wf, hf = _content_fraction(fig)
    assert wf > 0.95 and hf > 0.95
    assert _written(plots.timeseries(tmp_path / "ts.png", r.v, r.gaps, sc.dt, list(r.av_idx), "paper: fs"))


def test_pair_of_agreeing_runs_has_flat_difference_on_an_honest_axis(tmp_path):
    """sumo-twin: the simulators agree to the bit, so every difference is exactly 0 and the panels show a
    flat line at 0 on a readable, symmetric axis whose span says how close that is."""
    sc, res, left, right, av = _both_simulators("sumo-twin", tmp_path)
    assert res.max_position_diff_horizon_m == 0.0 and res.max_speed_diff_horizon_mps == 0.0
    w = sc.warmup_steps
    fig = plots.spacetime_pair_figure(left, right, sc.length, av, ("internal", "SUMO"), t0=w, dt=sc.dt)
    diff = [a for a in fig.axes if DIFF_LABEL in a.get_ylabel()]
    assert [a.get_ylabel().split(",")[0] for a in diff] == ["\u0394x", "\u0394v"]
    assert len(fig.axes) == 2 + 2 + 1  # two diagrams, two difference panels, one colour bar
    t_end = (w + sc.horizon_steps) * sc.dt
    for ax in fig.axes[:4]:
        assert ax.get_xlabel() == "time [s]"
        assert ax.get_xlim() == pytest.approx((w * sc.dt, t_end))
    for ax, unit in zip(diff, ("m", "m/s"), strict=True):
        lo, hi = ax.get_ylim()
        assert lo == -hi and hi == plots.DIFF_FLOOR["position" if unit == "m" else "speed"]
        assert ax.get_title(loc="left").endswith(f"= 0 {unit}")
        assert len(ax.lines) == sc.n_vehicles and all(np.all(line.get_ydata() == 0.0) for line in ax.lines)
    assert f"AV (vehicle {int(av[0])})" in _legend_texts(fig) and "humans" in _legend_texts(fig)
    wf, hf = _content_fraction(fig)
    assert wf > 0.95 and hf > 0.95
    path = plots.spacetime_pair(tmp_path / "pair.png", left, right, sc.length, av, ("a", "b"), t0=w, dt=sc.dt)
    assert _written(path)


def test_pair_of_parting_runs_shows_the_whole_difference(tmp_path):
    """paper (forward Euler) against SUMO's step: the runs part, and the axis holds every vehicle's difference."""
    sc, res, left, right, av = _both_simulators("paper", tmp_path)
    fig = plots.spacetime_pair_figure(left, right, sc.length, av, dt=sc.dt, t0=sc.warmup_steps)
    dx_ax, dv_ax = (a for a in fig.axes if DIFF_LABEL in a.get_ylabel())
    for ax, peak in ((dx_ax, res.max_position_diff_horizon_m), (dv_ax, res.max_speed_diff_horizon_mps)):
        assert peak > 0.01
        data = np.abs(np.concatenate([line.get_ydata() for line in ax.lines]))
        assert data.max() == pytest.approx(peak)
        assert peak <= ax.get_ylim()[1] <= 1.6 * peak and ax.get_ylim()[0] == -ax.get_ylim()[1]
        assert f"{peak:.3g}" in ax.get_title(loc="left")


def test_old_calls_still_work_and_do_not_claim_seconds(paper_run, tmp_path):
    """The jobs' calls without dt: the figure is written and its time axis says steps, not seconds."""
    sc, r = paper_run
    fig = plots.spacetime_figure(r.x, r.v, sc.length, r.av_idx, "no dt", t0=5)
    assert fig.axes[0].get_xlabel() == "time step" and fig.axes[0].get_xlim() == (5, 5 + sc.horizon_steps)
    pair = (r.x, r.v)
    assert _written(plots.spacetime_pair(tmp_path / "p.png", pair, pair, sc.length, r.av_idx, ("a", "b"), t0=5))
    assert _written(plots.spacetime(tmp_path / "s.png", r.x, r.v, sc.length, r.av_idx, "no dt"))


def test_override_labels_are_readable():
    assert plots.overrides_label({"human.a": 0.8, "v_eq": 12.0, "flavour": "sumo"}) == (
        "flavour=sumo, human.a=0.8, v_eq=12"
    )
    text = plots.overrides_label({"human_variation": {"T": 0.1, "a": 0.1}, "av_indices": [0, 20]})
    assert text == "av_indices=(0, 20), human_variation=(T=0.1, a=0.1)"
    points = [{"human.a": 0.8, "horizon_steps": 300}, {"human.a": 0.9, "horizon_steps": 300}, {"human.a": 0.9}]
    assert plots.varying_keys(points) == ["horizon_steps", "human.a"]
    assert plots.varying_keys(points[:2]) == ["human.a"]


@pytest.fixture(scope="module")
def sweep_rows():
    """Four real sweep points (evaluated at the paper's FS parameters): two human accelerations, one and two AVs."""
    from ringsumo.sweep.execute import run_point
    from ringsumo.sweep.grid import GridPoint

    rows = []
    for n_av in (1, 2):
        for a in (0.8, 0.9):
            pt = GridPoint(
                controller="fs",
                n_av=n_av,
                fields={"human.a": a, "horizon_steps": 200, "warmup_steps": 200},
                base="sumo-twin",
                mode="evaluate",
                av_placement="even",
                starts=1,
                maxiter=1,
                seed=0,
                params=list(CONTROLLERS["fs"].default_params),
                validate=False,
            ).with_id()
            rows.append(run_point(pt))
    assert all(r["status"] == "ok" for r in rows), [r.get("error") for r in rows]
    return rows


def test_penetration_legend_names_points_by_their_overrides(sweep_rows, tmp_path):
    fig = plots.penetration_figure(sweep_rows)
    texts = _legend_texts(fig)
    assert texts == ["fs, human.a=0.8", "fs, human.a=0.9", "no control, human.a=0.8", "no control, human.a=0.9"]
    assert not any(c in t for t in texts for c in "{}\"'")
    assert "horizon_steps=200" in fig._suptitle.get_text() and "{" not in fig._suptitle.get_text()
    mean_speed_ax = fig.axes[0]
    assert [line.get_xdata().tolist() for line in mean_speed_ax.lines[:1]] == [[100 / 41, 200 / 41]]
    plots.penetration_curves(tmp_path / "penetration.png", sweep_rows)
    assert _written(tmp_path / "penetration.png")


def test_robustness_figure_labels_and_the_data_keep_their_keys(sweep_rows, tmp_path, monkeypatch):
    from ringsumo.sweep import outputs

    drawn = []
    real = plots.robustness_matrix
    monkeypatch.setattr(plots, "robustness_matrix", lambda path, M, labels, title: drawn.append((labels, title)))
    result = outputs.robustness(sweep_rows, tmp_path)
    assert sorted(result) == ["fs/1", "fs/2"]
    for labels, title in drawn:
        assert labels == ["human.a=0.8", "human.a=0.9"]  # grid order
        assert "horizon_steps=200, warmup_steps=200" in title and "{" not in title
    # summary.json and robustness.csv keep the machine-readable scenario keys
    assert [json.loads(k)["human.a"] for k in result["fs/1"]["labels"]] == [0.8, 0.9]
    M = np.array(result["fs/1"]["mean_speed"])
    fig = plots.robustness_figure(M, *drawn[0])
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["human.a=0.8", "human.a=0.9"]
    assert [t.get_text() for t in ax.texts] == [f"{v:.2f}" for v in M.ravel()]
    assert _written(real(tmp_path / "r.png", M, *drawn[0]))


@pytest.mark.parametrize("backend", ["svg", "pdf"])
def test_importing_and_drawing_leave_the_callers_backend_alone(backend, tmp_path):
    """A caller's matplotlib backend (a notebook's inline one) survives importing ringsumo.plots and drawing
    and saving a figure with it; pyplot's figure list stays empty. In a fresh interpreter, MPLBACKEND unset."""
    import os
    import subprocess
    import sys

    code = f"""
import matplotlib
matplotlib.use({backend!r})
import numpy as np
import ringsumo.plots as plots
assert matplotlib.get_backend().lower() == {backend!r}, ("import", matplotlib.get_backend())
fig = plots.robustness_figure(np.full((2, 2), 7.5), ["a", "b"], "t")
plots.robustness_matrix({str(tmp_path / "r.png")!r}, np.full((2, 2), 7.5), ["a", "b"], "t")
assert matplotlib.get_backend().lower() == {backend!r}, ("draw", matplotlib.get_backend())
import matplotlib.pyplot as plt
assert plt.get_fignums() == [], plt.get_fignums()
print("ok")
"""
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr
    assert (tmp_path / "r.png").read_bytes()[:8] == PNG
