"""An animated GIF of the ring from a run's trajectories (``trajectories.npz``, ringsumo.trajectories): the cars
as dots on a circle coloured by speed, the AV(s) bigger, red and outlined, the simulation time in the middle.

Small enough for a README: at most MAX_FRAMES frames of a few hundred pixels, one shared palette. A full
sumo-twin horizon (1,250 s) and a validate run with its warm-up (7,500 s) both come out a few hundred kB.
"""

from __future__ import annotations

import math
import os
from io import BytesIO
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .io import new_temp_file

TRAJECTORY_KEYS = ("t_s", "position_m", "speed_mps", "av_index", "dt_s", "ring_length_m", "warmup_steps")
SPEED_RANGE = (0.0, 25.0)  # colour scale [m/s]: the figures' (ringsumo.plots)
# viridis, not the figures' RdYlGn: its slow end is the red the AVs are drawn in (and sumo-gui shows them in)
CMAP = "viridis"
AV_RGB = (220, 30, 30)  # ringsumo.sumo.runner.AV_COLOR, so the GIF and sumo-gui agree
MIN_FRAME_SECONDS = 2.0  # [s] of simulated time between frames, at least
MAX_FRAMES = 300  # a longer run is sampled more sparsely: its GIF stays a few hundred kB
DEFAULT_FPS = 20  # 50 ms a frame: a GIF holds delays in hundredths of a second, 1000/15 ms it cannot
DEFAULT_DPI = 80
FIGSIZE = (5.0, 5.6)  # [in]: 400 x 448 pixels at 80 dpi


def load_trajectories(path) -> dict:
    """The arrays of a trajectories.npz, checked for what the animation needs (one-line ConfigError)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise ConfigError("run", f"cannot read trajectories from {path}: {str(e).splitlines()[0]}") from None
    missing = [k for k in TRAJECTORY_KEYS if k not in data]
    if missing:
        raise ConfigError("run", f"{path} is not a ringsumo trajectories file (no {', '.join(missing)})")
    x, v = data["position_m"], data["speed_mps"]
    if x.ndim != 2 or x.shape != v.shape or x.shape[0] != data["t_s"].shape[0] or x.shape[0] < 2:
        raise ConfigError("run", f"{path}: position_m, speed_mps and t_s do not hold the same two or more states")
    return data


def default_every(states: int, dt: float) -> int:
    """Steps between frames: every MIN_FRAME_SECONDS of simulated time, sparser if that made over MAX_FRAMES."""
    return max(1, int(round(MIN_FRAME_SECONDS / dt)), math.ceil((states - 1) / (MAX_FRAMES - 1)))


def frame_indices(states: int, every: int) -> np.ndarray:
    """The recorded states drawn: every ``every``-th, from the first; the last one too, so the GIF ends where
    the run does."""
    idx = np.arange(0, states, every)
    return idx if idx[-1] == states - 1 else np.append(idx, states - 1)


def _palette_writer(fps: int):
    """matplotlib's Pillow writer, keeping each frame as a paletted image of one palette (taken from the first
    frame, whose colour bar holds every speed colour): a third of the memory of RGB frames, no flicker from
    per-frame palettes, and a smaller GIF."""
    from matplotlib.animation import PillowWriter
    from PIL import Image

    class PaletteWriter(PillowWriter):
        _frames: list  # PillowWriter's own list of frames, made by its setup()
        palette: Image.Image | None = None

        def grab_frame(self, **savefig_kwargs):
            buf = BytesIO()
            self.fig.savefig(buf, **{**savefig_kwargs, "format": "rgba", "dpi": self.dpi})
            im = Image.frombuffer("RGBA", self.frame_size, buf.getvalue(), "raw", "RGBA", 0, 1).convert("RGB")
            if self.palette is None:
                self.palette = im.quantize(colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            self._frames.append(im.quantize(palette=self.palette, dither=Image.Dither.NONE))

    return PaletteWriter(fps=fps)


def _figure(data: dict, title: str | None):
    # a Figure on its own Agg canvas, not pyplot's: drawing a GIF leaves the caller's backend (a notebook's
    # inline one) and pyplot's list of figures as they were, as ringsumo.plots does
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    n = data["position_m"].shape[1]
    av = np.asarray(data["av_index"], dtype=int)
    L = float(data["ring_length_m"])
    fig = Figure(figsize=FIGSIZE, dpi=DEFAULT_DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.16, 0.96, 0.74))
    ax.set_aspect("equal")
    ax.set_xlim(-1.25, 1.25)
    ax.set_ylim(-1.25, 1.25)
    ax.axis("off")
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), color="0.85", lw=6, zorder=0)  # the road
    norm = Normalize(*SPEED_RANGE)
    cmap = colormaps[CMAP]
    humans = np.setdiff1d(np.arange(n), av)
    dots = ax.scatter(
        np.zeros(humans.size),
        np.zeros(humans.size),
        c=np.zeros(humans.size),
        s=36,
        cmap=cmap,
        norm=norm,
        edgecolors="none",
        zorder=2,
    )
    red = tuple(c / 255 for c in AV_RGB)
    avs = ax.scatter(
        np.zeros(av.size), np.zeros(av.size), s=150, color=red, edgecolors="black", linewidths=1.6, zorder=3
    )
    clock = ax.text(0, 0.12, "", ha="center", va="center", fontsize=15, family="monospace")
    phase = ax.text(0, -0.12, "", ha="center", va="center", fontsize=9, color="0.3")
    label = f"AV (vehicle {av[0]})" if av.size == 1 else f"{av.size} AVs"
    handles = [
        Line2D([], [], ls="", marker="o", ms=11, mfc=red, mec="black", mew=1.6, label=label),
        Line2D([], [], ls="", marker="o", ms=6, mfc=cmap(0.6), mec="none", label="human drivers"),
    ]
    if av.size:
        ax.legend(handles=handles, loc="upper right", fontsize=8, frameon=False, bbox_to_anchor=(1.0, 1.08))
    cax = fig.add_axes((0.15, 0.09, 0.7, 0.025))
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax, orientation="horizontal")
    cax.set_xlabel("speed [m/s]", fontsize=9, labelpad=1)
    cax.tick_params(labelsize=8)
    fig.text(0.5, 0.965, title or f"ring of {n} vehicles, {L:.0f} m", ha="center", va="center", fontsize=11)

    def draw(i: int):
        x = data["position_m"][i]
        v = data["speed_mps"][i]
        ang = 2 * np.pi * np.mod(x, L) / L  # counter-clockwise from the ring's origin, as in SUMO's net
        xy = np.column_stack([np.cos(ang), np.sin(ang)])
        dots.set_offsets(xy[humans])
        dots.set_array(v[humans])
        avs.set_offsets(xy[av] if av.size else np.zeros((0, 2)))
        t = float(data["t_s"][i])
        clock.set_text(f"t = {t:7.1f} s")
        step = int(round(t / float(data["dt_s"])))
        if not av.size:
            text = ""
        elif step < int(data["warmup_steps"]):
            text = "warm-up: the AV drives as a human"
        else:
            text = "the AV under its controller"
        phase.set_text(f"{text}\nmean speed {v.mean():5.2f} m/s".lstrip("\n"))

    return fig, draw


def animate_npz(
    npz_path,
    gif_path,
    fps: int = DEFAULT_FPS,
    every: int | None = None,
    dpi: int = DEFAULT_DPI,
    title: str | None = None,
) -> dict:
    """Write the GIF of a trajectories.npz to ``gif_path``; returns {"path", "frames", "every", "bytes",
    "seconds_per_frame"}.

    ``every``: recorded steps between frames (default :func:`default_every`: a frame every 2 s of simulated
    time, at most MAX_FRAMES). The GIF is written to a temporary file next to ``gif_path`` and linked into
    place: an existing file is never overwritten (ConfigError), nothing partial is left on failure or interrupt.
    """
    gif_path = Path(gif_path)
    if gif_path.exists():
        raise ConfigError("out", f"{gif_path} exists; choose a new file name (or remove it)")
    if gif_path.suffix.lower() != ".gif":
        raise ConfigError("out", f"must name a .gif file (got {gif_path.name})")
    for name, value, low in (("fps", fps, 1), ("every", every, 1), ("dpi", dpi, 20)):
        if value is not None and (not isinstance(value, (int, np.integer)) or value < low):
            raise ConfigError(name, f"must be an integer >= {low} (got {value!r})")
    if not gif_path.parent.is_dir():
        raise ConfigError("out", f"{gif_path.parent} is not a directory")
    data = load_trajectories(npz_path)
    states = data["position_m"].shape[0]
    every = every or default_every(states, float(data["dt_s"]))
    idx = frame_indices(states, every)

    fig, draw = _figure(data, title)
    writer = _palette_writer(fps)
    fd, tmp = new_temp_file(gif_path.parent, prefix=f".{gif_path.name}.", suffix=".tmp.gif")
    os.close(fd)
    try:
        with writer.saving(fig, tmp, dpi):
            for i in idx:
                draw(int(i))
                writer.grab_frame()
        try:
            os.link(tmp, gif_path)  # unlike a rename, fails if the name was taken meanwhile
        except FileExistsError:
            raise ConfigError("out", f"{gif_path} appeared while the GIF was made; not overwritten") from None
        except OSError:  # a file system without hard links: a rename, after the check above
            os.replace(tmp, gif_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return {
        "path": str(gif_path),
        "frames": int(idx.size),
        "every": int(every),
        "seconds_per_frame": every * float(data["dt_s"]),
        "bytes": gif_path.stat().st_size,
    }
