"""What every stage shares: its checks, its result's status fields, its Markdown table and its registry entry.

A stage is a module with a function from its inputs to a frozen result (a subclass of StageResult) and a
``STAGE`` entry (a StageSpec) that ringsumo.pipeline.run lists in its registry.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_log = logging.getLogger(__name__)


class Checks:
    """A stage's checks as it runs: the failures in its words, and its wall time from the start."""

    def __init__(self, title: str):
        self.failures: list[str] = []
        self.t0 = time.perf_counter()
        _log.info(f"== stage: {title}")

    def check(self, ok: bool, why: str) -> None:
        if not ok:
            self.failures.append(why)
            _log.warning(f"  FAIL: {why}")

    def status(self) -> dict:
        """The StageResult fields, to pass to a result's constructor."""
        return status(list(self.failures), time.perf_counter() - self.t0)


def status(failures: Sequence[str] = (), wall_s: float = 0.0) -> dict:
    return {"passed": not failures, "failures": tuple(failures), "wall_s": wall_s}


@dataclass(frozen=True)
class StageResult:
    """What every stage records: whether it passed, why not, and how long it took."""

    passed: bool
    failures: tuple[str, ...]
    wall_s: float

    def status_json(self) -> dict:
        return {"passed": self.passed, "failures": list(self.failures), "wall_s": self.wall_s}

    def to_json(self) -> Any:
        """The stage's section of results.json."""
        return self.status_json()

    @property
    def table_md(self) -> str:
        """Its table as the report shows it ("": none)."""
        return ""


Cell = str | int | float | None  # a table cell as str() prints it
Row = tuple[Cell, ...]


def md_table(header: Sequence[str], rows: Sequence[Row]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


# a task: the function, called as fn(cfg, out, *the results of the tasks it needs), and the names of those tasks
TaskFn = Callable[..., Any]
Assemble = Callable[[Any, Path, Mapping[str, Any]], StageResult]


@dataclass(frozen=True)
class StageSpec:
    """A stage in the registry (ringsumo.pipeline.run.REGISTRY).

    ``tasks``: its work as tasks of the process pool, {name: (function, the tasks whose results it takes)}
    (ringsumo.pipeline.run.ORDER says which a free worker takes first); ``assemble``: its result from the
    finished tasks, in the parent process (none: the result of its one task); ``after``: tasks besides its own
    that ``assemble`` needs; ``judged``: its verdict counts for the run's (one of ringsumo.pipeline.STAGES);
    ``recorded``: a section of results.json of its own (the sumo-twin optimisations are not: the stages that
    take them record them)."""

    name: str
    tasks: Mapping[str, tuple[TaskFn, tuple[str, ...]]] = field(default_factory=dict)
    assemble: Assemble | None = None
    after: tuple[str, ...] = ()
    judged: bool = True
    recorded: bool = True

    def ready(self, done: Mapping[str, Any]) -> bool:
        return all(t in done for t in (*self.tasks, *self.after))

    def result(self, cfg, out: Path, done: Mapping[str, Any]) -> StageResult:
        if self.assemble is not None:
            return self.assemble(cfg, out, done)
        (task,) = self.tasks
        return done[task]


@dataclass(frozen=True)
class PipelineRun:
    """A run of the pipeline: the results of the stages that finished (all of them, unless interrupted), in the
    registry's order; ``judged``: the stages whose verdicts make the run's (ringsumo.pipeline.STAGES)."""

    quick: bool
    stages: dict[str, StageResult]
    judged: tuple[str, ...]
    wall_s: float
    interrupted: bool = False
    interrupted_by: str | None = None

    @property
    def stages_finished(self) -> list[str]:
        return [k for k in self.judged if k in self.stages]

    @property
    def passed(self) -> bool:
        return not self.interrupted and all(k in self.stages and self.stages[k].passed for k in self.judged)

    def to_json(self) -> dict:
        """results.json, but for its provenance (ringsumo.io.write_results)."""
        return {
            "quick": self.quick,
            **{k: r.to_json() for k, r in self.stages.items()},
            "wall_s": self.wall_s,
            "interrupted": self.interrupted,
            "interrupted_by": self.interrupted_by,
            "stages_finished": self.stages_finished,
            "passed": self.passed,
        }
