"""Figures: space-time diagrams coloured by speed (the paper's Figs. 1-3), the internal-vs-SUMO comparison with
its difference panels, speed/gap time series and the sweep figures. PNG.

Each figure has a builder returning the matplotlib Figure (``*_figure``: what the tests inspect) and a
function that builds and writes it (the name the jobs call). The typed results' ``.plot()`` (a
SimulationRecord, a ValidationResult, a StabilityResult, a sweep's table) return the figure their command
writes, built by the ``*_figure`` of this module that the command uses (:func:`run_figure`,
:func:`validation_figure`, :func:`stability_figure`, :func:`penetration_figure`). Time axes are in seconds
when the caller gives the step ``dt``; without it they fall back to steps and say so in the label.

The figures are built without pyplot (a ``matplotlib.figure.Figure`` on its own Agg canvas): importing this
module or drawing with it never changes matplotlib's backend, and pyplot's list of open figures is untouched.
A notebook shows a returned Figure inline, as the PNG :func:`save` writes (:class:`NotebookFigure`)."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .geometry import GEOMETRIES

SPEED_RANGE = (0.0, 25.0)  # colour scale [m/s], as in the paper
# figures are laid out and saved at the same resolution, so a space-time raster made at the axes' pixel size
# lands in the PNG pixel for pixel
DPI = 110
# the smallest half-span of a difference axis [m] and [m/s]: two simulators that agree to the bit give a flat
# line at 0 on a readable scale (matplotlib would autoscale a constant to an arbitrary +-0.05 with an offset);
# the exact maximum is printed in the panel's title
DIFF_FLOOR = {"position": 0.01, "speed": 0.01}


class NotebookFigure(Figure):
    """A Figure that IPython (a notebook) displays as its PNG. IPython's own display of matplotlib figures is
    set up only when pyplot loads its inline backend, which these figures never go through: without this a
    session that never imported pyplot would show a returned figure as its text repr. Where pyplot has set
    it up, IPython's display takes precedence, and shows the same figure."""

    def _repr_png_(self) -> bytes:
        buf = io.BytesIO()
        self.savefig(buf, dpi=DPI, format="png")
        return buf.getvalue()


def _subplots(*args, figsize=None, dpi=None, layout=None, **kwargs):
    """pyplot.subplots without pyplot: a Figure on its own Agg canvas, so that drawing and saving need no GUI
    and leave the caller's backend and pyplot's figure list alone (a notebook keeps its inline plots)."""
    fig = NotebookFigure(figsize=figsize, dpi=dpi, layout=layout)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*args, **kwargs)


def save(fig, path):
    """Write a figure to ``path`` as PNG (through a temporary file, so a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=DPI, format="png")
    os.replace(tmp, path)
    return path


def _time_scale(dt):
    """Seconds per step and the axis label; steps only when no dt was given (older callers)."""
    return (1.0, "time step") if dt is None else (float(dt), "time [s]")


def _times(steps, t0, dt):
    scale, _ = _time_scale(dt)
    return (np.arange(steps) + t0) * scale


def _av_label(av_idx) -> str:
    av = [int(i) for i in av_idx]
    if len(av) == 1:
        return f"AV (vehicle {av[0]})"
    return f"AVs (vehicles {', '.join(map(str, av))})" if len(av) <= 4 else f"{len(av)} AVs"


def _legend_above(ax, handles, ncol=1):
    """A legend above the axes' right end, outside the data (a space-time diagram has no empty corner)."""
    ax.legend(
        handles=handles,
        loc="lower right",
        bbox_to_anchor=(1.0, 1.0),
        ncol=ncol,
        frameon=False,
        fontsize=8,
        borderaxespad=0.1,
        handlelength=1.6,
    )


RING_LABEL = GEOMETRIES["ring"].position_label  # the default axis label (figures of a ring)


def position_label(scenario) -> str:
    return scenario.geo.position_label


def _spacetime_axes(ax, X, ring_length, av_idx, title, t0=0, dt=None, ylabel=RING_LABEL):
    """Set up the axes of a space-time diagram; returns the colour mapping (for the colour bar)."""
    scale, label = _time_scale(dt)
    steps = X.shape[0]
    ax.set_xlabel(label)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, ring_length)
    ax.set_xlim(t0 * scale, (t0 + steps - 1) * scale)
    ax.set_title(title, fontsize=10, loc="left")
    if len(av_idx):
        # the AVs are drawn into the raster image, which has no legend of its own: a proxy line stands for them
        _legend_above(ax, [Line2D([], [], color="k", lw=2.5, label=_av_label(av_idx))])
    return ScalarMappable(norm=Normalize(*SPEED_RANGE), cmap=colormaps["RdYlGn"])


def _rasterise(X, V, ring_length, av_idx, width, height, mapping):
    """The trajectories drawn into an RGBA image of the axes' own pixel size: one state per pixel column, and
    in each column the pixels a vehicle passes on its way to the next column, so every trajectory is a
    continuous line; humans coloured by speed, AVs black and thicker. An image costs the same however many
    steps there are (a line collection pays per segment: seconds for a horizon)."""
    steps, n = X.shape
    L = float(ring_length)
    width = max(2, min(width, steps))
    idx = np.linspace(0, steps - 1, width).round().astype(int)  # the state drawn in each column
    p = np.mod(X[idx], L)  # ring coordinates expected (Run.ring_x); mod keeps unwrapped ones valid
    d = np.mod(np.diff(p, axis=0, append=p[-1:]) + 0.5 * L, L) - 0.5 * L  # on to the next column
    r0, r1 = p * (height / L), (p + d) * (height / L)
    lo = np.floor(np.minimum(r0, r1)).astype(int)
    m = np.floor(np.maximum(r0, r1)).astype(int) - lo + 1  # pixels this vehicle covers in this column
    img = np.ones((height, width, 4))
    colour = mapping.to_rgba(V[idx])
    av = np.asarray(av_idx, dtype=int)
    for group, thick in ((np.setdiff1d(np.arange(n), av), (0,)), (av, (-1, 0, 1))):
        if group.size == 0:
            continue
        mm = m[:, group].ravel()
        cols = np.repeat(np.repeat(np.arange(width), group.size), mm)
        first = np.repeat(lo[:, group].ravel(), mm)
        offs = np.arange(mm.sum()) - np.repeat(np.cumsum(mm) - mm, mm)
        rgba = np.repeat(colour[:, group].reshape(-1, 4), mm, axis=0) if group is not av else (0.0, 0.0, 0.0, 1.0)
        for dr in thick:
            img[np.mod(first + offs + dr, height), cols] = rgba
    return img


def _draw_spacetime(fig, panels, ring_length, av_idx, mapping):
    """Lay the figure out, then draw each (ax, X, V) as an image of the axes' final pixel size (no resampling),
    and freeze the layout so that saving does not move the axes under the images."""
    fig.draw_without_rendering()
    for ax, X, V, *own in panels:  # (ax, X, V) or (ax, X, V, that panel's AVs)
        box = ax.get_window_extent()
        av = own[0] if own else av_idx
        img = _rasterise(X, V, ring_length, av, int(round(box.width)), int(round(box.height)), mapping)
        x0, x1 = ax.get_xlim()
        ax.imshow(img, origin="lower", aspect="auto", interpolation="nearest", extent=(x0, x1, 0, ring_length))
    fig.set_layout_engine("none")


def spacetime_figure(X, V, ring_length, av_idx=(), title="", t0=0, dt=None, ylabel=RING_LABEL):
    """Trajectories: time on x (seconds with ``dt``), ring position on y, coloured by speed 0-25 m/s; AVs as
    black lines."""
    fig, ax = _subplots(figsize=(9, 4.2), dpi=DPI, layout="constrained")
    mapping = _spacetime_axes(ax, X, ring_length, av_idx, title, t0, dt, ylabel)
    fig.colorbar(mapping, ax=ax, label="speed [m/s]")
    _draw_spacetime(fig, [(ax, X, V)], ring_length, av_idx, mapping)
    return fig


def spacetime(path, X, V, ring_length, av_idx=(), title="", t0=0, dt=None, ylabel=RING_LABEL):
    """Write :func:`spacetime_figure` to ``path`` (PNG)."""
    return save(spacetime_figure(X, V, ring_length, av_idx, title, t0, dt, ylabel), path)


def ring_difference(a, b, ring_length):
    """a - b for positions on a ring, in [-L/2, L/2): the two simulators wrap their coordinates differently."""
    L = float(ring_length)
    return np.mod(np.asarray(a, dtype=float) - b + 0.5 * L, L) - 0.5 * L


def _nice_ceil(x: float) -> float:
    """The smallest 1, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 times a power of ten that is >= x > 0: an axis end whose
    half is round too (the ticks), close enough above x that the data fill most of the axis."""
    e = 10.0 ** np.floor(np.log10(x))
    steps = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
    return float(next(m * e for m in steps if m * e >= x * (1 - 1e-12)))


def _difference_panel(ax, t, D, av_idx, what, symbol, unit, time_label):
    """SUMO minus internal for every vehicle over time: humans grey, AVs black; symmetric y-axis about 0."""
    humans = np.setdiff1d(np.arange(D.shape[1]), av_idx)
    if humans.size:
        ax.plot(t, D[:, humans], color="0.6", lw=0.5)
    for i in av_idx:
        ax.plot(t, D[:, i], color="k", lw=1.3)
    peak = float(np.max(np.abs(D))) if D.size else 0.0
    half = _nice_ceil(max(1.05 * peak, DIFF_FLOOR[what]))
    ax.set_ylim(-half, half)
    ax.set_yticks(np.linspace(-half, half, 5))  # the ends labelled: the span is read off the axis
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel(time_label)
    ax.set_ylabel(f"{symbol}, SUMO \u2212 internal [{unit}]")
    ax.set_title(f"{what} difference, max |{symbol}| = {peak:.3g} {unit}", fontsize=10, loc="left")
    handles = [Line2D([], [], color="0.6", lw=0.8, label="humans")] if humans.size else []
    if len(av_idx):
        handles.append(Line2D([], [], color="k", lw=1.3, label=_av_label(av_idx)))
    _legend_above(ax, handles, ncol=len(handles))


def spacetime_pair_figure(
    left,
    right,
    ring_length,
    av_idx=(),
    titles=("", ""),
    t0=0,
    dt=None,
    difference=True,
    ylabel=RING_LABEL,
    right_av_idx=None,
):
    """Two space-time diagrams side by side (internal simulator | SUMO), same colour scale; below them (with
    ``difference``) SUMO minus internal, position (on the ring) and speed of every vehicle over time.
    ``right_av_idx``: the right panel's AVs where they are not the left's (SUMO's own drivers jam elsewhere)."""
    right_av = av_idx if right_av_idx is None else right_av_idx
    rows = 2 if difference else 1
    fig, axes = _subplots(
        rows,
        2,
        figsize=(14, 7.4 if difference else 4.2),
        dpi=DPI,
        layout="constrained",
        squeeze=False,
        height_ratios=[1.5, 1] if difference else None,
    )
    top = axes[0]
    top[1].sharey(top[0])
    for ax, (X, _), title, av in zip(top, (left, right), titles, (av_idx, right_av), strict=True):
        mapping = _spacetime_axes(ax, X, ring_length, av, title, t0, dt, ylabel)
    top[1].set_ylabel("")
    top[1].tick_params(labelleft=False)
    fig.colorbar(mapping, ax=list(top), label="speed [m/s]", pad=0.01, aspect=25)
    if difference:
        (Xi, Vi), (Xs, Vs) = left, right
        t = _times(Xi.shape[0], t0, dt)
        label = _time_scale(dt)[1]
        av = [int(i) for i in av_idx]
        _difference_panel(axes[1, 0], t, ring_difference(Xs, Xi, ring_length), av, "position", "\u0394x", "m", label)
        _difference_panel(axes[1, 1], t, np.asarray(Vs) - np.asarray(Vi), av, "speed", "\u0394v", "m/s", label)
    panels = [(ax, X, V, av) for ax, (X, V), av in zip(top, (left, right), (av_idx, right_av), strict=True)]
    _draw_spacetime(fig, panels, ring_length, av_idx, mapping)
    return fig


def spacetime_pair(path, *args, **kwargs):
    """Write :func:`spacetime_pair_figure` (the same arguments after ``path``) to ``path`` (PNG)."""
    return save(spacetime_pair_figure(*args, **kwargs), path)


def timeseries_figure(V, G, dt, av_idx=(), title="", t0=0):
    """Speeds and gaps over time [s]: humans grey, AVs red, the ring mean black."""
    t = _times(V.shape[0], t0, dt)
    fig, (a1, a2) = _subplots(2, 1, figsize=(9, 5.5), sharex=True, dpi=DPI, layout="constrained")
    humans = np.setdiff1d(np.arange(V.shape[1]), av_idx)
    a1.plot(t, V[:, humans], color="0.75", lw=0.4)
    a2.plot(t, G[:, humans], color="0.75", lw=0.4)
    for i in av_idx:
        a1.plot(t, V[:, i], color="tab:red", lw=1.0)
        a2.plot(t, G[:, i], color="tab:red", lw=1.0)
    a1.plot(t, V.mean(axis=1), color="k", lw=1.0)
    handles = [Line2D([], [], color="0.75", lw=0.8, label="humans")] if humans.size else []
    if len(av_idx):
        handles.append(Line2D([], [], color="tab:red", lw=1.0, label=_av_label(av_idx)))
    handles.append(Line2D([], [], color="k", lw=1.0, label="ring mean"))
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("gap [m]")
    a2.set_xlabel(_time_scale(dt)[1])
    a1.set_xlim(t[0], t[-1])
    a1.set_title(title, fontsize=10, loc="left")
    _legend_above(a1, handles, ncol=len(handles))
    return fig


def timeseries(path, V, G, dt, av_idx=(), title="", t0=0):
    """Write :func:`timeseries_figure` to ``path`` (PNG)."""
    return save(timeseries_figure(V, G, dt, av_idx, title, t0), path)


# -- sweeps -----------------------------------------------------------------------------------------


def _value_text(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, dict):
        return "(" + ", ".join(f"{k}={_value_text(x)}" for k, x in sorted(v.items())) + ")"
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_value_text(x) for x in v) + ")"
    return str(v)


def overrides_label(fields: dict, keys=None) -> str:
    """A point's scenario overrides as legend text, "human.a=0.8, v_eq=12" (``keys``: which, in that order)."""
    keys = sorted(fields) if keys is None else keys
    return ", ".join(f"{k}={_value_text(fields[k])}" for k in keys if k in fields)


def varying_keys(field_sets) -> list[str]:
    """The override keys whose values differ between the given points: what tells them apart in a legend."""
    field_sets = list(field_sets)
    keys = sorted({k for f in field_sets for k in f})
    return [k for k in keys if len({json.dumps(f.get(k), sort_keys=True) for f in field_sets}) > 1]


def point_fields(row: dict) -> dict:
    """The scenario overrides of a sweep row (its grid point's fields)."""
    cfg = row["config"]
    return cfg["fields"] if "fields" in cfg else json.loads(cfg.get("scenario_key", "{}"))


def penetration_figure(rows):
    """Mean speed and flow against AV penetration, one line per controller (and grid point), with the
    no-control baseline dashed and SUMO's mean speed as open markers where a point was validated. Legends
    name a line by its controller and the overrides that differ between the lines; the overrides shared by
    every point go in the figure's title."""
    fig, (a1, a2) = _subplots(1, 2, figsize=(12, 4.4), dpi=DPI, layout="constrained")
    groups: dict[tuple, list] = {}
    fields: dict[str, dict] = {}
    for r in rows:
        sk = r["config"]["scenario_key"]
        fields[sk] = point_fields(r)
        groups.setdefault((r["controller"], sk), []).append(r)
    vary = varying_keys(fields.values())

    def suffix(sk):
        text = overrides_label(fields[sk], vary)
        return f", {text}" if text else ""

    baselines: dict[str, tuple[float, float]] = {}
    for (c, sk), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["penetration"])
        pen = [100 * r["penetration"] for r in rs]
        label = c + suffix(sk)
        (line,) = a1.plot(pen, [r["mean_speed"] for r in rs], "o-", label=label)
        a2.plot(pen, [r["flow_veh_per_h"] for r in rs], "o-", color=line.get_color())
        val = [(p, r["sumo_mean_speed"]) for p, r in zip(pen, rs, strict=True) if r.get("sumo_mean_speed") is not None]
        if val:
            a1.plot(*zip(*val, strict=True), "s", mfc="none", color=line.get_color(), ms=9, label=f"{label} (SUMO)")
        baselines.setdefault(sk, (rs[0]["baseline_mean_speed"], rs[0]["baseline_flow_veh_per_h"]))
    styles = ["--", ":", "-.", (0, (5, 1, 1, 1))]
    for j, (sk, (b, q)) in enumerate(sorted(baselines.items())):
        ls = styles[j % len(styles)]
        a1.axhline(b, ls=ls, color="k", lw=0.8, label="no control" + suffix(sk))
        a2.axhline(q, ls=ls, color="k", lw=0.8)
    for ax in (a1, a2):
        ax.set_xlabel("AV penetration [%]")
        ax.grid(True, lw=0.3)
    a1.set_ylabel("mean speed [m/s]")
    a2.set_ylabel("flow [veh/h]")
    shared = [k for k in sorted({k for f in fields.values() for k in f}) if k not in vary]
    bases = sorted({str(r["config"].get("base", "")) for r in rows} - {""})
    head = [f"base {', '.join(bases)}"] if bases else []
    if shared:
        head.append("every point: " + overrides_label(next(iter(fields.values())), shared))
    if head:
        fig.suptitle("; ".join(head), fontsize=10)
    fig.legend(loc="outside right upper", fontsize=8, frameon=False)
    return fig


def penetration_curves(path, rows):
    """Write :func:`penetration_figure` to ``path`` (PNG)."""
    return save(penetration_figure(rows), path)


def robustness_figure(M, labels, title):
    """Rows: the scenario the parameters were optimised on; columns: where they were evaluated."""
    n = len(labels)
    fig, ax = _subplots(figsize=(1.3 * n + 3.2, 1.0 * n + 2.2), dpi=DPI, layout="constrained")
    im = ax.imshow(M, cmap="RdYlGn", vmin=SPEED_RANGE[0], vmax=max(SPEED_RANGE[1] * 0.7, float(np.nanmax(M))))
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            ax.text(j, i, f"{M[i, j]:.2f}", ha="center", va="center", fontsize=8)
    tilt = max(map(len, labels), default=0) > 8  # long labels slanted, so that neighbours do not overlap
    ax.set_xticks(range(n), labels, rotation=30 if tilt else 0, ha="right" if tilt else "center", fontsize=8)
    ax.set_yticks(range(n), labels, fontsize=8)
    ax.set_xlabel("evaluated on")
    ax.set_ylabel("optimised on")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="mean speed [m/s]")
    return fig


def robustness_matrix(path, M, labels, title):
    """Write :func:`robustness_figure` to ``path`` (PNG)."""
    return save(robustness_figure(M, labels, title), path)


def gain_intervals_figure(cells, title=""):
    """The paired gain over no control in SUMO [m/s] per setting (x) and controller (colour): every seed a
    dot, the mean with its confidence interval a bar; a red cross above a cell with collisions.

    ``cells``: dicts with setting, controller, gains (one per seed), mean, lo, hi (None: no interval),
    collisions, deterministic."""
    settings = list(dict.fromkeys(c["setting"] for c in cells))
    controllers = list(dict.fromkeys(c["controller"] for c in cells))
    width = 0.8 / max(len(controllers), 1)
    fig, ax = _subplots(figsize=(max(6.0, 1.3 * len(settings) + 2), 4.2), dpi=DPI, layout="constrained")
    colours = colormaps["tab10"]
    ax.axhline(0.0, color="0.3", lw=0.8)
    top = max([max(c["gains"] or [0.0]) for c in cells] + [0.0])
    for c in cells:
        j, k = settings.index(c["setting"]), controllers.index(c["controller"])
        x = j - 0.4 + width * (k + 0.5)
        colour = colours(k % 10)
        g = np.asarray(c["gains"], dtype=float)
        if g.size:
            jitter = np.linspace(-0.25, 0.25, g.size) * width if g.size > 1 else np.zeros(1)
            ax.plot(x + jitter, g, "o", ms=3, color=colour, alpha=0.5, mec="none")
        if c["mean"] is not None:
            lo = c["lo"] if c["lo"] is not None else c["mean"]
            hi = c["hi"] if c["hi"] is not None else c["mean"]
            ax.errorbar(
                x, c["mean"], yerr=[[c["mean"] - lo], [hi - c["mean"]]], fmt="s", ms=5, color=colour, capsize=3, lw=1.4
            )
        if c["collisions"]:
            ax.plot(x, top * 1.05 + 0.05, "x", color="red", ms=8, mew=2)
    handles = [Line2D([], [], marker="s", ls="", color=colours(k % 10), label=n) for k, n in enumerate(controllers)]
    handles.append(Line2D([], [], marker="x", ls="", color="red", mew=2, label="collisions"))
    ax.legend(handles=handles, fontsize=8, frameon=False, loc="best")
    ax.set_xlim(-0.5, len(settings) - 0.5)
    ax.set_xticks(range(len(settings)))
    ax.set_xticklabels(settings, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("gain over no control in SUMO [m/s]")
    ax.set_title(title or "paired gain per seed (dots) and mean with 95 % interval (bars)", fontsize=9)
    return fig


def gain_intervals(path, cells, title=""):
    return save(gain_intervals_figure(cells, title), path)


def eigenvalues_figure(mu, least, title=""):
    """A step's eigenvalues in the complex plane with the unit circle (outside it a mode grows), and a close-up
    around the least stable one (``least``), where a ring's long waves crowd near 1."""
    mu = np.asarray(mu)
    fig, axes = _subplots(1, 2, figsize=(10, 4.6))
    t = np.linspace(0.0, 2.0 * np.pi, 721)
    for ax, zoom in zip(axes, (False, True), strict=True):
        ax.plot(np.cos(t), np.sin(t), color="0.6", lw=1, label="unit circle")
        ax.scatter(mu.real, mu.imag, s=12, color="tab:blue", label="eigenvalues of one step")
        ax.scatter([least.real], [least.imag], s=60, facecolors="none", edgecolors="red", label="least stable")
        ax.set_xlabel("Re mu")
        ax.set_ylabel("Im mu")
        if zoom:
            half = max(4.0 * abs(abs(least) - 1.0), 2.0 * abs(least.imag), 1e-4)
            ax.set_xlim(least.real - half, least.real + half)
            ax.set_ylim(-(abs(least.imag) + half), abs(least.imag) + half)  # both of a conjugate pair
            ax.set_title("close-up of the least stable mode", fontsize=9)
        else:
            ax.set_aspect("equal")
            ax.legend(loc="lower left", fontsize=8, frameon=False)
            ax.set_title("eigenvalues of one step", fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def eigenvalues(path, mu, least, title=""):
    return save(eigenvalues_figure(mu, least, title), path)


def transfer_figure(omega, gain, title=""):
    """A road's head-to-tail |G(omega)| = |V_last / V_leader| over frequency, with the line |G| = 1 above which
    the platoon amplifies the leader's oscillation."""
    fig, ax = _subplots(figsize=(7, 4))
    ax.loglog(omega, gain, color="tab:blue", label="|G|, head to tail")
    ax.axhline(1.0, color="0.4", lw=1, ls="--", label="|G| = 1")
    j = int(np.argmax(gain))
    ax.scatter([omega[j]], [gain[j]], color="red", zorder=3, label=f"max {gain[j]:.3f} at {omega[j]:.3g} rad/s")
    ax.set_xlabel("frequency omega [rad/s]")
    ax.set_ylabel("|V_last / V_leader|")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def transfer(path, omega, gain, title=""):
    return save(transfer_figure(omega, gain, title), path)


# -- calibration ------------------------------------------------------------------------------------
def calibration_figure(observed, before, after, res, title="", shown: int = 3):
    """Observed against simulated speeds and gaps over time for ``shown`` fitted vehicles (the worst fit after
    calibration first, then others spread over the ring): the data black, the start's simulation grey dashed,
    the fit's red. ``before`` / ``after``: (V, X) (T+1, n) as the loss compares them (segments restarted from
    the data)."""
    from ringsumo.optimizer.calibration import Observed

    def gaps(X):
        return Observed(X, observed.v, observed.dt, observed.vehicle_length, observed.ring_length).gaps()

    fitted = np.asarray(res.vehicles)
    worst = int(fitted[np.nanargmax(res.rmse_speed_mps[fitted])])
    picks = [worst] + [int(i) for i in fitted[np.linspace(0, fitted.size - 1, shown + 1).astype(int)] if i != worst]
    picks = list(dict.fromkeys(picks))[:shown]
    t = (observed.t_s if observed.t_s.size else np.arange(observed.steps + 1) * observed.dt) - 0.0
    G = observed.gaps()
    G0, G1 = gaps(before[1]), gaps(after[1])
    fig, axes = _subplots(2, len(picks), figsize=(4.2 * len(picks), 5.5), dpi=DPI, layout="constrained", squeeze=False)
    for c, i in enumerate(picks):
        a1, a2 = axes[0, c], axes[1, c]
        a1.plot(t, observed.v[:, i], color="k", lw=1.0)
        a1.plot(t, before[0][:, i], color="0.6", lw=0.8, ls="--")
        a1.plot(t, after[0][:, i], color="tab:red", lw=0.8)
        a2.plot(t, G[:, i], color="k", lw=1.0)
        a2.plot(t, G0[:, i], color="0.6", lw=0.8, ls="--")
        a2.plot(t, G1[:, i], color="tab:red", lw=0.8)
        a1.set_title(
            f"vehicle {i}: speed RMSE {res.rmse_speed_before_mps[i]:.3g} -> {res.rmse_speed_mps[i]:.3g} m/s",
            fontsize=9,
            loc="left",
        )
        a2.set_xlabel("time [s]")
        a1.set_xlim(t[0], t[-1])
    axes[0, 0].set_ylabel("speed [m/s]")
    axes[1, 0].set_ylabel("gap [m]")
    handles = [
        Line2D([], [], color="k", lw=1.0, label="observed"),
        Line2D([], [], color="0.6", lw=0.8, ls="--", label="scenario's drivers (start)"),
        Line2D([], [], color="tab:red", lw=0.8, label=f"calibrated ({res.mode})"),
    ]
    fig.suptitle(title, fontsize=10, x=0.01, ha="left")
    fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False, fontsize=8)
    return fig


def calibration(path, observed, before, after, res, title=""):
    """Write :func:`calibration_figure` to ``path`` (PNG)."""
    return save(calibration_figure(observed, before, after, res, title), path)


# -- the typed results' figures (.plot(), and the files their commands write) -------------------------------
RUN_FIGURES = ("spacetime", "timeseries")  # a horizon run's figures: <kind>.png
STABILITY_FIGURES = ("eigenvalues", "transfer")  # the stability figures: <kind>.png (transfer: a road only)


def _kind(kind: str, kinds: tuple[str, ...]) -> str:
    if kind not in kinds:
        raise ValueError(f"kind: {kind!r} is not one of {', '.join(kinds)}")
    return kind


def run_figure(sc, r, label: str, kind: str = "spacetime"):
    """A horizon run's figure (``r`` a ringsumo.ring.Run of scenario ``sc``, ``label`` its controller's words):
    ``kind`` "spacetime" (:func:`spacetime_figure`) or "timeseries" (:func:`timeseries_figure`)."""
    title = f"{sc.name}: {label} (mean speed {r.v.mean():.2f} m/s)"
    if _kind(kind, RUN_FIGURES) == "spacetime":
        return spacetime_figure(r.ring_x, r.v, sc.length, r.av_idx, title, dt=sc.dt, ylabel=position_label(sc))
    return timeseries_figure(r.v, r.gaps, sc.dt, list(r.av_idx), title)


def validation_figure(res):
    """A validation's horizon in both simulators (:func:`spacetime_pair_figure`, with the difference panels),
    from the trajectories a ringsumo.sumo.validate.ValidationResult holds."""
    traj = res.trajectories
    if traj is None:
        raise ValueError(
            "trajectories: this ValidationResult holds none (SUMO failed first, or it was read back from "
            "results.json); run ringsumo.validate for its figure"
        )
    (Xi, Vi, _), (Xs, Vs, _) = traj.internal, traj.sumo
    w = traj.warmup_steps
    return spacetime_pair_figure(
        (Xi[w:], Vi[w:]),
        (Xs[w:], Vs[w:]),
        traj.ring_length,
        traj.av_idx,
        (
            f"internal ({res.flavour}): {res.internal['mean_speed']:.2f} m/s",
            f"SUMO {res.sumo_version}: {res.sumo['mean_speed']:.2f} m/s",
        ),
        t0=w,
        dt=traj.dt,
        ylabel=traj.position_label,
        right_av_idx=traj.sumo_av_idx,
    )


def stability_figure(r, kind: str = "eigenvalues"):
    """A ringsumo.linear_stability.StabilityResult's figure: ``kind`` "eigenvalues" (:func:`eigenvalues_figure`)
    or, on a road, "transfer" (:func:`transfer_figure`)."""
    label = f"{r.scenario}, {r.controller}: {r.flavour}, dt {r.dt:g} s"
    if _kind(kind, STABILITY_FIGURES) == "eigenvalues":
        return eigenvalues_figure(r.eigenvalues, r.least_stable_eigenvalue, label)
    if r.transfer is None:
        raise ValueError(f"kind: 'transfer' is a road's head-to-tail gain; {r.scenario} is a {r.geometry}")
    return transfer_figure(r.transfer.omega_rad_per_s, r.transfer.gain, label)
