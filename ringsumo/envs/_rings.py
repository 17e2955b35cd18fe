"""What every environment of ringsumo.envs shares: the configuration, the episodes of B rings stepped by one
compiled call (ringsumo.envs._kernels.env_step), the observations and the rewards. RingEnv is B = 1, the
vector environment B = num_envs, the PettingZoo environment one ring whose AVs are the agents; the SUMO
backend replaces only the stepping (ringsumo.envs.sumo_backend).

An episode. ``reset(seed)`` draws the warm-up's perturbation from the environment's generator (seeded by
``seed``): the perturbed vehicle uniformly among all, its position and speed offsets the scenario's
perturb_position and perturb_speed times U(0.5, 1) each. The human-only warm-up (scenario.warmup_steps, the
internal simulator's own, ringsumo.ring.warmup_rollout) then forms the wave, the AVs are placed by the
scenario's rule (tail-of-jam: at the end of the jam, so which vehicle it is depends on the seed), and the
horizon's horizon_steps steps are the episode: truncated after them, terminated at once when a gap is <= 0
(a collision). A road has no perturbation (its leader's profile is the disturbance): its episodes do not
depend on the seed.

Rewards (``reward=``):

- ``"loss"`` (default): the paper's loss (ringsumo.optimizer.loss), negated, step by step. Its terms are
  l(s_t) = sum_i (v_i,t - vbar_i)^2 - vbar_i + P(gap_i,t) with vbar_i the mean over the whole horizon, which
  is not known at step t; so the reward of step t is the loss's increment, r_t = F_{t-1} - F_t, where F_t is
  the paper's loss of the states 0 .. t (vbar_i taken over those states; F_{-1} = 0, so the first reward holds
  the start state's terms too). By
  F_t = sum_{s<=t} sum_i (v_i,s^2 - v_i,s + P(gap_i,s)) - sum_i S_i,t^2 / (t + 1),  S_i,t = sum_{s<=t} v_i,s,
  it is computed from running sums, and the undiscounted return of a full episode is exactly -F of the
  horizon, what the adjoint minimises (tests/test_envs.py checks it against optimizer.loss.objective). The
  reward depends on the running sums S, not only on the observation.
- ``"desired-velocity"``: Flow's wave-attenuation reward, max(|v*| - |v - v*|, 0) / |v*| with v the speeds of
  all vehicles, v* the vector of target_speed [m/s] (default: the scenario's equilibrium speed) and |.| the
  Euclidean norm: 1 when every vehicle drives at the target, 0 at or beyond a distance |v*|, and 0 on a
  collision.

Observations (``obs=``), float32:

- ``"local"``: for each AV in index order its own speed / v_scale, its gap / gap_scale and its leader's speed /
  v_scale, (3 k,); v_scale the humans' desired speed human.v0 [m/s], gap_scale the equilibrium spacing
  scenario.spacing [m] (ring length / n on a ring).
- ``"global"``: every vehicle's speed / v_scale, then every gap / gap_scale, (2 n,).

The action: each AV's acceleration command [m/s^2], a Box (k,) within ``accel_bounds`` (default the AV
controllers' clamp, ringsumo.models.controllers.IDM_A_MIN .. IDM_A_MAX), stepped by the flavour exactly as an
AV's controller output is (the kernels replace the controller's value by the command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from .._jit import cores, over_rings, specialised
from ..errors import ConfigError
from ..models.controllers import IDM_A_MAX, IDM_A_MIN
from ..ring import RingSystem, place_avs, warmup_rollout
from ..scenario import Scenario, load_scenario
from . import _kernels

OBSERVATIONS = ("local", "global")
REWARDS = ("loss", "desired-velocity")
PERTURB_SCALE = (0.5, 1.0)  # the warm-up's perturbation: the scenario's offsets times U(0.5, 1) [-]
# below this the thread pool's start costs more than sharing the rings saves; on a machine whose cores are busy
# with other work the parallel step is slower at any size (benchmarks/bench_envs.py): make_vec(parallel=False)
PARALLEL_MIN_RINGS = 64


@dataclass(frozen=True)
class EnvConfig:
    """An environment's settings, checked once (one-line ConfigError naming the field)."""

    scenario: Scenario
    obs: str = "local"
    reward: str = "loss"
    accel_low: float = IDM_A_MIN  # [m/s^2] the action's lower bound
    accel_high: float = IDM_A_MAX  # [m/s^2] its upper bound
    target_speed: float = math.nan  # [m/s] desired-velocity reward's target; nan: the equilibrium speed

    @classmethod
    def make(cls, scenario, obs="local", reward="loss", accel_bounds=None, target_speed=None) -> "EnvConfig":
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
        if obs not in OBSERVATIONS:
            raise ConfigError("obs", f"must be one of {', '.join(OBSERVATIONS)} (got {obs!r})")
        if reward not in REWARDS:
            raise ConfigError("reward", f"must be one of {', '.join(REWARDS)} (got {reward!r})")
        lo, hi = (IDM_A_MIN, IDM_A_MAX) if accel_bounds is None else (float(b) for b in accel_bounds)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0.0 < hi):
            raise ConfigError("accel_bounds", f"must be finite (low, high) m/s^2 with low < 0 < high (got {lo}, {hi})")
        target = sc.equilibrium_speed if target_speed is None else float(target_speed)
        if not (math.isfinite(target) and target > 0):
            raise ConfigError("target_speed", f"must be a speed > 0 m/s (got {target_speed!r})")
        return cls(sc, obs, reward, lo, hi, target)

    @property
    def n_avs(self) -> int:
        sc = self.scenario
        if sc.av_placement == "indices":
            return len(sc.av_indices)
        return 1 if sc.av_placement == "tail-of-jam" else sc.n_av

    @property
    def obs_size(self) -> int:
        return 3 * self.n_avs if self.obs == "local" else 2 * self.scenario.n_vehicles

    @property
    def v_scale(self) -> float:
        return self.scenario.human.v0

    @property
    def gap_scale(self) -> float:
        return self.scenario.spacing


def perturbed(sc: Scenario, rng: np.random.Generator) -> Scenario:
    """The scenario with the warm-up's perturbation drawn from ``rng`` (see the module docstring)."""
    if not sc.geo.periodic:  # an open road: the leader's profile makes the wave
        return sc
    j = int(rng.integers(sc.n_vehicles))
    dx, dv = rng.uniform(*PERTURB_SCALE, size=2)
    return sc.replace(
        perturb_vehicle=j, perturb_position=sc.perturb_position * float(dx), perturb_speed=sc.perturb_speed * float(dv)
    )


def check_action(action, k: int, low: float, high: float, batch: int | None = None) -> np.ndarray:
    """The action as an array (k,) or (batch, k) of numbers, or one ValueError that says what is wrong with it.
    (Fast on the usual input, an array of the right shape: this runs every step.)"""
    want = (k,) if batch is None else (batch, k)
    a = action
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"action must be an array of shape {want} of accelerations [m/s^2]") from None
    if a.shape != want:
        raise ValueError(f"action must have shape {want} (each AV's acceleration [m/s^2]), got {a.shape}")
    lo, hi = a.min(), a.max()  # NaN propagates into both
    if not (lo >= np.float32(low) and hi <= np.float32(high)):  # the Box's own float32 bounds
        if np.isnan(lo) or np.isnan(hi) or not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError("action must be finite accelerations [m/s^2], got NaN or inf")
        raise ValueError(f"action must lie in the action space [{low:g}, {high:g}] m/s^2, got {lo:g} .. {hi:g}")
    return a


class RingBatch:
    """B rings of one scenario, each in its own episode: state, AVs, step counter, the reward's running sums, and
    what the last step gave (obs, reward, verdicts), all written by the compiled step (ringsumo.envs._kernels)."""

    def __init__(self, cfg: EnvConfig, B: int, parallel: bool | None = None):
        """``parallel``: share the rings among the cores (None: from PARALLEL_MIN_RINGS rings on)."""
        self.cfg, self.B = cfg, int(B)
        sc = cfg.scenario
        self.system = RingSystem.from_scenario(sc)  # humans only: the AVs come in as commands
        self.k, self.n = cfg.n_avs, sc.n_vehicles
        # one record for every step (no controller, no AVs; its leader profile from the horizon's start), without
        # the partials' function value, which the step does not call (numba types a function value in Python on
        # every call)
        self.rings = self.system.rings(np.zeros((self.B, 0, 0)), t0=sc.warmup_steps)._replace(ctrl_p=None)
        self.spec = (
            _kernels.LOSS if cfg.reward == "loss" else _kernels.DESIRED_VELOCITY,
            _kernels.LOCAL if cfg.obs == "local" else _kernels.GLOBAL,
            int(sc.horizon_steps),
            float(cfg.target_speed),
            float(cfg.v_scale),
            float(cfg.gap_scale),
        )
        B, n = self.B, self.n
        self.x, self.v, self.G = np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, n))
        self.av = np.zeros((B, self.k), np.int64)
        self.t = np.zeros(B, np.int64)  # steps taken in the episode
        self.S = np.zeros((B, n))  # running sums of every vehicle's speed, states 0 .. t
        self.Q = np.zeros(B)  # running sum of sum_i (v^2 - v + P(gap)) over states 0 .. t
        self.F = np.zeros(B)  # the paper's loss of states 0 .. t (0 at the start: see set_state)
        self.obs = np.zeros((B, cfg.obs_size), np.float32)
        self.r, self.term, self.trunc = np.zeros(B), np.zeros(B, bool), np.zeros(B, bool)
        self.stats = np.zeros((B, 2))  # each ring's mean speed [m/s] and minimum gap [m], this state
        self._u = np.zeros((B, self.k))
        self.parallel = (B >= PARALLEL_MIN_RINGS and cores() > 1) if parallel is None else bool(parallel)
        self._step: Any = _kernels.env_step[self.system.choice]  # then (after its first call) its specialisation
        self._args: tuple | None = None

    def _out(self):
        return self.spec, self.obs, self.r, self.term, self.trunc, self.stats

    # -- episodes --------------------------------------------------------------------------------------
    def start(self, b: int, rng: np.random.Generator) -> None:
        """A new episode on ring b: perturbation from rng, warm-up, AVs placed, running sums from state 0."""
        sc = perturbed(self.cfg.scenario, rng)
        x, v = warmup_rollout(sc, record=False)
        self.set_state(b, x, v, place_avs(sc, v))

    def set_state(self, b: int, x, v, av) -> None:
        """Ring b at the horizon's start state (x, v) with AVs av (what the SUMO backend hands over)."""
        self.x[b], self.v[b] = x, v
        self.av[b] = av
        self.G[b] = self.system.gaps(self.x[b])
        self.t[b] = 0
        self.S[b], self.Q[b], self.F[b] = 0.0, 0.0, 0.0
        self.account(np.array([b]))
        # reset hands out no reward: the first step's reward carries the start state's terms (F_{-1} = 0)
        self.F[b] = 0.0

    def account(self, rows) -> None:
        """Rewards, verdicts and observations of rings ``rows`` from their states x, v, G and counters t (set from
        outside: a reset, the SUMO backend): the compiled step's own code."""
        _kernels.account(rows, self.v, self.G, self.av, self.t, self.S, self.Q, self.F, *self._out())

    def step(self, u) -> None:
        """Every ring one step under the AVs' commands u (B, k) [m/s^2]; the rewards, verdicts and observations
        land in r, term, trunc and obs."""
        self._u[:] = u
        args = self._args  # the step's arrays, built once (the step writes into them in place)
        if args is None:
            args = (self.rings, self.x, self.v, self.av, self._u, self.t, self.G, self.S, self.Q, self.F, *self._out())
            self._args = args
        if isinstance(self._step, numba.core.registry.CPUDispatcher):
            self._step = specialised(self._step, *args, 0, self.B)  # (makes this step, all rings in this thread)
        elif self.parallel:
            over_rings(self._step, self.B, *args, parallel=True)
        else:  # (the call itself: a step of one ring is a few microseconds)
            self._step(*args, 0, self.B)

    # -- what the agent sees ----------------------------------------------------------------------------
    def observe(self, rows=None) -> np.ndarray:
        """(len(rows), obs_size) float32 observations (see the module docstring), a new array."""
        return self.obs.copy() if rows is None else self.obs[rows]

    def info(self, b: int) -> dict:
        return {
            "step": int(self.t[b]),
            "mean_speed": float(self.stats[b, 0]),  # [m/s] over every vehicle, this state
            "min_gap": float(self.stats[b, 1]),  # [m] this state
            "loss": float(self.Q[b] - (self.S[b] @ self.S[b]) / (self.t[b] + 1)),  # the paper's loss, states 0 .. t
        }
