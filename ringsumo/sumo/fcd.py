"""Floating car data (FCD) XML: SUMO's own ``--fcd-output`` for the SUMO run, and the internal run written in the
same format, so that both open with ``sumolib.xml.parse_fast``, any strict XML parser and SUMO's tools
(traceExporter, plotXMLAttributes).

The internal run is placed on the lanes of the scenario's generated net, as SUMO places a vehicle:

- ``x``, ``y``: the front bumper, at lane position ``pos`` along the lane's shape (scaled by the shape's length
  over the lane's length, SUMO's geometry factor);
- ``angle``: the direction from the back bumper to the front bumper, in SUMO's navigation degrees (0 north,
  clockwise), as MSVehicle::computeAngle does;
- ``pos``, ``lane``, ``speed``, ``type``, ``slope`` (0: the ring is flat).

Both files are written every ``period`` seconds with ``PRECISION`` decimals (SUMO's ``--precision``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..io import atomic_write_text
from ..lanes import ring_to_lanes
from ..scenario import Scenario
from . import netgen, vtypes

PRECISION = 4  # decimals of positions, speeds and angles in both files (SUMO's default is 2)
DEFAULT_PERIOD = 1.0  # [s] between written states: a full validate run is 7,500 states of 41 vehicles


def period_steps(sc: Scenario, period: float) -> int:
    """The period as a whole number of steps (SUMO writes at multiples of it)."""
    k = round(period / sc.dt)
    if not (period > 0 and k >= 1 and abs(k * sc.dt - period) <= 1e-9 * max(1.0, period)):
        raise ConfigError("fcd-period", f"must be a positive multiple of the step dt = {sc.dt:g} s (got {period:g})")
    return int(k)


# the characters XML 1.0 forbids everywhere (control characters but tab and newlines, surrogates, U+FFFE/F)
_NOT_XML = re.compile("[^\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_comment(text: str) -> str:
    """``text`` as an XML comment. XML forbids "--" inside a comment and a "-" before its closing "-->": such a
    file is not well-formed, and strict parsers (ElementTree, sumolib.xml.parse) reject it. A scenario's name is
    the user's text (any TOML string), so dashes are broken up and forbidden characters replaced rather than
    trusted to be absent."""
    text = _NOT_XML.sub("?", text)
    while "--" in text:
        text = text.replace("--", "- -")
    return f"<!-- {text.rstrip('-')} -->"


def sumo_options(path: Path, period: float) -> list[str]:
    return ["--fcd-output", str(path), "--device.fcd.period", repr(float(period)), "--precision", str(PRECISION)]


def _lane_shapes(net_file: Path, n_edges: int):
    """Each lane's shape as (cumulative length, x, y) arrays, and its geometry factor (shape length / length)."""
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    out = []
    for j in range(n_edges):
        lane = net.getLane(f"{netgen.edge_id(j)}_0")
        xy = np.asarray(lane.getShape(), dtype=float)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        out.append((s, xy[:, 0], xy[:, 1], s[-1] / lane.getLength()))
    return out


def _place(shapes, j, pos):
    """x, y of lane positions ``pos`` on lanes ``j`` (arrays of one shape)."""
    x = np.empty_like(pos)
    y = np.empty_like(pos)
    for lane, (s, sx, sy, factor) in enumerate(shapes):
        m = j == lane
        x[m] = np.interp(pos[m] * factor, s, sx)
        y[m] = np.interp(pos[m] * factor, s, sy)
    return x, y


def write_internal(path, sc: Scenario, net_file: Path, ring_x, v, av_idx=(), period: float = DEFAULT_PERIOD):
    """The internal run (ring coordinates ``ring_x`` and speeds ``v``, one row a step from time 0) as FCD XML.

    ``av_idx``: the AVs, which SUMO lists under a type of their own from the horizon on (``human@veh009``):
    the coupling sets their maximum speed then, and SUMO gives a vehicle whose type attribute changes a private
    copy of its type. Written the same here, the two files compare line for line."""
    k = period_steps(sc, period)
    shapes = _lane_shapes(Path(net_file), sc.sumo_lanes)
    rows = np.arange(0, np.shape(v)[0], k)
    X = np.asarray(ring_x, dtype=float)[rows]
    V = np.asarray(v, dtype=float)[rows]
    j, pos = ring_to_lanes(X, sc.length, sc.sumo_lanes)
    fx, fy = _place(shapes, j, pos)
    jb, posb = ring_to_lanes(X - sc.vehicle_length, sc.length, sc.sumo_lanes)
    bx, by = _place(shapes, jb, posb)
    angle = np.mod(90.0 - np.degrees(np.arctan2(fy - by, fx - bx)), 360.0)
    ids = [netgen.vehicle_id(i) for i in range(sc.n_vehicles)]
    types = [vtypes.vtype_id(sc, i) for i in range(sc.n_vehicles)]
    lanes = [f"{netgen.edge_id(e)}_0" for e in range(sc.sumo_lanes)]
    p = PRECISION
    pt = min(PRECISION, 3)  # SUMO's times are whole milliseconds: it writes at most three decimals
    V = V + 0.0  # -0.0 (a stopped car) prints as 0 in SUMO's files
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        xml_comment(
            f"ringsumo internal simulator, flavour {sc.flavour}, scenario {sc.name}: the format of SUMO's FCD output"
        ),
        '<fcd-export xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/fcd_file.xsd">',
    ]
    own_type = [f"{types[i]}@{ids[i]}" for i in range(sc.n_vehicles)]
    avs = set(int(i) for i in av_idx)
    for r, step in enumerate(rows):
        lines.append(f'    <timestep time="{step * sc.dt:.{pt}f}">')
        horizon = step > sc.warmup_steps  # the state written after the first controlled step
        for i in range(sc.n_vehicles):
            type_i = own_type[i] if horizon and i in avs else types[i]
            lines.append(
                f'        <vehicle id="{ids[i]}" x="{fx[r, i]:.{p}f}" y="{fy[r, i]:.{p}f}" angle="{angle[r, i]:.{p}f}" '
                f'type="{type_i}" speed="{V[r, i]:.{p}f}" pos="{pos[r, i]:.{p}f}" lane="{lanes[j[r, i]]}" '
                'slope="0.0000"/>'
            )
        lines.append("    </timestep>")
    lines.append("</fcd-export>")
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_fcd(path: Path, net_file: Path, sc: Scenario):
    """SUMO FCD XML back to (times (T,), ring or road positions (T, n), speeds (T, n), vehicle ids, AV indices):
    a vehicle's front-bumper ``pos`` on lane ``lane`` plus the length of the edges before it (read from
    ``net_file``, the net SUMO ran on; on a ring edge j starts where edge j - 1 ends). AVs are the vehicles
    whose type SUMO lists as a private copy (``TYPE@ID``, see :func:`write_internal`). A bad file is a
    ConfigError naming the line and the attribute."""
    import xml.etree.ElementTree as ET

    import sumolib

    field = "trajectories"
    try:
        net = sumolib.net.readNet(str(net_file))
    except Exception as e:  # sumolib raises what its SAX parser raises
        raise ConfigError("net", f"{net_file}: cannot read it as a SUMO net: {e}") from None
    offset: dict[str, float] = {}
    start = 0.0
    for j in range(sc.sumo_lanes):
        edge = netgen.edge_id(j)
        if not net.hasEdge(edge):
            raise ConfigError("net", f"{net_file} has no edge {edge!r}: not the net of this scenario")
        offset[edge] = start
        start += net.getEdge(edge).getLength()
    times: list[float] = []
    rows: list[dict] = []
    avs: set[str] = set()
    try:
        parser: Any = ET.XMLPullParser(events=("start",))  # (typeshed types its events for every event kind)
        with open(path, "rb") as f:
            for lineno, line in enumerate(f, start=1):
                parser.feed(line)
                for _, el in parser.read_events():
                    if el.tag == "timestep":
                        times.append(_number(el, "time", path, lineno))
                        rows.append({})
                    elif el.tag == "vehicle":
                        if not rows:
                            raise ConfigError(field, f"{path.name}: line {lineno}: a vehicle outside a timestep")
                        vid = el.get("id")
                        lane = el.get("lane") or ""
                        edge = lane.rsplit("_", 1)[0]
                        if vid is None or edge not in offset:
                            raise ConfigError(
                                field,
                                f"{path.name}: line {lineno}: vehicle without an id or a lane of the net ({lane!r})",
                            )
                        pos = _number(el, "pos", path, lineno)
                        rows[-1][vid] = (offset[edge] + pos, _number(el, "speed", path, lineno))
                        if "@" in (el.get("type") or ""):
                            avs.add(vid)
                    el.clear()
        parser.close()
    except ET.ParseError as e:
        raise ConfigError(field, f"{path.name}: not well-formed XML: {e}") from None
    if not rows:
        raise ConfigError(field, f"{path.name}: no timestep (a SUMO FCD file?)")
    ids = sorted(rows[0])
    for t, r in zip(times, rows, strict=True):
        if sorted(r) != ids:
            missing = sorted(set(ids) ^ set(r))[0]
            raise ConfigError(field, f"{path.name}: at time {t:g} s vehicle {missing} is missing or new")
    x = np.array([[r[i][0] for i in ids] for r in rows])
    v = np.array([[r[i][1] for i in ids] for r in rows])
    return np.array(times), x, v, ids, tuple(k for k, i in enumerate(ids) if i in avs)


def _number(el, name: str, path: Path, lineno: int) -> float:
    text: Any = el.get(name)
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ConfigError(
            "trajectories", f"{path.name}: line {lineno}: {el.tag} {name}={text!r} is not a number"
        ) from None
