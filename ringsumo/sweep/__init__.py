"""``ringsumo sweep FILE.toml``: a grid over penetration x controller x scenario fields, optimised (multi-start,
lockstep-batched) or evaluated at given parameters, optionally validated in SUMO; local process pool or Dask.

Part of the CLI layer. The sweep file:

    [sweep]
    scenario = "sumo-twin"          # built-in or TOML file: the base of every point
    controllers = ["fs", "idm"]     # any with parameters, as for --controller: built-in, installed, module:attr
    n_av = [1, 2, 4, 8]             # AVs per ring (penetration = n_av / n_vehicles)
    av_placement = "even"           # even | random (av_seed) | tail-of-jam (one AV; with more, even)
    mode = "optimize"               # optimize | evaluate
    method = "multistart"           # multistart: L-BFGS-B from `starts` points | global: CMA-ES, then L-BFGS-B
                                    # ("local", as older files say, is read as multistart)
    starts = 2                      # multistart: the paper's x0 plus random starts, run in lockstep
    budget = 2000                   # global: rollouts per point
    maxiter = 60
    seed = 0
    validate = [1, 4]               # n_av values whose points are also run in SUMO (true: all, false: none)
    workers = 2                     # local processes; or
    scheduler = ""                  # a Dask scheduler address, e.g. "tcp://127.0.0.1:8786"
    robustness = true               # parameters optimised at each grid point, evaluated at the others

    [sweep.grid]                    # any scenario field (dotted for the IDM), a list of values each
    "human.a" = [0.8, 0.9]

    [sweep.params]                  # mode = "evaluate": the parameters of each controller
    fs = [1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 16.4, 1.0]

With ``av_policy = "per-av"`` (in the base scenario or the grid), optimised points give each AV its own
parameters; evaluate-mode parameters are one controller vector, used by every AV.

Results: ``points.jsonl`` (one line per finished point, appended as points finish, so an interrupted sweep
resumes without redoing them), ``points.csv`` (tidy: one row per point with the config that made it),
``robustness.csv`` and the plots. A point that fails is recorded with its error; the sweep goes on.
``SweepTable.read(out)`` reads the points back: ``.plot()`` and ``.to_frame()`` for a notebook.
"""

from .execute import run_point, run_sweep
from .grid import GridPoint, points, scenario_of
from .outputs import SweepTable
from .spec import SweepSpec, load_sweep

__all__ = ["GridPoint", "SweepSpec", "SweepTable", "load_sweep", "points", "run_point", "run_sweep", "scenario_of"]
