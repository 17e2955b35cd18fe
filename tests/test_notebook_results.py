"""The typed results in a notebook: each ``.plot()`` is the figure its command writes, as a matplotlib Figure
(from a real short run, checked on its axes and lines), and each ``.to_frame()`` holds the documented columns
and the result's own values (pandas, the "pandas" extra; skipped where it is not installed)."""

import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

import ringsumo
from ringsumo.sweep import SweepTable


def _short(name):
    return ringsumo.load_scenario(name, horizon_steps=200, warmup_steps=200)


@pytest.fixture(scope="module")
def record():
    return ringsumo.simulate(_short("paper"), "fs")


@pytest.fixture(scope="module")
def validation():
    return ringsumo.validate(_short("sumo-twin"), "fs")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A real sweep of two evaluated points (one and two AVs), read back from its directory."""
    from ringsumo.models.controllers import CONTROLLERS
    from ringsumo.sweep import run_sweep

    d = tmp_path_factory.mktemp("sweep")
    f = d / "s.toml"
    f.write_text(
        f"""
[sweep]
scenario = "sumo-twin"
controllers = ["fs"]
n_av = [1, 2]
av_placement = "even"
mode = "evaluate"
workers = 1

[sweep.params]
fs = {list(CONTROLLERS["fs"].default_params)}

[sweep.grid]
warmup_steps = [200]
horizon_steps = [200]
"""
    )
    run_sweep(f, d / "out")
    return d / "out"


def _lines(ax):
    return len(ax.get_lines())


# -- .plot() -----------------------------------------------------------------------------------------------


def test_simulation_record_plots_its_spacetime_and_timeseries(record):
    fig = record.plot()
    assert isinstance(fig, Figure)
    ax, colorbar = fig.axes
    assert len(ax.get_images()) == 1 and colorbar.get_ylabel() == "speed [m/s]"
    assert ax.get_xlabel() == "time [s]" and "fs" in ax.get_title(loc="left")
    fig = record.plot("timeseries")
    speeds, gaps = fig.axes
    n = record.v.shape[1]
    assert _lines(speeds) == n + 1 and _lines(gaps) == n  # every vehicle, and the ring mean on the speeds
    assert np.array_equal(speeds.get_lines()[-1].get_ydata(), record.v.mean(axis=1))
    with pytest.raises(ValueError, match="kind: 'gif' is not one of spacetime, timeseries"):
        record.plot("gif")


def test_a_notebook_shows_the_figure_as_its_png_without_pyplot(record, tmp_path):
    """IPython's own PNG display of the returned figure, in a session where pyplot set nothing up."""
    formatters = pytest.importorskip("IPython.core.formatters")
    fig = record.plot()
    png = formatters.PNGFormatter()(fig)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert png == plots_png(fig, tmp_path)  # the very file ringsumo simulate writes


def plots_png(fig, tmp_path):
    from ringsumo import plots

    return plots.save(fig, tmp_path / "f.png").read_bytes()


def test_validation_result_plots_both_simulators_and_their_difference(validation):
    assert validation.compared
    fig = validation.plot()
    assert isinstance(fig, Figure)
    internal, sumo, dx, dv, colorbar = fig.axes
    assert len(internal.get_images()) == len(sumo.get_images()) == 1
    n = validation.trajectories.internal[1].shape[1]
    assert _lines(dx) == _lines(dv) == n  # one difference line per vehicle
    assert "SUMO" in sumo.get_title(loc="left") and "internal" in internal.get_title(loc="left")


def test_a_validation_read_back_has_no_figure(validation):
    from ringsumo.sumo.validate import ValidationResult

    back = ValidationResult.from_json(validation.to_json())
    with pytest.raises(ValueError, match="trajectories: this ValidationResult holds none"):
        back.plot()


def test_stability_result_plots_eigenvalues_and_a_roads_transfer():
    s = ringsumo.stability(_short("paper"), "none")
    fig = s.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2  # the whole plane and the close-up
    for ax in fig.axes:
        assert _lines(ax) == 1  # the unit circle
        points = ax.collections[0].get_offsets()
        assert len(points) == s.eigenvalues.size
    with pytest.raises(ValueError, match="kind: 'transfer' is a road's"):
        s.plot("transfer")
    road = ringsumo.stability(ringsumo.load_scenario("road"), "none")
    (ax,) = road.plot("transfer").axes
    assert _lines(ax) == 2  # |G| and the line |G| = 1
    assert np.array_equal(ax.get_lines()[0].get_ydata(), road.transfer.gain)


def test_sweep_table_plots_penetration_curves(sweep):
    table = SweepTable.read(sweep)
    assert len(table) == 2 and all(r["status"] == "ok" for r in table.rows)
    fig = table.plot()
    assert isinstance(fig, Figure)
    speed, flow = fig.axes
    # one controller on one grid point: its curve and the no-control line on each axis
    assert _lines(speed) == _lines(flow) == 2
    pen = sorted(100 * r["penetration"] for r in table.rows)
    assert list(speed.get_lines()[0].get_xdata()) == pen
    with pytest.raises(FileNotFoundError, match="points.jsonl"):
        SweepTable.read(sweep / "nowhere")


# -- .to_frame() ----------------------------------------------------------------------------------------------


def test_simulation_record_frame_is_one_row_per_state_and_vehicle(record):
    pytest.importorskip("pandas")
    df = record.to_frame()
    assert list(df.columns) == ["step", "time_s", "vehicle", "av", "position_m", "speed_mps", "gap_m"]
    steps, n = record.v.shape
    assert len(df) == steps * n
    last = df[df.step == steps - 1]
    assert np.array_equal(last.speed_mps, record.v[-1]) and np.array_equal(last.position_m, record.x[-1])
    assert np.array_equal(last.gap_m, record.gaps[-1])
    assert set(df.vehicle[df.av]) == set(int(i) for i in record.av_idx)
    assert df.time_s.iloc[-1] == pytest.approx((steps - 1) * record.scenario.dt)


def test_validation_frame_is_the_comparison_table(validation):
    pytest.importorskip("pandas")
    df = validation.to_frame()
    assert list(df.columns) == ["internal", "sumo"] and df.index.name == "quantity"
    assert df.loc["mean speed [m/s]", "internal"] == validation.internal["mean_speed"]
    assert df.loc["mean speed [m/s]", "sumo"] == validation.sumo["mean_speed"]
    assert df.loc["collisions", "sumo"] == validation.collisions
    assert np.isnan(df.loc["teleports", "internal"]) and df.loc["teleports", "sumo"] == validation.teleports
    for quantity in df.index:  # every quantity of the results.json table, and no other
        assert f"| {quantity} |" in validation.table_md()


def test_stability_frame_lists_the_eigenvalues_least_stable_first():
    pytest.importorskip("pandas")
    s = ringsumo.stability(_short("paper"), "none")
    df = s.to_frame()
    assert list(df.columns) == ["eigenvalue", "modulus", "growth_rate_per_s", "least_stable"]
    assert len(df) == s.eigenvalues.size and df.least_stable.sum() == 1
    top = df.iloc[0]
    assert top.least_stable and top.eigenvalue == s.least_stable_eigenvalue
    assert top.growth_rate_per_s == pytest.approx(s.growth_rate_per_s, rel=1e-12)
    assert (np.diff(df.modulus) <= 0).all()


def test_sweep_frame_is_points_csv(sweep):
    pytest.importorskip("pandas")
    table = SweepTable.read(sweep)
    df = table.to_frame()
    header = (sweep / "points.csv").read_text().splitlines()[0].split(",")
    assert list(df.columns) == header == table.columns
    by_id = {r["id"]: r for r in table.rows}
    for _, row in df.iterrows():
        assert row.mean_speed == by_id[row.id]["mean_speed"] and row.params == by_id[row.id]["params"]


def test_a_frame_without_pandas_names_the_extra(record, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # what an environment without pandas gives an import
    with pytest.raises(ImportError, match=r'pip install "ringsumo\[pandas\]"'):
        record.to_frame()
