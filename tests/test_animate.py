"""``ringsumo animate``: a GIF of a run's trajectories.npz, the cars moving round the ring and the AV marked red;
small, never over an existing file, nothing left behind when it fails or is interrupted."""

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import start_cli
from PIL import Image

from ringsumo.animate import AV_RGB, animate_npz, default_every, frame_indices
from ringsumo.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "warmup_steps=400", "--set", "horizon_steps=400"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("animate") / "run"
    p = start_cli("simulate", "--scenario", "sumo-twin", *SHORT, "--trajectories", "--no-figures", "--out", d)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    return d


def _frames(path):
    with Image.open(path) as im:
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")).astype(int))
        return frames, im.info


def _av_patch(frame):
    """The AV's red pixels: how many, and their centre."""
    ys, xs = np.nonzero(np.abs(frame - np.array(AV_RGB)).max(axis=2) < 25)
    return ys.size, (xs.mean(), ys.mean()) if ys.size else (np.nan, np.nan)


@pytest.mark.slow  # a long run of the real commands: CI's slow suite, not the quick one
def test_animate_a_run(run_dir, cli):
    p = cli("animate", run_dir)
    assert p.returncode == 0, p.stderr
    gif = run_dir / "trajectories.gif"
    # 401 states (the horizon), a frame every 2 s = 8 steps, and the last state
    every = default_every(401, 0.25)
    assert every == 8 and f"wrote {gif}: 51 frames" in p.stdout
    frames, info = _frames(gif)
    assert len(frames) == 51 and info["loop"] == 0 and info["duration"] == 50  # 20 frames a second
    assert gif.stat().st_size < 1_000_000
    assert frames[0].shape[:2] == (448, 400)
    patches = [_av_patch(f) for f in frames]
    assert all(n > 40 for n, _ in patches)  # the AV, big and red, in every frame
    # the cars move: the AV's red patch goes round the ring, and the humans' dots change too
    (x0, y0), (x1, y1) = patches[0][1], patches[10][1]
    assert np.hypot(x1 - x0, y1 - y0) > 20
    ring = np.zeros(frames[0].shape[:2], bool)
    ring[70:380, 20:380] = True  # the ring's square, clear of the time text in its middle
    ring[160:250, 100:300] = False
    changed = [(np.abs(a - b).sum(axis=2) > 0)[ring].sum() for a, b in zip(frames, frames[1:], strict=False)]
    assert min(changed) > 100, changed


def test_never_over_an_existing_file(run_dir, cli, tmp_path):
    out = tmp_path / "ring.gif"
    out.write_bytes(b"mine")
    p = cli("animate", run_dir, "--out", out)
    assert p.returncode == 2 and "exists" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert out.read_bytes() == b"mine"


def test_a_run_without_trajectories_is_one_line(tmp_path, cli):
    (tmp_path / "results.json").write_text("{}")
    p = cli("animate", tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "no trajectories.npz" in lines[0] and "--trajectories" in lines[0]
    p = cli("animate", tmp_path, "--sumo")
    assert p.returncode == 2 and "trajectories_sumo.npz" in p.stderr and "validate" in p.stderr
    assert sorted(f.name for f in tmp_path.iterdir()) == ["results.json"]


@pytest.mark.parametrize(
    "args, field", [(["--fps", "0"], "fps"), (["--every", "0"], "every"), (["--out", "x.png"], ".gif")]
)
def test_bad_options_are_one_line(run_dir, cli, tmp_path, args, field):
    p = cli("animate", run_dir, "--out", "x.gif", *args, cwd=tmp_path)
    assert p.returncode == 2 and field in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert list(tmp_path.iterdir()) == []


def test_animate_npz_for_callers(run_dir, tmp_path):
    """The function the pipeline calls: what it reports is the file it wrote."""
    gif = tmp_path / "a.gif"
    info = animate_npz(run_dir / "trajectories.npz", gif, fps=5, every=50, title="a title")
    frames, meta = _frames(gif)
    assert info["frames"] == len(frames) == 9 and info["every"] == 50 and info["seconds_per_frame"] == 12.5
    assert info["bytes"] == gif.stat().st_size and meta["duration"] == 200
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.gif"]  # no temporary file beside it
    with pytest.raises(ConfigError, match="exists"):
        animate_npz(run_dir / "trajectories.npz", gif)
    bad = tmp_path / "bad.npz"
    np.savez(bad, t_s=np.zeros(3))
    with pytest.raises(ConfigError, match="not a ringsumo trajectories file"):
        animate_npz(bad, tmp_path / "b.gif")
    assert not (tmp_path / "b.gif").exists() and not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_frame_sampling():
    assert frame_indices(401, 8)[[0, -1]].tolist() == [0, 400]
    assert frame_indices(10, 4).tolist() == [0, 4, 8, 9]  # ends on the run's last state
    # a full sumo-twin horizon (5,000 steps) and a validate run with its warm-up (30,000): at most 300 frames
    assert len(frame_indices(5001, default_every(5001, 0.25))) <= 300
    assert len(frame_indices(30001, default_every(30001, 0.25))) <= 300
    assert default_every(401, 0.25) * 0.25 == 2.0


def test_interrupted_animate_leaves_nothing(run_dir, tmp_path):
    """Ctrl-C while the frames are drawn: exit 130, no GIF and no temporary file."""
    src = tmp_path / "run"
    src.mkdir()
    (src / "trajectories.npz").write_bytes((run_dir / "trajectories.npz").read_bytes())
    p = start_cli("animate", src, "--every", "1", cwd=tmp_path)  # 401 frames: seconds of drawing
    t0 = time.monotonic()
    while not [f for f in src.iterdir() if f.name.endswith(".tmp.gif")]:
        assert p.poll() is None and time.monotonic() - t0 < 60, "the animation never started"
        time.sleep(0.05)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted by SIGINT" in err and "Traceback" not in err
    assert sorted(f.name for f in src.iterdir()) == ["trajectories.npz"]


def test_making_a_gif_leaves_the_callers_backend_alone(tmp_path):
    """A caller's matplotlib backend (a notebook's inline one) survives importing ringsumo.animate and making a
    GIF; pyplot's figure list stays empty. In a fresh interpreter, MPLBACKEND unset, on synthetic trajectories
    (no simulation: the drawing is what is tested)."""
    import os
    import subprocess
    import sys

    code = f"""
import matplotlib
matplotlib.use("svg")
import numpy as np
from ringsumo.animate import animate_npz
assert matplotlib.get_backend().lower() == "svg", ("import", matplotlib.get_backend())
t = np.arange(9) * 0.25
x = (np.arange(6)[None, :] * 40.0 + 10.0 * t[:, None]) % 240.0
np.savez({str(tmp_path / "t.npz")!r}, t_s=t, position_m=x, speed_mps=np.full_like(x, 10.0), av_index=np.array([2]),
         dt_s=0.25, ring_length_m=240.0, warmup_steps=4)
info = animate_npz({str(tmp_path / "t.npz")!r}, {str(tmp_path / "t.gif")!r}, every=4)
assert matplotlib.get_backend().lower() == "svg", ("draw", matplotlib.get_backend())
import matplotlib.pyplot as plt
assert plt.get_fignums() == [], plt.get_fignums()
print(info["frames"])
"""
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0 and p.stdout.strip() == "3", p.stderr  # states 0, 4 and the last, 8
    frames, _ = _frames(tmp_path / "t.gif")
    assert len(frames) == 3 and max(_av_patch(f)[0] for f in frames) > 40  # drawn, the AV in red
