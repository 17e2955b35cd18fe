"""Figures: space-time diagrams coloured by speed (the paper's Figs. 1-3) and speed/gap time series. PNG."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

SPEED_RANGE = (0.0, 25.0)  # colour scale [m/s], as in the paper


def _save(fig, path):
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def _segments(t, pos, ring_length):
    """Line segments of one trajectory on the ring, cut where it wraps from L back to 0."""
    seg = np.stack([np.stack([t[:-1], pos[:-1]], -1), np.stack([t[1:], pos[1:]], -1)], 1)
    keep = np.abs(np.diff(pos)) < 0.5 * ring_length
    return seg[keep], keep


def _spacetime_axes(ax, X, V, ring_length, av_idx, title, t0=0, stride=None):
    steps = X.shape[0]
    # about 700 samples a trajectory: finer than the figure's pixels, and a LineCollection's cost is per segment
    stride = stride or max(1, steps // 700)
    t = np.arange(0, steps, stride)
    pos = np.mod(X[t], ring_length)  # ring coordinates expected (Run.ring_x); mod keeps unwrapped ones valid
    segs, cols = [], []
    for i in range(X.shape[1]):
        sg, keep = _segments(t + t0, pos[:, i], ring_length)
        segs.append(sg)
        cols.append(0.5 * (V[t[:-1], i] + V[t[1:], i])[keep])
    lc = LineCollection(np.concatenate(segs), array=np.concatenate(cols), cmap="RdYlGn", linewidths=0.8,
                        norm=plt.Normalize(*SPEED_RANGE), rasterized=True)
    ax.add_collection(lc)
    for i in av_idx:
        sg, _ = _segments(t + t0, pos[:, i], ring_length)
        ax.add_collection(LineCollection(sg, colors="k", linewidths=1.6))
    ax.set_xlabel("timestep")
    ax.set_ylabel("position on ring [m]")
    ax.set_ylim(0, ring_length)
    ax.set_xlim(t0, t0 + steps - 1)
    ax.set_title(title, fontsize=10)
    return lc


def spacetime(path, X, V, ring_length, av_idx=(), title="", t0=0):
    """Trajectories: timestep on x, ring position on y, coloured by speed 0-25 m/s; AVs as black lines."""
    fig, ax = plt.subplots(figsize=(9, 4.2))
    sc = _spacetime_axes(ax, X, V, ring_length, av_idx, title, t0)
    fig.colorbar(sc, ax=ax, label="speed [m/s]")
    fig.tight_layout()
    return _save(fig, path)


def spacetime_pair(path, left, right, ring_length, av_idx=(), titles=("", ""), t0=0):
    """Two space-time diagrams side by side (internal simulator | SUMO), same colour scale."""
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.2), sharey=True)
    for ax, (X, V), title in zip(axes, (left, right), titles):
        sc = _spacetime_axes(ax, X, V, ring_length, av_idx, title, t0)
    fig.colorbar(sc, ax=axes, label="speed [m/s]")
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
    groups = {}
    for r in rows:
        key = (r["controller"], r["config"]["scenario_key"])
        groups.setdefault(key, []).append(r)
    baselines = {}
    for (c, sk), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["penetration"])
        pen = [100 * r["penetration"] for r in rs]
        label = c if sk == "{}" else f"{c} {sk}"
        line, = a1.plot(pen, [r["mean_speed"] for r in rs], "o-", label=label)
        a2.plot(pen, [r["flow_veh_per_h"] for r in rs], "o-", color=line.get_color(), label=label)
        val = [(p, r["sumo_mean_speed"]) for p, r in zip(pen, rs) if r.get("sumo_mean_speed") is not None]
        if val:
            a1.plot(*zip(*val), "s", mfc="none", color=line.get_color(), ms=9, label=f"{label} (SUMO)")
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
