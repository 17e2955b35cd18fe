"""The pipeline's orchestration: the registry of stages, which task runs where (a process pool, or in turn in
this process), and the run's files (config.json, the scenarios, report.md, results.json)."""

from __future__ import annotations

import logging
import multiprocessing
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from .. import jobs
from ..errors import ignore_sigint, signal_name, terminate_children
from ..io import OutputDir, atomic_write_text, write_json, write_results
from ..models.controllers import CONTROLLERS
from ..progress import Task, from_workers, shown, worker_init
from . import animation, reproduce, road, sensitivity, stability, stress, transfer, validate
from .config import OPTIMISED, PipelineConfig
from .report import report_md
from .stage import PipelineRun, StageSpec, TaskFn

_log = logging.getLogger(__name__)

# The stages, one line each, in the order of results.json. Every task runs in the pool, each as soon as what it
# needs exists and a worker is free (ORDER says which first).
REGISTRY: tuple[StageSpec, ...] = (
    validate.TWIN,
    reproduce.STAGE,
    validate.STAGE,
    transfer.STAGE,
    sensitivity.STAGE,
    stability.STAGE,
    animation.STAGE,
    road.STAGE,
    stress.STAGE,
)
STAGES = tuple(s.name for s in REGISTRY if s.judged and s.recorded)  # the stages whose verdicts make the run's
TASKS: dict[str, tuple[TaskFn, tuple[str, ...]]] = {t: job for s in REGISTRY for t, job in s.tasks.items()}
# The order a free worker takes the ready tasks in, every task once (tests/test_pipeline.py). The first two need
# different kernels (sumo-twin's and the paper's): from an empty numba cache the two workers then compile different
# choices side by side, where two sumo-twin optimisations first had one worker wait for the other's compile
# (ringsumo._jit's shared compile) for some 20 s. Then sumo-twin's other optimisations, which the validation
# and the stress settings wait for; the road's training and the sensitivity early (they compile the road's and
# the ballistic step's kernels, and the road's transfer waits for the training); then the long stress settings
# first (two lanes, EIDM) and the short tasks last, so that the run does not end on one long task (or on a
# compile) while the other worker idles. Measured: docs/benchmarks.md, "the pipeline's order".
ORDER = (
    "twin_fs",
    "reproduce",
    "twin_linear",
    "twin_idm",
    "twin_pi",
    "road_train",
    "sensitivity",
    "validate",
    "stress_5",
    "stress_3",
    "transfer",
    "road_to_twin",
    "stress_4",
    "stress_1",
    "stress_2",
    "twin_to_road",
    "stability",
    "stress_0",
    "animate",
)
_RANK = {t: i for i, t in enumerate(ORDER)}


def _worker_init(logs, level: int) -> None:
    """A pipeline worker: its log records go to the parent (ringsumo.progress.from_workers), and one thread
    for the compiled core. The workers already keep the cores busy; a batched loss spreading over both cores
    as well oversubscribes them (docs/benchmarks.md)."""
    import numba

    ignore_sigint()
    worker_init(logs, level)
    numba.set_num_threads(1)


def _run_tasks(cfg: PipelineConfig, out: Path, workers: int, done: dict) -> None:
    """Every task of TASKS, each once the tasks it needs are done; results into ``done`` as they finish (an
    interrupt leaves there what finished, and stops the running ones at once). Counted here, in the parent."""
    with Task(_log, "pipeline", len(TASKS), "tasks") as task:
        if workers <= 1:
            while (name := _next(done, ())) is not None:
                fn, needs = TASKS[name]
                done[name] = fn(cfg, out, *(done[n] for n in needs))
                task.update(len(done), f"pipeline: {name} done ({len(done)}/{len(TASKS)} tasks)")
            return
        ctx = multiprocessing.get_context("spawn")  # fresh interpreters: no libsumo state is forked
        with from_workers(ctx) as logs:
            _in_pool(cfg, out, workers, done, ctx, logs, task)


def _next(done: dict, started) -> str | None:
    """The first task by ORDER that is neither started nor done and whose needs are done; None if there is none."""
    ready = [t for t, (_, needs) in TASKS.items() if t not in done and t not in started and set(needs) <= done.keys()]
    return min(ready, key=_RANK.__getitem__, default=None)


def _in_pool(cfg: PipelineConfig, out: Path, workers: int, done: dict, ctx, logs, task: Task) -> None:
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=logs)
    futures: dict = {}
    try:
        while len(done) < len(TASKS):
            # no more tasks submitted than workers: the pool's queue would hand them out in submission order,
            # and a task that becomes ready later (a stress setting) could not go before one queued earlier
            while len(futures) - len(done) < workers and (name := _next(done, futures)) is not None:
                fn, needs = TASKS[name]
                futures[name] = ex.submit(fn, cfg, out, *(done[n] for n in needs))
            finished, _ = wait([f for k, f in futures.items() if k not in done], return_when=FIRST_COMPLETED)
            for name, f in futures.items():
                if f in finished:
                    done[name] = f.result()
                    task.update(len(done), f"pipeline: {name} done ({len(done)}/{len(TASKS)} tasks)")
    except KeyboardInterrupt:
        for name, f in futures.items():  # keep what finished, then stop the running ones at once
            if f.done() and not f.cancelled() and f.exception() is None:
                done[name] = f.result()
        terminate_children()
        raise
    finally:
        ex.shutdown(cancel_futures=True)


def run_pipeline(
    out,
    quick: bool = False,
    progress: bool = False,
    workers: int = 2,
    method: str = jobs.DEFAULT_METHOD,
    budget: int | None = None,
    seed: int = 0,
) -> int:
    """Run the stages; with workers > 1 they share a process pool (the transfer to SUMO waits for Table 1,
    the ring-road transfer for sumo-twin's optimised parameters). Progress through the ``ringsumo.pipeline``
    logger (``progress``: on stderr, ringsumo.progress.shown), the workers' in this process."""
    with shown(progress):
        return _run_pipeline(out, PipelineConfig(quick=quick, method=method, budget=budget, seed=seed), workers)


def _write_config(cfg: PipelineConfig, d: Path) -> None:
    write_json(
        d / "config.json",
        {
            **jobs.code_record(),
            "quick": cfg.quick,
            "method": cfg.method,
            "budget": cfg.budget,
            "seed": cfg.seed,
            "scenarios": {n: cfg.scenario(n).to_dict() for n in ("paper", "sumo-twin", "road")},
            "controllers": {c: {"x0": CONTROLLERS[c].x0, "bounds": CONTROLLERS[c].bounds} for c in OPTIMISED},
        },
    )
    for name in ("paper", "sumo-twin", "road"):
        atomic_write_text(d / f"scenario_{name}.toml", cfg.scenario(name).to_toml())


def run_stages(out, cfg: PipelineConfig, workers: int = 2) -> PipelineRun:
    """Every stage into ``out``: config.json and the scenarios first, report.md and results.json last. An
    interrupt writes those of the stages that finished (marked interrupted), then passes on."""
    t0 = time.perf_counter()
    with OutputDir(out) as od:
        d = od.path
        _write_config(cfg, d)
        interrupted = None
        done: dict[str, Any] = {}
        try:
            _run_tasks(cfg, d, workers, done)
        except KeyboardInterrupt as e:
            interrupted = e
        run = PipelineRun(
            quick=cfg.quick,
            stages={s.name: s.result(cfg, d, done) for s in REGISTRY if s.recorded and s.ready(done)},
            judged=STAGES,
            wall_s=time.perf_counter() - t0,
            interrupted=interrupted is not None,
            interrupted_by=signal_name(interrupted) if interrupted is not None else None,
        )
        atomic_write_text(d / "report.md", report_md(run))
        write_results(d, run.to_json())
    if interrupted is not None:
        raise interrupted  # the output holds the finished stages; the command still exits as interrupted
    return run


def _run_pipeline(out, cfg: PipelineConfig, workers: int) -> int:
    run = run_stages(out, cfg, workers)
    for k in STAGES:
        print(run.stages[k].table_md)
        print()
    print(f"wrote {out}/report.md ({run.wall_s:.1f} s)")
    failed = [k for k in STAGES if not run.stages[k].passed]
    for k in failed:
        print(f"stage {k} FAILED: " + "; ".join(run.stages[k].failures), file=sys.stderr)
    return 1 if failed else 0
