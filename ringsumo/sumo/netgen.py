"""SUMO files for a scenario: nodes/edges XML -> netconvert -> .net.xml, routes with the vTypes, .sumocfg.

The ring is `sumo_edges` circular arcs with explicit ``length`` attributes, built without internal junction lanes,
so that one lap a vehicle drives is exactly L. Routes repeat the ring so vehicles circulate for the whole run.
A road (geometry = "road") is one straight edge of the road's length, the platoon inserted on it in order.
Everything here is deterministic: the committed files in sumo_nets/ can be checked for staleness.
"""

from __future__ import annotations

import math
import os
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from ..dynamics import get_flavour
from ..errors import SimulationError
from ..lanes import ring_to_lanes
from ..ring import initial_ring_state
from ..scenario import Scenario
from ..sumo_settings import SL2015_LATERAL_RESOLUTION
from . import vtypes

NET_NAME = "ring"


def sumo_home() -> Path:
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError as e:  # pragma: no cover - depends on the install
        raise SimulationError("SUMO is not installed: pip install eclipse-sumo libsumo sumolib") from e
    return Path(sumo.SUMO_HOME)


def binary(name: str) -> str:
    path = sumo_home() / "bin" / name
    if not path.exists():
        raise SimulationError(f"SUMO binary {name} not found in {path.parent}; reinstall eclipse-sumo")
    return str(path)


def edge_id(j: int) -> str:
    return f"e{j}"


def _fmt(x: float) -> str:
    return repr(float(x))


def road_nodes_xml(L: float) -> str:
    rows = [
        '    <node id="n0" x="0.0" y="0.0" type="priority"/>',
        f'    <node id="n1" x="{L:.6f}" y="0.0" type="priority"/>',
    ]
    return "<nodes>\n" + "\n".join(rows) + "\n</nodes>\n"


def road_edges_xml(L: float, lane_speed: float) -> str:
    return (
        f'<edges>\n    <edge id="{edge_id(0)}" from="n0" to="n1" numLanes="1" speed="{_fmt(lane_speed)}" '
        f'length="{_fmt(L)}"/>\n</edges>\n'
    )


def nodes_xml(L: float, n_edges: int) -> str:
    R = L / (2 * math.pi)
    rows = []
    for j in range(n_edges):
        th = 2 * math.pi * j / n_edges
        rows.append(f'    <node id="n{j}" x="{R * math.cos(th):.6f}" y="{R * math.sin(th):.6f}" type="priority"/>')
    return "<nodes>\n" + "\n".join(rows) + "\n</nodes>\n"


def edges_xml(L: float, n_edges: int, lane_speed: float, points_per_edge: int = 24, num_lanes: int = 1) -> str:
    R = L / (2 * math.pi)
    rows = []
    for j in range(n_edges):
        th0, th1 = 2 * math.pi * j / n_edges, 2 * math.pi * (j + 1) / n_edges
        shape = " ".join(
            f"{R * math.cos(th0 + (th1 - th0) * k / points_per_edge):.6f},"
            f"{R * math.sin(th0 + (th1 - th0) * k / points_per_edge):.6f}"
            for k in range(points_per_edge + 1)
        )
        rows.append(
            f'    <edge id="{edge_id(j)}" from="n{j}" to="n{(j + 1) % n_edges}" numLanes="{num_lanes}" '
            f'speed="{_fmt(lane_speed)}" length="{_fmt(L / n_edges)}" shape="{shape}"/>'
        )
    return "<edges>\n" + "\n".join(rows) + "\n</edges>\n"


def route_laps(sc: Scenario) -> int:
    """Laps a route must hold so no vehicle runs out of road: the whole run at the lane speed, plus margin."""
    return int(math.ceil(sc.lane_speed * sc.dt * (sc.warmup_steps + sc.horizon_steps + 2) / sc.length)) + 2


def ring_routes(sc: Scenario) -> list[str]:
    """One route a starting edge, each going round the ring's edges for as many laps as the run needs."""
    laps = route_laps(sc)
    rows = []
    for j in range(sc.sumo_edges):
        edges = " ".join(edge_id((j + k) % sc.sumo_edges) for k in range(sc.sumo_edges))
        rows.append(f'    <route id="r{j}" edges="{edges}" repeat="{laps}"/>')
    return rows


class Network(NamedTuple):
    """SUMO's network of one geometry (ringsumo.geometry.GEOMETRIES, by the same name): its plain-XML nodes
    and edges for netconvert, and the routes the vehicles take (route r<j> starts on edge j)."""

    nodes: Callable[[Scenario], str]
    edges: Callable[[Scenario], str]
    routes: Callable[[Scenario], list[str]]


NETWORKS = {
    "ring": Network(
        nodes=lambda sc: nodes_xml(sc.length, sc.sumo_edges),
        edges=lambda sc: edges_xml(sc.length, sc.sumo_edges, sc.lane_speed, num_lanes=sc.sumo.lanes),
        routes=ring_routes,
    ),
    "road": Network(
        nodes=lambda sc: road_nodes_xml(sc.length),
        edges=lambda sc: road_edges_xml(sc.length, sc.lane_speed),
        routes=lambda sc: [f'    <route id="r0" edges="{edge_id(0)}"/>'],
    ),
}


def routes_xml(sc: Scenario) -> str:
    x, v = initial_ring_state(sc)
    edge, pos = ring_to_lanes(x, sc.length, sc.sumo_lanes)
    rows = vtypes.human_vtypes_xml(sc) + NETWORKS[sc.geometry].routes(sc)
    # SUMO inserts in order of the departure list; vehicle i follows i-1, so list the leader first.
    for i in range(sc.n_vehicles):
        rows.append(
            f'    <vehicle id="{vehicle_id(i)}" type="{vtypes.vtype_id(sc, i)}" route="r{edge[i]}" depart="0" '
            f'departLane="{i % sc.sumo.lanes}" departPos="{_fmt(pos[i])}" departSpeed="{_fmt(v[i])}" '
            'insertionChecks="none"/>'
        )
    return "<routes>\n" + "\n".join(rows) + "\n</routes>\n"


def vehicle_id(i: int) -> str:
    return f"veh{i:03d}"


def sumo_options(sc: Scenario) -> list[tuple[str, str]]:
    """The options every SUMO run of this scenario uses (also written into the .sumocfg for sumo-gui)."""
    opts = [
        ("step-length", _fmt(sc.dt)),
        ("time-to-teleport", "-1"),
        ("collision.action", "warn"),
        ("collision.mingap-factor", "0"),
        ("collision.check-junctions", "true"),
        ("no-step-log", "true"),
        ("default.speeddev", "0"),
        ("seed", str(sc.sumo.seed)),
        # the emissions device on every vehicle: `sumo -c` with --tripinfo-output (and .write-unfinished: the
        # ring never ends a trip) then writes each one's fuel and CO2 (the coupling reads SUMO's per-step values
        # itself, ringsumo.sumo.runner)
        ("device.emissions.probability", "1"),
    ]
    # SUMO switches to the ballistic update itself when a reaction time is set (with a warning): said here
    if get_flavour(sc.flavour).BALLISTIC or sc.sumo.action_step_length is not None:
        opts.append(("step-method.ballistic", "true"))
    if sc.sumo.lanes > 1 and sc.sumo.lc_model == "SL2015":
        opts.append(("lateral-resolution", _fmt(SL2015_LATERAL_RESOLUTION)))
    return opts


def sumocfg_xml(sc: Scenario) -> str:
    rows = [
        "<configuration>",
        "    <input>",
        f'        <net-file value="{NET_NAME}.net.xml"/>',
        f'        <route-files value="{NET_NAME}.rou.xml"/>',
        "    </input>",
        "    <processing>",
    ]
    for k, v in sumo_options(sc):
        if k != "no-step-log":
            rows.append(f'        <{k} value="{v}"/>')
    rows += ["    </processing>", "</configuration>", ""]
    return "\n".join(rows)


def _write(path: Path, text: str):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_scenario_files(sc: Scenario, root, subdir: str | None = None) -> dict[str, Path]:
    """Write nodes, edges, net (via netconvert), routes and sumocfg for ``sc`` into root/<scenario name>/."""
    d = Path(root) / (subdir or sc.name)
    d.mkdir(parents=True, exist_ok=True)
    files = {
        "nodes": d / f"{NET_NAME}.nod.xml",
        "edges": d / f"{NET_NAME}.edg.xml",
        "net": d / f"{NET_NAME}.net.xml",
        "routes": d / f"{NET_NAME}.rou.xml",
        "sumocfg": d / f"{NET_NAME}.sumocfg",
    }
    net = NETWORKS[sc.geometry]
    _write(files["nodes"], net.nodes(sc))
    _write(files["edges"], net.edges(sc))
    cmd = [
        binary("netconvert"),
        "--node-files",
        files["nodes"].name,
        "--edge-files",
        files["edges"].name,
        "--output-file",
        ".netconvert.net.xml",
        "--no-internal-links",
        "true",
        "--no-turnarounds",
        "true",
        "--offset.disable-normalization",
        "true",
        "--output.street-names",
        "false",
        "--no-warnings",
        "true",
        "--write-license",
        "false",
        "--xml-validation",
        "never",
        "--precision",
        "10",
    ]
    proc = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SimulationError(
            f"netconvert failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr else proc.returncode}"
        )
    tmp = d / ".netconvert.net.xml"
    _write(files["net"], strip_header(tmp.read_text()))
    tmp.unlink()
    _write(files["routes"], routes_xml(sc))
    _write(files["sumocfg"], sumocfg_xml(sc))
    return files


def strip_header(xml: str) -> str:
    """Drop netconvert's leading comment (date, version, absolute paths) so regenerated files compare equal."""
    if "<!--" in xml[:200]:
        start = xml.index("<!--")
        end = xml.index("-->", start) + 3
        xml = xml[:start] + xml[end:].lstrip("\n")
    return xml
