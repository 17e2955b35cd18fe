"""Ensembles of scenarios: a base scenario and members that override some of its fields, split into the
members a controller is trained on and the held-out ones it is judged on.

A scenario file may hold an ``[ensemble]`` table beside its fields:

    base = "sumo-twin"
    human_variation = { v0 = 0.1, T = 0.1, a = 0.1 }
    [ensemble]
    train   = [{ "human.a" = 0.7 }, { "human.a" = 0.9 }, { human_seed = 1 }, { human_seed = 2 }]
    holdout = [{ "human.a" = 0.8 }, { human_seed = 3 }, { v_eq = 12.0 }]

Each member is the base with its overrides (dotted keys reach into [human]). `optimize` on such a file
minimises the train members' losses joined by ``aggregate`` (ringsumo.ring.Members: ``mean``, the default,
``worst`` or ``cvar`` at ``level`` alpha in (0, 1]; with ``regret = true`` each member's loss less its loss
without control, so that worst and CVaR choose by what the controller loses or gains there; with
``shortfall_weight = w`` as well, plus w times the mean of the members' regrets above 0, what the controller loses
against no control where it loses); `validate` runs every member in both simulators:

    [ensemble]
    aggregate = "cvar"
    level = 0.25
    train = [...]
"""

from __future__ import annotations

from pathlib import Path

from .errors import ConfigError
from .io import read_toml
from .scenario import Scenario, load_scenario, scenario_from_dict

SPLITS = ("train", "holdout")


def nest(flat: dict, field: str) -> dict:
    """{"human.a": 0.8} -> {"human": {"a": 0.8}}."""
    out: dict = {}
    for k, v in flat.items():
        parts = str(k).split(".")
        d = out
        for part in parts[:-1]:
            d = d.setdefault(part, {})
            if not isinstance(d, dict):
                raise ConfigError(f"{field}.{k}", f"'{part}' is not a table of fields")
        d[parts[-1]] = v
    return out


class Member:
    """One scenario of an ensemble: its split, the overrides that make it, and the resolved scenario."""

    def __init__(self, split: str, index: int, overrides: dict, scenario: Scenario):
        self.split, self.index, self.overrides, self.scenario = split, index, overrides, scenario

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.overrides.items()) or "base"


class Ensemble:
    def __init__(
        self,
        base: Scenario,
        members: list[Member],
        aggregate: str = "mean",
        level: float = 1.0,
        regret: bool = False,
        shortfall_weight: float = 0.0,
    ):
        from .ring import check_aggregate, check_shortfall_weight

        check_aggregate(aggregate, level)
        if not isinstance(regret, bool):
            raise ConfigError("ensemble.regret", f"must be true or false (got {regret!r})")
        check_shortfall_weight(shortfall_weight)
        if shortfall_weight > 0 and not regret:  # a shortfall is a regret above 0: it needs the losses without control
            raise ConfigError("ensemble.shortfall_weight", "needs regret = true (a shortfall is a regret above 0)")
        self.base, self.members = base, members
        self.aggregate, self.level, self.regret = aggregate, float(level), regret
        self.shortfall_weight = float(shortfall_weight)

    def split(self, name: str) -> list[Member]:
        return [m for m in self.members if m.split == name]

    def to_dict(self) -> dict:
        splits = {s: [m.overrides for m in self.split(s)] for s in SPLITS}
        return {
            **splits,
            "aggregate": self.aggregate,
            "level": self.level,
            "regret": self.regret,
            "shortfall_weight": self.shortfall_weight,
        }


def load_ensemble(spec: str | Path, overrides: dict | None = None) -> Ensemble | None:
    """The ensemble of a scenario file, or None when it has no [ensemble] table (or is a built-in)."""
    spec = str(spec)
    if not spec.endswith(".toml"):
        return None
    data = read_toml(Path(spec), "scenario")
    table = data.get("ensemble")
    if table is None:
        return None
    if not isinstance(table, dict):
        raise ConfigError("ensemble", "must be a table with train = [...] and holdout = [...]")
    keys = (*SPLITS, "aggregate", "level", "regret", "shortfall_weight")
    unknown = sorted(set(table) - set(keys))
    if unknown:
        raise ConfigError(f"ensemble.{unknown[0]}", f"unknown key; allowed: {', '.join(keys)}")
    base = load_scenario(spec, overrides)
    members = []
    for split in SPLITS:
        rows = table.get(split, [])
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise ConfigError(f"ensemble.{split}", "must be a list of tables of scenario overrides")
        for j, row in enumerate(rows):
            try:
                sc = scenario_from_dict(nest(row, f"ensemble.{split}[{j}]"), base)
            except ConfigError as e:
                raise ConfigError(f"ensemble.{split}[{j}].{e.field.removeprefix('scenario.')}", e.message) from None
            members.append(Member(split, j, dict(row), sc.replace(name=f"{base.name}-{split}{j}")))
    if not any(m.split == "train" for m in members):
        raise ConfigError("ensemble.train", "needs at least one member")
    return Ensemble(
        base,
        members,
        table.get("aggregate", "mean"),
        table.get("level", 1.0),
        table.get("regret", False),
        table.get("shortfall_weight", 0.0),
    )
