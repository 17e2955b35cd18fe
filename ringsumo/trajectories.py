"""Recorded trajectories as arrays a Python user loads with ``numpy.load`` (``trajectories.npz``).

Keys (docs/results.md lists them too), T + 1 recorded states of n vehicles:

- ``t_s`` (T+1,): simulation time of each state [s], 0 at the start of the warm-up;
- ``position_m`` (T+1, n): distance along the ring from the ring's origin, unwrapped (it keeps growing over
  the laps, so a vehicle's speed is its derivative) [m];
- ``speed_mps`` (T+1, n) [m/s];
- ``gap_m`` (T+1, n): bumper-to-bumper gap to the vehicle ahead [m];
- ``av_index`` (k,): the AVs' vehicle indices (columns);
- ``vehicle_id`` (n,): the vehicles' ids in SUMO's files (``veh000``...);
- ``dt_s``, ``ring_length_m``, ``warmup_steps``: the step, the ring length and how many of the recorded steps
  are warm-up (the rows before it, if the run recorded them).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .io import new_temp_file


def unwrap(ring_x, ring_length: float) -> np.ndarray:
    """Positions in [0, L) as distance travelled: vehicles only move forward, by less than a lap per step."""
    ring_x = np.asarray(ring_x, dtype=float)
    steps = np.mod(np.diff(ring_x, axis=0), ring_length)
    return np.concatenate([ring_x[:1], ring_x[:1] + np.cumsum(steps, axis=0)])


def vehicle_ids(n: int) -> np.ndarray:
    from .sumo.netgen import vehicle_id  # the naming of SUMO's files, without starting SUMO

    return np.array([vehicle_id(i) for i in range(n)])


def write_npz(path, ring_x, v, gaps, av_idx, dt: float, ring_length: float, first_step: int, warmup_steps: int):
    """``trajectories.npz`` of states recorded from step ``first_step`` on (ring coordinates in [0, L))."""
    path = Path(path)
    v = np.asarray(v, dtype=float)
    arrays = {
        "t_s": (first_step + np.arange(v.shape[0])) * dt,
        "position_m": unwrap(ring_x, ring_length),
        "speed_mps": v,
        "gap_m": np.asarray(gaps, dtype=float),
        "av_index": np.asarray(av_idx, dtype=np.int64),
        "vehicle_id": vehicle_ids(v.shape[1]),
        "dt_s": np.float64(dt),
        "ring_length_m": np.float64(ring_length),
        "warmup_steps": np.int64(warmup_steps),
    }
    fd, tmp = new_temp_file(path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
