"""The grid of a sweep: typed points, their ids (for resuming) and their scenarios."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..ensemble import nest
from ..scenario import Scenario, load_scenario, scenario_from_dict

if TYPE_CHECKING:  # (spec.py reads the file and checks its points here: spec imports grid, not the reverse)
    from .spec import SweepSpec


@dataclass
class GridPoint:
    """One point of the grid: a controller, an AV count and scenario field values, with how to optimise it."""

    controller: str
    n_av: int
    fields: dict  # scenario field (dotted for the IDM) -> value
    base: str  # the base scenario: a built-in or a TOML file
    mode: str  # optimize | evaluate
    av_placement: str
    starts: int
    maxiter: int
    seed: int
    params: list | None  # evaluate: the controller's parameters
    validate: bool  # also run in SUMO
    method: str = "multistart"
    budget: int = 2000
    id: str = ""  # a digest of everything above: what resuming recognises a finished point by

    @property
    def scenario_key(self) -> str:
        return json.dumps(self.fields, sort_keys=True)

    def to_dict(self) -> dict:
        """The record kept with each row (points.jsonl "config"); method and budget only where not multistart,
        so those sweeps (called 'local' before) keep the ids they had before the method switch existed."""
        d = {k: v for k, v in dataclasses.asdict(self).items() if k not in ("method", "budget", "id")}
        if self.method != "multistart":
            d.update(method=self.method, budget=self.budget)
        d["scenario_key"] = self.scenario_key
        if self.id:
            d["id"] = self.id
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GridPoint":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})

    def with_id(self) -> "GridPoint":
        return dataclasses.replace(
            self, id=hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
        )


def points(spec: SweepSpec) -> list[GridPoint]:
    keys = [k for k, _ in spec.grid]
    combos = list(itertools.product(*[v for _, v in spec.grid])) or [()]
    return [
        GridPoint(
            controller=c,
            n_av=k,
            fields=dict(zip(keys, combo, strict=True)),
            base=spec.base,
            mode=spec.mode,
            av_placement=spec.av_placement,
            starts=spec.starts,
            maxiter=spec.maxiter,
            seed=spec.seed,
            params=spec.params.get(c),
            validate=k in spec.validate,
            method=spec.method,
            budget=spec.budget,
        ).with_id()
        for c in spec.controllers
        for k in spec.n_av
        for combo in combos
    ]


def scenario_of(point: GridPoint | dict) -> Scenario:
    """The point's scenario: the base with the grid's fields, its AVs placed (one AV per tail-of-jam)."""
    p = point if isinstance(point, GridPoint) else GridPoint.from_dict(point)
    base = load_scenario(p.base)
    placement = "even" if p.av_placement == "tail-of-jam" and p.n_av > 1 else p.av_placement
    overrides = {"n_av": p.n_av, "av_placement": placement, **nest(p.fields, "sweep.grid")}
    return scenario_from_dict(overrides, base).replace(name=f"{base.name}-{p.id}")
