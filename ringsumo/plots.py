"""Figures: space-time diagrams coloured by speed (the paper's Figs. 1-3) and speed/gap time series. PNG."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

SPEED_RANGE = (0.0, 25.0)  # colour scale [m/s], as in the paper


def _save(fig, path):
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def _spacetime_axes(ax, X, V, ring_length, av_idx, title, t0=0):
    """Set up the axes of a space-time diagram; returns the colour mapping (for the colour bar)."""
    steps = X.shape[0]
    ax.set_xlabel("timestep")
    ax.set_ylabel("position on ring [m]")
    ax.set_ylim(0, ring_length)
    ax.set_xlim(t0, t0 + steps - 1)
    ax.set_title(title, fontsize=10)
    return plt.cm.ScalarMappable(norm=plt.Normalize(*SPEED_RANGE), cmap=plt.get_cmap("RdYlGn"))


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


def _draw_spacetime(fig, ax, X, V, ring_length, av_idx, mapping, t0=0):
    """Draw the image once the figure's layout is final, at the axes' pixel size (no resampling)."""
    box = ax.get_window_extent()
    img = _rasterise(X, V, ring_length, av_idx, int(round(box.width)), int(round(box.height)), mapping)
    ax.imshow(
        img, origin="lower", aspect="auto", interpolation="nearest", extent=(t0, t0 + X.shape[0] - 1, 0, ring_length)
    )


def spacetime(path, X, V, ring_length, av_idx=(), title="", t0=0):
    """Trajectories: timestep on x, ring position on y, coloured by speed 0-25 m/s; AVs as black lines."""
    fig, ax = plt.subplots(figsize=(9, 4.2))
    mapping = _spacetime_axes(ax, X, V, ring_length, av_idx, title, t0)
    fig.colorbar(mapping, ax=ax, label="speed [m/s]")
    fig.tight_layout()
    _draw_spacetime(fig, ax, X, V, ring_length, av_idx, mapping, t0)
    return _save(fig, path)


def spacetime_pair(path, left, right, ring_length, av_idx=(), titles=("", ""), t0=0):
    """Two space-time diagrams side by side (internal simulator | SUMO), same colour scale."""
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.2), sharey=True)
    for ax, (X, V), title in zip(axes, (left, right), titles, strict=True):
        mapping = _spacetime_axes(ax, X, V, ring_length, av_idx, title, t0)
    fig.colorbar(mapping, ax=axes, label="speed [m/s]")
    for ax, (X, V) in zip(axes, (left, right), strict=True):
        _draw_spacetime(fig, ax, X, V, ring_length, av_idx, mapping, t0)
    return _save(fig, path)


def timeseries(path, V, G, dt, av_idx=(), title="", t0=0):
    """Speeds and gaps over time: humans grey, AVs red, the ring mean black."""
    t = (np.arange(V.shape[0]) + t0) * dt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    humans = np.setdiff1d(np.arange(V.shape[1]), av_idx)
    a1.plot(t, V[:, humans], color="0.75", lw=0.4)
    a2.plot(t, G[:, humans], color="0.75", lw=0.4)
    for i in av_idx:
        a1.plot(t, V[:, i], color="tab:red", lw=1.0, label="AV" if i == av_idx[0] else None)
        a2.plot(t, G[:, i], color="tab:red", lw=1.0)
    a1.plot(t, V.mean(axis=1), color="k", lw=1.0, label="ring mean")
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("gap [m]")
    a2.set_xlabel("time [s]")
    if len(av_idx):
        a1.legend(loc="lower right", fontsize=8)
    a1.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def penetration_curves(path, rows):
    """Mean speed and flow against AV penetration, one line per controller (and grid point), with the
    no-control baseline dashed and SUMO's mean speed as open markers where a point was validated."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.2))
    groups: dict[tuple, list] = {}
    for r in rows:
        key = (r["controller"], r["config"]["scenario_key"])
        groups.setdefault(key, []).append(r)
    baselines: dict[str, tuple[float, float]] = {}
    for (c, sk), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["penetration"])
        pen = [100 * r["penetration"] for r in rs]
        label = c if sk == "{}" else f"{c} {sk}"
        (line,) = a1.plot(pen, [r["mean_speed"] for r in rs], "o-", label=label)
        a2.plot(pen, [r["flow_veh_per_h"] for r in rs], "o-", color=line.get_color(), label=label)
        val = [(p, r["sumo_mean_speed"]) for p, r in zip(pen, rs, strict=True) if r.get("sumo_mean_speed") is not None]
        if val:
            a1.plot(*zip(*val, strict=True), "s", mfc="none", color=line.get_color(), ms=9, label=f"{label} (SUMO)")
        baselines.setdefault(sk, (rs[0]["baseline_mean_speed"], rs[0]["baseline_flow_veh_per_h"]))
    for sk, (b, q) in baselines.items():
        a1.axhline(b, ls="--", color="k", lw=0.8, label="no control" + ("" if sk == "{}" else f" {sk}"))
        a2.axhline(q, ls="--", color="k", lw=0.8)
    a1.set_xlabel("AV penetration [%]")
    a2.set_xlabel("AV penetration [%]")
    a1.set_ylabel("mean speed [m/s]")
    a2.set_ylabel("flow [veh/h]")
    a1.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def robustness_matrix(path, M, labels, title):
    """Rows: the scenario the parameters were optimised on; columns: where they were evaluated."""
    fig, ax = plt.subplots(figsize=(1.4 * len(labels) + 3, 1.1 * len(labels) + 2))
    im = ax.imshow(M, cmap="RdYlGn", vmin=SPEED_RANGE[0], vmax=max(SPEED_RANGE[1] * 0.7, float(np.nanmax(M))))
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            ax.text(j, i, f"{M[i, j]:.2f}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_xlabel("evaluated on")
    ax.set_ylabel("optimised on")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    return _save(fig, path)
