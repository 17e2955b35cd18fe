"""Ring-road scenarios: frozen, validated configuration, built-ins and TOML loading.

A scenario fixes everything about a run except the AV controller and its parameters: the ring, the
human drivers (IDM), the integrator ("dynamics flavour"), the initial perturbation, the warm-up and
horizon lengths and where the AVs sit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .io import read_toml

FLAVOURS = ("forward-euler", "sumo", "sumo-ballistic")
AV_PLACEMENTS = ("tail-of-jam", "even", "random", "indices")
AV_POLICIES = ("shared", "per-av")
HUMAN_FIELDS = ("v0", "T", "s0", "a", "b", "delta")  # the IDM parameters, in the order of a per-vehicle table


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model (Treiber, Hennecke, Helbing 2000); the paper's c1..c5 plus delta."""

    v0: float = 33.33  # desired (free-road) speed [m/s]                 (paper c1)
    T: float = 1.2  # desired time headway [s]                          (paper c2)
    s0: float = 2.0  # jam distance / SUMO minGap [m]                   (paper c3)
    a: float = 1.1  # maximum acceleration [m/s^2]                      (paper c4)
    b: float = 1.5  # comfortable deceleration [m/s^2]                  (paper c5)
    delta: float = 4.0  # free-road acceleration exponent [-]

    def equilibrium_gap(self, v: float) -> float:
        """Bumper-to-bumper gap s_eq at which a follower at speed v behind a leader at v has zero acceleration."""
        return (self.s0 + self.T * v) / math.sqrt(1.0 - (v / self.v0) ** self.delta)


@dataclass(frozen=True)
class Scenario:
    """A single-lane ring with n vehicles; vehicle i follows vehicle i-1 and vehicle 0 follows n-1."""

    name: str = "paper"
    n_vehicles: int = 41  # number of vehicles on the ring, AVs included [-]
    vehicle_length: float = 2.0  # vehicle length [m]
    human: IDMParams = field(default_factory=IDMParams)
    v_eq: float | None = 15.0  # equilibrium speed that sets the ring length [m/s]; or give ring_length
    ring_length: float | None = None  # ring length L [m]; derived from v_eq when not given
    dt: float = 0.25  # time step [s]
    flavour: str = "forward-euler"  # integrator / IDM variant: one of FLAVOURS
    perturb_vehicle: int = -1  # index of the perturbed vehicle (negative counts from the end)
    perturb_position: float = 1.0  # added to its initial position [m]
    perturb_speed: float = 1.0  # added to its initial speed [m/s]
    # Keane & Gao's code (havsim, commit 52fc17b) moves the perturbed vehicle but leaves its follower's stored
    # headway at the equilibrium value for the first step. True reproduces that start, and with it Table 1
    # to the digit (the AV lands on vehicle 21, FS default gives 14.061); False starts from the positions.
    stale_initial_headway: bool = False
    warmup_steps: int = 25_000  # human-only steps that let the stop-and-go wave form [-]
    horizon_steps: int = 5_000  # controlled steps over which the metrics and the loss are taken [-]
    n_av: int = 1  # number of AVs, all running the one controller [-]
    av_placement: str = "tail-of-jam"  # one of AV_PLACEMENTS
    av_indices: tuple[int, ...] = ()  # explicit AV indices when av_placement = "indices"
    av_seed: int = 0  # seed for av_placement = "random"
    # "shared": every AV uses one parameter vector (P values); "per-av": each AV has its own, k*P values by
    # ascending vehicle index, named like d1@21 (parameter d1 of the AV that is vehicle 21)
    av_policy: str = "shared"
    # Heterogeneous drivers: each vehicle's IDM parameter q is q (1 + U(-r, r)) with r = human_variation[q]
    # (relative spread [-], e.g. {v0 = 0.1, T = 0.1, a = 0.1}), drawn once per vehicle from human_seed. The
    # internal simulator, the adjoint and SUMO (one vType per vehicle) all use the same per-vehicle values.
    human_variation: tuple[tuple[str, float], ...] = ()
    human_seed: int = 0
    lane_speed: float = 50.0  # SUMO lane speed limit [m/s]; must be >= human.v0 so v0 is the desired speed
    sumo_edges: int = 2  # lanes (arcs) of the SUMO ring; with 2 their length L/2 is exact in the net file

    def __post_init__(self):
        _validate(self)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Ring length L [m], from ring_length or from the equilibrium at v_eq, rounded to 1e-9 m.

        The rounding lets SUMO's network file (lane lengths with 10 decimals) hold the same ring exactly,
        so the two simulators do not differ by a ring 5e-11 m longer or shorter.
        """
        if self.ring_length is not None:
            return round(float(self.ring_length), 9)
        assert self.v_eq is not None  # validated: a scenario gives v_eq or ring_length
        return round(self.n_vehicles * (self.human.equilibrium_gap(self.v_eq) + self.vehicle_length), 9)

    @property
    def equilibrium_speed(self) -> float:
        """Speed of the uniform-flow equilibrium on this ring [m/s]."""
        if self.v_eq is not None and self.ring_length is None:
            return float(self.v_eq)
        gap = self.length / self.n_vehicles - self.vehicle_length
        lo, hi = 0.0, self.human.v0 * (1 - 1e-12)
        for _ in range(200):  # bisection: s_eq(v) is increasing in v
            mid = 0.5 * (lo + hi)
            if self.human.equilibrium_gap(mid) < gap:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    @property
    def spacing(self) -> float:
        """Equilibrium distance front bumper to front bumper, L/n [m]."""
        return self.length / self.n_vehicles

    def human_table(self) -> np.ndarray:
        """(n, 6) IDM parameters of every vehicle, columns HUMAN_FIELDS: the base values, spread by
        human_variation (the same draw wherever it is asked for: a generator seeded by human_seed, one uniform
        number per vehicle and varied field, fields in HUMAN_FIELDS order)."""
        base = np.array([getattr(self.human, f) for f in HUMAN_FIELDS], dtype=float)
        table = np.tile(base, (self.n_vehicles, 1))
        spread = dict(self.human_variation)
        if spread:
            rng = np.random.default_rng(self.human_seed)
            for j, f in enumerate(HUMAN_FIELDS):
                if f in spread:
                    table[:, j] *= 1.0 + rng.uniform(-spread[f], spread[f], self.n_vehicles)
        return table

    def replace(self, **changes: Any) -> "Scenario":
        return dataclasses.replace(self, **changes)

    def to_toml(self) -> str:
        """The scenario as a TOML file that `--scenario FILE.toml` loads back to an equal scenario."""

        def val(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):
                return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
            if isinstance(v, (tuple, list)):
                return "[" + ", ".join(val(x) for x in v) + "]"
            return repr(v)

        lines = ["# resolved ringsumo scenario: ringsumo simulate --scenario THIS_FILE ..."]
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "human" or v is None:
                continue
            if f.name == "human_variation":
                lines.append("human_variation = {" + ", ".join(f"{k} = {val(r)}" for k, r in v) + "}")
                continue
            lines.append(f"{f.name} = {val(v)}")
        lines.append("")
        lines.append("[human]")
        lines += [f"{f.name} = {val(getattr(self.human, f.name))}" for f in dataclasses.fields(IDMParams)]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["av_indices"] = list(self.av_indices)
        d["human_variation"] = dict(self.human_variation)
        d["resolved_ring_length"] = self.length
        d["resolved_equilibrium_speed"] = self.equilibrium_speed
        return d


def _validate(s: Scenario) -> None:
    def need(cond: bool, fld: str, msg: str):
        if not cond:
            raise ConfigError(f"scenario.{fld}", msg)

    need(isinstance(s.name, str) and s.name != "", "name", "must be a non-empty string")
    need(_is_int(s.n_vehicles) and s.n_vehicles >= 2, "n_vehicles", f"must be an integer >= 2 (got {s.n_vehicles!r})")
    need(_pos(s.vehicle_length), "vehicle_length", f"must be > 0 m (got {s.vehicle_length!r})")
    h = s.human
    need(isinstance(h, IDMParams), "human", "must be a table of IDM parameters v0, T, s0, a, b, delta")
    for name in ("v0", "T", "s0", "a", "b", "delta"):
        need(_pos(getattr(h, name)), f"human.{name}", f"must be > 0 (got {getattr(h, name)!r})")
    need(_pos(s.dt) and s.dt <= 2.0, "dt", f"must be in (0, 2] s (got {s.dt!r})")
    need(s.flavour in FLAVOURS, "flavour", f"must be one of {', '.join(FLAVOURS)} (got {s.flavour!r})")
    if s.ring_length is not None:
        need(s.v_eq is None, "v_eq", "give either v_eq or ring_length, not both")
        need(_num(s.ring_length), "ring_length", f"must be a number (got {s.ring_length!r})")
        jam = s.n_vehicles * (s.vehicle_length + h.s0)
        need(
            s.ring_length > jam,
            "ring_length",
            f"must exceed n_vehicles * (vehicle_length + human.s0) = {jam:g} m (got {s.ring_length!r})",
        )
    else:
        need(s.v_eq is not None, "v_eq", "give either v_eq or ring_length")
        need(
            s.v_eq is not None and _num(s.v_eq) and 0 < s.v_eq < h.v0,
            "v_eq",
            f"must be in (0, human.v0 = {h.v0:g}) m/s (got {s.v_eq!r})",
        )
    need(
        _is_int(s.perturb_vehicle) and -s.n_vehicles <= s.perturb_vehicle < s.n_vehicles,
        "perturb_vehicle",
        f"must be an integer in [{-s.n_vehicles}, {s.n_vehicles - 1}] (got {s.perturb_vehicle!r})",
    )
    need(
        _num(s.perturb_position) and abs(s.perturb_position) < s.spacing - s.vehicle_length - 1e-9,
        "perturb_position",
        f"must be smaller in size than the equilibrium gap {s.spacing - s.vehicle_length:g} m",
    )
    need(
        _num(s.perturb_speed) and s.perturb_speed >= -s.equilibrium_speed,
        "perturb_speed",
        f"must be >= -{s.equilibrium_speed:g} m/s so the initial speed is not negative",
    )
    need(isinstance(s.stale_initial_headway, bool), "stale_initial_headway", "must be true or false")
    need(
        not s.stale_initial_headway or s.flavour == "forward-euler",
        "stale_initial_headway",
        "reproduces the paper's forward-Euler start only; set it to false for the sumo flavours "
        "(SUMO starts from the positions)",
    )
    need(
        _is_int(s.warmup_steps) and s.warmup_steps >= 0,
        "warmup_steps",
        f"must be an integer >= 0 (got {s.warmup_steps!r})",
    )
    need(
        _is_int(s.horizon_steps) and s.horizon_steps >= 1,
        "horizon_steps",
        f"must be an integer >= 1 (got {s.horizon_steps!r})",
    )
    need(s.av_policy in AV_POLICIES, "av_policy", f"must be one of {', '.join(AV_POLICIES)} (got {s.av_policy!r})")
    need(
        s.av_placement in AV_PLACEMENTS,
        "av_placement",
        f"must be one of {', '.join(AV_PLACEMENTS)} (got {s.av_placement!r})",
    )
    if s.av_placement == "indices":
        idx = s.av_indices
        need(len(idx) >= 1, "av_indices", "must list at least one vehicle index when av_placement = 'indices'")
        need(
            all(_is_int(i) and 0 <= i < s.n_vehicles for i in idx),
            "av_indices",
            f"must be integers in [0, {s.n_vehicles - 1}] (got {list(idx)!r})",
        )
        need(len(set(idx)) == len(idx), "av_indices", f"must not repeat an index (got {list(idx)!r})")
    else:
        need(
            _is_int(s.n_av) and 1 <= s.n_av <= s.n_vehicles - 1,
            "n_av",
            f"must be an integer in [1, {s.n_vehicles - 1}] (got {s.n_av!r})",
        )
        need(
            s.av_placement != "tail-of-jam" or s.n_av == 1,
            "n_av",
            "av_placement 'tail-of-jam' places exactly one AV; use 'even', 'random' or 'indices' for more",
        )
    need(_is_int(s.av_seed), "av_seed", f"must be an integer (got {s.av_seed!r})")
    need(
        _is_int(s.sumo_edges) and 2 <= s.sumo_edges <= 64,
        "sumo_edges",
        f"must be an integer in [2, 64] (got {s.sumo_edges!r})",
    )
    var = s.human_variation
    need(
        isinstance(var, tuple) and all(isinstance(kv, tuple) and len(kv) == 2 for kv in var),
        "human_variation",
        "must be a table of relative spreads, e.g. { v0 = 0.1, T = 0.1 }",
    )
    for k, r in var:
        need(k in HUMAN_FIELDS, f"human_variation.{k}", f"unknown IDM parameter; allowed: {', '.join(HUMAN_FIELDS)}")
        need(_num(r) and 0.0 <= r < 1.0, f"human_variation.{k}", f"must be a relative spread in [0, 1) (got {r!r})")
    need(_is_int(s.human_seed) and s.human_seed >= 0, "human_seed", f"must be an integer >= 0 (got {s.human_seed!r})")
    v0_max = h.v0 * (1.0 + dict(var).get("v0", 0.0))
    need(
        _num(s.lane_speed) and s.lane_speed >= v0_max,
        "lane_speed",
        f"must be >= the largest human v0 = {v0_max:g} m/s so that v0 is the desired speed (got {s.lane_speed!r})",
    )


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _pos(x) -> bool:
    return _num(x) and x > 0


# -- built-ins ------------------------------------------------------------------------------------
BUILTINS: dict[str, Scenario] = {
    # Keane & Gao's experiment: 41 cars, forward Euler at dt 0.25 s, ring sized for v_eq = 15 m/s.
    "paper": Scenario(name="paper", stale_initial_headway=True),
    # Same ring and setup in SUMO's own dynamics; with a = 0.8 m/s^2 SUMO's IDM step shows the wave too.
    "sumo-twin": Scenario(name="sumo-twin", human=IDMParams(a=0.8), flavour="sumo"),
}


def builtin_names() -> tuple[str, ...]:
    return tuple(BUILTINS)


_SCENARIO_FIELDS = {f.name for f in dataclasses.fields(Scenario)}
_IDM_FIELDS = {f.name for f in dataclasses.fields(IDMParams)}


def scenario_from_dict(d: dict, base: Scenario | None = None) -> Scenario:
    """Build a scenario from a (TOML-shaped) dict; keys override ``base`` (the ``paper`` built-in by default).

    ``base = "NAME"`` inside the dict selects another built-in to start from.
    """
    d = dict(d)
    if "base" in d:
        name = d.pop("base")
        if name not in BUILTINS:
            raise ConfigError("scenario.base", f"must be one of {', '.join(BUILTINS)} (got {name!r})")
        base = BUILTINS[name]
    base = base or BUILTINS["paper"]
    d.pop("resolved_ring_length", None)
    d.pop("resolved_equilibrium_speed", None)
    unknown = sorted(set(d) - _SCENARIO_FIELDS)
    if unknown:
        raise ConfigError(f"scenario.{unknown[0]}", f"unknown field; allowed: {', '.join(sorted(_SCENARIO_FIELDS))}")
    human = d.pop("human", None)
    if human is not None:
        if not isinstance(human, dict):
            raise ConfigError("scenario.human", "must be a table of IDM parameters v0, T, s0, a, b, delta")
        bad = sorted(set(human) - _IDM_FIELDS)
        if bad:
            raise ConfigError(f"scenario.human.{bad[0]}", f"unknown field; allowed: {', '.join(sorted(_IDM_FIELDS))}")
        human = {k: _coerce_float(f"human.{k}", v) for k, v in human.items()}
        d["human"] = dataclasses.replace(base.human, **human)
    for k in ("vehicle_length", "ring_length", "v_eq", "dt", "perturb_position", "perturb_speed", "lane_speed"):
        if k in d and d[k] is not None:
            d[k] = _coerce_float(k, d[k])
    if "human_variation" in d:
        var = d["human_variation"]
        if not isinstance(var, (dict, tuple, list)):
            raise ConfigError("scenario.human_variation", f"must be a table of relative spreads (got {var!r})")
        items = var.items() if isinstance(var, dict) else var
        d["human_variation"] = tuple(sorted((str(k), _coerce_float(f"human_variation.{k}", r)) for k, r in items))
    if "av_indices" in d:
        if not isinstance(d["av_indices"], (list, tuple)):
            raise ConfigError("scenario.av_indices", f"must be a list of vehicle indices (got {d['av_indices']!r})")
        d["av_indices"] = tuple(d["av_indices"])
        d.setdefault("av_placement", "indices")
    # Giving one of ring_length / v_eq replaces the other.
    if d.get("ring_length") is not None:
        d.setdefault("v_eq", None)
    elif d.get("v_eq") is not None:
        d.setdefault("ring_length", None)
    return dataclasses.replace(base, **d)


def _coerce_float(name: str, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"scenario.{name}", f"must be a number (got {v!r})")
    return float(v)


def load_scenario(spec: str | Path, overrides: dict | None = None) -> Scenario:
    """A built-in by name, or a TOML file (its top-level keys are Scenario fields, ``[human]`` the IDM)."""
    spec = str(spec)
    if spec in BUILTINS:
        sc = BUILTINS[spec]
        return scenario_from_dict(overrides, sc) if overrides else sc
    if spec.endswith(".toml"):
        path = Path(spec)
        data = read_toml(path, "scenario")
        data = data.get("scenario", data)
        if isinstance(data, dict):
            data.pop("ensemble", None)  # the file's ensemble (ringsumo.ensemble); the fields are its base
        if not isinstance(data, dict):
            raise ConfigError("scenario", f"{spec}: [scenario] must be a table of fields")
        data.setdefault("name", path.stem)
        sc = scenario_from_dict(data)
        return scenario_from_dict(overrides, sc) if overrides else sc
    raise ConfigError("scenario", f"must be a built-in ({', '.join(BUILTINS)}) or a .toml file (got {spec!r})")
