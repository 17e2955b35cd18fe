"""``ringsumo watch`` and the runner behind it: the libsumo coupling driven through TraCI, on sumo and on sumo-gui
under a virtual X display (Xvfb), gives the same trajectories to the bit; the GUI's screenshot shows the ring
and the red AV; no display is a one-line error.

The GUI tests need Xvfb (apt-get install xvfb): without it they skip, saying so; .ci/run installs it and sets
RINGSUMO_REQUIRE_XVFB=1, which turns that skip into a failure."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import traci
from conftest import parse_xml_strictly

from ringsumo.ring import RingSystem, resolve_params, warmup
from ringsumo.scenario import BUILTINS
from ringsumo.sumo import netgen
from ringsumo.sumo.runner import AV_COLOR, SumoRing
from ringsumo.sumo.watch import COLOUR_BINS, SETTINGS, SPEED_RANGE, VEHICLE_EXAGGERATION, SpeedColours

SHORT = ["--set", "warmup_steps=400", "--set", "horizon_steps=400"]  # 100 s of warm-up, 100 s with the AV
SC = BUILTINS["sumo-twin"].replace(warmup_steps=400, horizon_steps=400)
AV_RGB = np.array(AV_COLOR[:3])


def test_gui_settings_file_is_well_formed(tmp_path):
    """watch hands sumo-gui this file (--gui-settings-file); sumo-gui refuses one that is not well-formed XML."""
    f = tmp_path / "gui-settings.xml"
    f.write_text(SETTINGS)
    vehicles = parse_xml_strictly(f).find("scheme/vehicles")
    assert vehicles is not None and float(vehicles.get("vehicle_exaggeration")) == VEHICLE_EXAGGERATION


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return netgen.write_scenario_files(SC, tmp_path_factory.mktemp("nets"))["sumocfg"].parent


@pytest.fixture(scope="module")
def setup():
    av = warmup(SC).av_idx
    return RingSystem.from_scenario(SC, "fs", av), resolve_params(SC, "fs"), av


@pytest.fixture(scope="module")
def reference(files, setup):
    """The libsumo run: what validate compares with the internal simulator."""
    system, p, av = setup
    with SumoRing(SC, files) as ring:
        return ring.run(system, p, av, SC.warmup_steps, SC.horizon_steps)


@pytest.fixture(scope="module")
def display():
    """A virtual X display of our own (Xvfb picks a free number and tells it through -displayfd)."""
    if shutil.which("Xvfb") is None:
        reason = "Xvfb is not installed (apt-get install xvfb): the sumo-gui tests need a display"
        if os.environ.get("RINGSUMO_REQUIRE_XVFB"):
            pytest.fail(reason + "; RINGSUMO_REQUIRE_XVFB is set (CI installs Xvfb)")
        pytest.skip(reason)
    r, w = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    assert number.isdigit(), f"Xvfb did not start (exit status {proc.poll()})"
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def _same(a, b):
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v) and np.array_equal(a.gaps, b.gaps)
    assert (a.collisions, a.teleports) == (b.collisions, b.teleports) == (0, 0)


@pytest.mark.slow  # SUMO as its own program over a socket, twice: 9 s
@pytest.mark.parametrize("reader", ["getters", "subscriptions"])
def test_traci_runner_is_libsumo_to_the_bit(files, setup, reference, reader):
    """The same coupling over a socket to the sumo program: positions and speeds equal to the last bit, and the
    colouring watch adds (setColor on the humans) moves nobody."""
    system, p, av = setup
    with SumoRing(SC, files, reader, module=traci) as ring:
        assert ring.remote and ring.process is not None
        colours = SpeedColours(ring.ls, ring.ids, av, SC.warmup_steps, True)
        r = ring.run(system, p, av, SC.warmup_steps, SC.horizon_steps, on_step=colours)
        # SUMO holds the colours asked for: the humans by the speed they ended at, the AV red
        lo, hi = SPEED_RANGE
        for i, vid in enumerate(ring.ids):
            got = tuple(ring.ls.vehicle.getColor(vid))
            if i in av:
                assert got == AV_COLOR
            else:
                k = int(np.clip(round((r.v[-1, i] - lo) / (hi - lo) * (COLOUR_BINS - 1)), 0, COLOUR_BINS - 1))
                assert got == colours.table[k], (vid, got)
        assert len({tuple(ring.ls.vehicle.getColor(v)) for v in ring.ids}) > 3  # a spread of speeds, of colours
    assert ring.process.returncode == 0
    _same(r, reference)


@pytest.mark.slow  # sumo-gui on a virtual screen: 3 s
def test_sumo_gui_runner_is_libsumo_to_the_bit(files, setup, reference, display, monkeypatch):
    system, p, av = setup
    monkeypatch.setenv("DISPLAY", display)
    gui = netgen.binary("sumo-gui")
    with SumoRing(SC, files, "subscriptions", ["--start", "--quit-on-end", "true"], module=traci, binary=gui) as ring:
        r = ring.run(system, p, av, SC.warmup_steps, SC.horizon_steps)
    _same(r, reference)


def _ring_and_red(path: Path):
    """Pixels of the screenshot: how many are drawn, the fraction of them on one circle about the centre, how
    many 5 degree sectors of it are drawn, the AV-red pixels (count, their distances from the centre over the
    ring's radius, the size of their patch), the ring's radius and the image's smaller side."""
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    h, w, _ = img.shape
    background = img[0, 0]
    drawn = np.abs(img - background).sum(axis=2) > 60
    yy, xx = np.nonzero(drawn)
    r = np.hypot(xx - w / 2, yy - h / 2)
    r0 = np.median(r)
    band = np.abs(r - r0) < 0.06 * r0
    sectors = np.unique((np.degrees(np.arctan2(yy[band] - h / 2, xx[band] - w / 2)) // 5).astype(int))
    # the AV's red, and not the brake lights' (255, 51, 0) of the cars slowing in a jam
    red = np.abs(img - AV_RGB).max(axis=2) < 20
    ry, rx = np.nonzero(red)
    red_r = np.hypot(rx - w / 2, ry - h / 2) / r0 if red.any() else np.zeros(0)
    extent = max(np.ptp(rx), np.ptp(ry)) if red.any() else 0
    return drawn.sum(), band.mean(), sectors.size, red.sum(), red_r, extent, r0, min(h, w)


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_watch_screenshot_shows_the_ring_and_the_av(tmp_path, display, cli, monkeypatch):
    monkeypatch.setenv("DISPLAY", display)
    shot = tmp_path / "shot.png"
    p = cli("watch", "--scenario", "sumo-twin", *SHORT, "--controller", "fs", "--end", 150, "--screenshot", shot)
    assert p.returncode == 0, p.stderr
    assert "600 steps (150 s simulated)" in p.stdout and f"wrote {shot}" in p.stdout
    assert shot.stat().st_size > 1000
    assert sorted(f.name for f in tmp_path.iterdir()) == ["shot.png"]  # no temporary file beside it
    drawn, on_ring, sectors, red, red_r, extent, r0, size = _ring_and_red(shot)
    assert drawn > 3000 and on_ring > 0.9, (drawn, on_ring)  # the road and the cars, on one circle
    assert sectors == 72  # all the way round
    assert 0.3 * size < r0 < 0.5 * size  # zoomed to the ring: it fills the view
    # one red car, on the ring
    assert red > 20 and extent < 0.1 * r0 and np.all(np.abs(red_r - 1) < 0.06), (red, extent, red_r)


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_watch_before_the_horizon_has_no_red_av(tmp_path, display, cli, monkeypatch):
    """Under warm-up the AV drives as a human and is coloured like one: the red is the controller's."""
    monkeypatch.setenv("DISPLAY", display)
    shot = tmp_path / "warm.png"
    p = cli("watch", "--scenario", "sumo-twin", *SHORT, "--end", 50, "--screenshot", shot)
    assert p.returncode == 0, p.stderr
    drawn, on_ring, sectors, red, *_ = _ring_and_red(shot)
    assert sectors == 72 and on_ring > 0.9
    assert red == 0


def _one_line(p, code, *words):
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == code and len(lines) == 1 and "Traceback" not in p.stderr, (p.returncode, p.stderr)
    for word in words:
        assert word in lines[0], lines[0]


def test_no_display_is_one_line(tmp_path, cli, monkeypatch):
    """Exit 2: nothing ran, and the fix is how the command is started."""
    monkeypatch.delenv("DISPLAY", raising=False)
    p = cli("watch", "--scenario", "sumo-twin", *SHORT, "--screenshot", tmp_path / "s.png")
    _one_line(p, 2, "display", "xvfb-run")
    # a display that is not there: sumo-gui itself fails to open it, at once (not after traci's 60 retries)
    unused = next(n for n in range(917, 999) if not Path(f"/tmp/.X11-unix/X{n}").exists())
    monkeypatch.setenv("DISPLAY", f":{unused}")
    p = cli("watch", "--scenario", "sumo-twin", *SHORT, "--screenshot", tmp_path / "s.png")
    _one_line(p, 2, f"cannot open the display :{unused}", "xvfb-run")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args, words",
    [
        (["--end", "0.3"], ["end", "multiple of the step"]),
        (["--end", "0"], ["end", "> 0"]),
        (["--end", "1000"], ["end", "at most warm-up + horizon = 200 s", "horizon_steps"]),
        (["--screenshot", "shot.jpg"], ["screenshot", ".png"]),
        (["--screenshot", "there.png"], ["screenshot", "exists"]),
        (["--controller", "fs", "--params", "1,2"], ["params"]),
    ],
)
def test_bad_input_is_one_line(tmp_path, cli, args, words):
    (tmp_path / "there.png").write_bytes(b"keep")
    p = cli("watch", "--scenario", "sumo-twin", *SHORT, *args, cwd=tmp_path)
    _one_line(p, 2, *words)
    assert (tmp_path / "there.png").read_bytes() == b"keep"


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_closing_the_window_ends_the_watch(display):
    """The user quits sumo-gui mid-run (Ctrl+Q, as xdotool types it): the command ends too, exit 0, saying when."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed (apt-get install xdotool): it types Ctrl+Q into sumo-gui")
    env = dict(os.environ, DISPLAY=display, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    p = subprocess.Popen(
        [sys.executable, "-m", "ringsumo", "watch", "--scenario", "sumo-twin"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        t0 = time.monotonic()
        window: list[str] = []
        while not window:  # sumo-gui's window, on the display within a second or two
            assert p.poll() is None and time.monotonic() - t0 < 60, p.communicate()
            time.sleep(0.2)
            search = ["xdotool", "search", "--name", "SUMO"]
            window = subprocess.run(search, env=env, capture_output=True, text=True).stdout.split()
        time.sleep(1.0)  # the run under way: its 30,000 steps take a minute
        subprocess.run(["xdotool", "windowfocus", window[0], "key", "ctrl+q"], env=env, check=True)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    t = float(out.split("closed at t = ")[1].split(" s")[0])
    assert 0 <= t < 7500, out  # before the end
