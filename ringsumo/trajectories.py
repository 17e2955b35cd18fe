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


# -- reading observed trajectories back (ringsumo calibrate) -----------------------------------------------------
CSV_HEADER = ("vehicle_id", "time_s", "position_m", "speed_mps")


def _vehicle_order(ids) -> list:
    """Vehicle ids in index order: veh000, veh001, ... (or 0, 1, ...: numerically where every id is a number)."""
    ids = list(ids)
    try:
        return sorted(ids, key=float)
    except ValueError:
        return sorted(ids)


def _grid(field: str, times: np.ndarray, dt: float, resolution: float = 1e-6) -> np.ndarray:
    """The rows' step numbers: the times must be consecutive multiples of the scenario's step, each within
    ``resolution`` [s] of its step's time (the file's own precision: 1e-6 s for CSV and npz, half a millisecond
    for SUMO's FCD, whose times are whole milliseconds). A time off that grid fails, naming the first one, rather
    than being rounded onto it: 0.3 s read as the step at 0.25 s would be data silently reinterpreted."""
    from .errors import ConfigError

    if times.size < 2:
        raise ConfigError(field, "needs at least two time steps")
    steps = np.arange(times.size, dtype=float)
    off = np.abs(times - times[0] - steps * dt)
    bad = np.flatnonzero(off > resolution + 1e-12 * np.abs(times))
    if bad.size:
        k = int(bad[0])
        on = times[0] + k * dt
        if abs(times[k] - times[0]) < (k - 0.5) * dt or abs(times[k] - times[0]) > (k + 0.5) * dt:
            why = f"after {times[k - 1]:g} s comes {times[k]:g} s"  # a step missing or repeated
        else:
            why = f"{times[k]:.9g} s is off the step grid (the step's time is {on:.9g} s, {off[k]:.3g} s away)"
        raise ConfigError(field, f"times must be every step dt = {dt:g} s of the scenario; {why}")
    return steps


def read_observed(path, sc, net_file=None, av_index=None, t_from=None, t_to=None):
    """Observed trajectories (ringsumo.optimizer.calibration.Observed) from ``trajectories.npz`` (ringsumo's own),
    a CSV file of ``vehicle_id,time_s,position_m,speed_mps`` or SUMO FCD XML (``.xml``; positions mapped to
    ring or road coordinates through ``net_file``, the net SUMO ran on), for scenario ``sc`` (its step, vehicle
    length, ring length or road). ``av_index``: the vehicles to replay rather than fit (default: the file's
    AVs where it records them). ``t_from``, ``t_to`` [s]: the rows kept (in the file's clock). A bad file is a
    ConfigError naming the line or field."""
    from pathlib import Path

    from ringsumo.optimizer.calibration import Observed

    from .errors import ConfigError

    path = Path(path)
    field = "trajectories"
    if not path.is_file():
        raise ConfigError(field, f"{path}: no such file")
    suffix = path.suffix.lower()
    resolution = 1e-6
    if suffix == ".npz":
        t, x, v, ids, avs = _read_npz(path, sc)
    elif suffix == ".csv":
        t, x, v, ids = _read_csv(path)
        avs = ()
    elif suffix == ".xml":
        from .sumo.fcd import read_fcd

        if net_file is None:
            raise ConfigError("net", "an FCD file needs the net SUMO ran on (--net FILE.net.xml)")
        t, x, v, ids, avs = read_fcd(path, Path(net_file), sc)
        resolution = 5e-4 + 1e-9  # SUMO writes times in whole milliseconds
    else:
        raise ConfigError(field, f"{path}: must be a .npz, .csv or FCD .xml file (got {suffix or 'no suffix'})")
    keep = np.ones(t.size, dtype=bool)
    if t_from is not None:
        keep &= t >= t_from - 1e-9
    if t_to is not None:
        keep &= t <= t_to + 1e-9
    t, x, v = t[keep], x[keep], v[keep]
    _grid(field, t, sc.dt, resolution)
    if x.shape[1] != sc.n_vehicles:
        raise ConfigError(
            field, f"{path.name} holds {x.shape[1]} vehicles; the scenario has n_vehicles = {sc.n_vehicles}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
        raise ConfigError(field, f"{path.name}: positions and speeds must be finite numbers")
    if np.any(v < 0):
        r, i = np.argwhere(v < 0)[0]
        raise ConfigError(field, f"{path.name}: vehicle {ids[i]} at {t[r]:g} s has a negative speed {v[r, i]:g} m/s")
    avs = tuple(int(i) for i in (avs if av_index is None else av_index))
    for i in avs:
        if not 0 <= i < sc.n_vehicles:
            raise ConfigError("av-index", f"must be vehicle indices in [0, {sc.n_vehicles - 1}] (got {i})")
    L = sc.geo.seam(sc)
    obs = Observed.from_positions(
        x, v, sc.dt, sc.vehicle_length, L, av_index=avs, vehicle_id=tuple(str(i) for i in ids), t_s=t
    )
    g = obs.gaps()
    if np.any(g <= -sc.vehicle_length):  # a vehicle behind its follower: the order of the ids is not the ring's
        r, i = np.argwhere(g <= -sc.vehicle_length)[0]
        raise ConfigError(
            field,
            f"{path.name}: at {t[r]:g} s vehicle {ids[i]} is ahead of its leader {ids[i - 1]}: vehicles must keep "
            "their order (vehicle i follows vehicle i - 1, ids in that order)",
        )
    return obs


def _read_npz(path, sc):
    import zipfile
    import zlib

    from .errors import ConfigError

    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("t_s", "position_m", "speed_mps") if k not in z.files]
            if missing:
                raise ConfigError(
                    "trajectories", f"{path.name} has no array {missing[0]!r} (a ringsumo trajectories.npz?)"
                )
            t = np.asarray(z["t_s"], dtype=float)
            x = np.asarray(z["position_m"], dtype=float)
            v = np.asarray(z["speed_mps"], dtype=float)
            avs = tuple(int(i) for i in z["av_index"]) if "av_index" in z.files else ()
            ids = [str(i) for i in z["vehicle_id"]] if "vehicle_id" in z.files else [str(i) for i in range(x.shape[-1])]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:  # a truncated file, a bad CRC
        raise ConfigError("trajectories", f"{path.name}: cannot read it as a .npz file: {e}") from None
    if x.ndim != 2 or v.shape != x.shape or t.shape != (x.shape[0],):
        raise ConfigError(
            "trajectories", f"{path.name}: position_m and speed_mps must be (T, n) arrays and t_s (T,) (got {x.shape})"
        )
    return t, x, v, ids, avs


def _read_csv(path):
    import csv

    from .errors import ConfigError

    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError("trajectories", f"{path.name}: cannot read it: {e}") from None
    rows = csv.reader(text.splitlines())
    header = next(rows, None)
    if header is None or tuple(h.strip() for h in header) != CSV_HEADER:
        raise ConfigError("trajectories", f"{path.name}: line 1 must be the header {','.join(CSV_HEADER)}")
    data: dict = {}
    for lineno, row in enumerate(rows, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 4:
            raise ConfigError("trajectories", f"{path.name}: line {lineno}: expected 4 fields, got {len(row)}")
        vid = row[0].strip()
        vals = []
        for name, cell in zip(CSV_HEADER[1:], row[1:], strict=True):
            try:
                vals.append(float(cell))
            except ValueError:
                raise ConfigError(
                    "trajectories", f"{path.name}: line {lineno}: {name} is not a number ({cell!r})"
                ) from None
        t_k = round(vals[0], 9)
        per = data.setdefault(vid, {})
        if t_k in per:
            raise ConfigError(
                "trajectories", f"{path.name}: line {lineno}: vehicle {vid} at {vals[0]:g} s a second time"
            )
        per[t_k] = (vals[1], vals[2])
    if not data:
        raise ConfigError("trajectories", f"{path.name}: no rows after the header")
    ids = _vehicle_order(data)
    times = sorted(set().union(*[set(d) for d in data.values()]))
    x = np.empty((len(times), len(ids)))
    v = np.empty_like(x)
    for i, vid in enumerate(ids):
        per = data[vid]
        for r, t_k in enumerate(times):
            if t_k not in per:
                raise ConfigError("trajectories", f"{path.name}: vehicle {vid} has no row at {t_k:g} s")
            x[r, i], v[r, i] = per[t_k]
    return np.array(times, dtype=float), x, v, ids
