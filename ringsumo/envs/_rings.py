"""What every environment of ringsumo.envs shares: the configuration, the episodes of B rings stepped by one
compiled call (ringsumo.kernels.step_commanded), the observations and the rewards. RingEnv is B = 1, the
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

import numpy as np

from ringsumo.optimizer.loss import PENALTY_GAP, PENALTY_RATE, PENALTY_WEIGHT

from .. import kernels
from ..errors import ConfigError
from ..models.controllers import IDM_A_MAX, IDM_A_MIN
from ..ring import RingSystem, place_avs, warmup_rollout
from ..scenario import Scenario, load_scenario

OBSERVATIONS = ("local", "global")
REWARDS = ("loss", "desired-velocity")
PERTURB_SCALE = (0.5, 1.0)  # the warm-up's perturbation: the scenario's offsets times U(0.5, 1) [-]
PARALLEL_MIN_RINGS = 64  # below this the thread pool's start costs more than sharing the rings saves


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
    if sc.is_road:
        return sc
    j = int(rng.integers(sc.n_vehicles))
    dx, dv = rng.uniform(*PERTURB_SCALE, size=2)
    return sc.replace(
        perturb_vehicle=j, perturb_position=sc.perturb_position * float(dx), perturb_speed=sc.perturb_speed * float(dv)
    )


def penalty(G):
    """The paper's headway penalty P of every gap (optimizer.loss.penalty, on arrays)."""
    G = np.asarray(G)
    out = np.zeros_like(G)
    close = G < PENALTY_GAP
    out[close] = PENALTY_WEIGHT * (np.exp(-PENALTY_RATE * math.log(2.0) * (G[close] - PENALTY_GAP)) - 1.0)
    return out


def check_action(action, k: int, low: float, high: float, batch: int | None = None) -> np.ndarray:
    """The action as float64 (k,) or (batch, k), or one ValueError that says what is wrong with it."""
    want = (k,) if batch is None else (batch, k)
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"action must be an array of shape {want} of accelerations [m/s^2]") from None
    if a.shape != want:
        raise ValueError(f"action must have shape {want} (each AV's acceleration [m/s^2]), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action must be finite accelerations [m/s^2], got NaN or inf")
    if np.any(a < np.float32(low)) or np.any(a > np.float32(high)):  # the Box's own float32 bounds
        raise ValueError(
            f"action must lie in the action space [{low:g}, {high:g}] m/s^2, got {a.min():g} .. {a.max():g}"
        )
    return a


class RingBatch:
    """B rings of one scenario, each in its own episode: state, AVs, step counter and the reward's running sums."""

    def __init__(self, cfg: EnvConfig, B: int):
        self.cfg, self.B = cfg, int(B)
        sc = cfg.scenario
        self.system = RingSystem.from_scenario(sc)  # humans only: the AVs come in as commands
        self.k, self.n = cfg.n_avs, sc.n_vehicles
        # one record for every step (no controller, no AVs; its leader profile from the horizon's start)
        self.rings = self.system.rings(np.zeros((self.B, 0, 0)), t0=sc.warmup_steps)
        self.x = np.zeros((self.B, self.n))
        self.v = np.zeros((self.B, self.n))
        self.G = np.zeros((self.B, self.n))
        self.av = np.zeros((self.B, self.k), np.int64)
        self.t = np.zeros(self.B, np.int64)  # steps taken in the episode
        self.S = np.zeros((self.B, self.n))  # running sums of every vehicle's speed, states 0 .. t
        self.Q = np.zeros(self.B)  # running sum of sum_i (v^2 - v + P(gap)) over states 0 .. t
        self.F = np.zeros(self.B)  # the paper's loss of states 0 .. t (0 at the start: see set_state)
        self._u = np.zeros((self.B, self.k))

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
        self.S[b] = 0.0
        self.Q[b] = 0.0
        self._accumulate(np.array([b]))
        # reset hands out no reward: the first step's reward carries the start state's terms (F_{-1} = 0)
        self.F[b] = 0.0

    def _accumulate(self, rows) -> np.ndarray:
        """Add state t of rings ``rows`` to the running sums; return F_{t-1} - F_t (the loss reward)."""
        v, G = self.v[rows], self.G[rows]
        self.S[rows] += v
        self.Q[rows] += (v * v - v + penalty(G)).sum(axis=1)
        F = self.Q[rows] - (self.S[rows] ** 2).sum(axis=1) / (self.t[rows] + 1)
        r = self.F[rows] - F
        self.F[rows] = F
        return r

    def step(self, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every ring one step under the AVs' commands u (B, k) [m/s^2]: (reward, terminated, truncated) (B,)."""
        self._u[:] = u
        step = kernels.step_commanded_parallel if self.B >= PARALLEL_MIN_RINGS else kernels.step_commanded
        step(self.rings, self.x, self.v, self.av, self._u, self.t, self.G)
        return self.after_step()

    def after_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step counters, running sums and verdicts once x, v, G hold the new states."""
        self.t += 1
        every = np.arange(self.B)
        r_loss = self._accumulate(every)
        terminated: np.ndarray = np.asarray((self.G <= 0.0).any(axis=1))
        truncated = (self.t >= self.cfg.scenario.horizon_steps) & ~terminated
        if self.cfg.reward == "loss":
            return r_loss, terminated, truncated
        target = self.cfg.target_speed
        top = target * math.sqrt(self.n)
        r = np.maximum(top - np.sqrt(((self.v - target) ** 2).sum(axis=1)), 0.0) / top
        return np.where(terminated, 0.0, r), terminated, truncated

    # -- what the agent sees ----------------------------------------------------------------------------
    def observe(self, rows=None) -> np.ndarray:
        """(len(rows), obs_size) float32 observations (see the module docstring)."""
        rows = np.arange(self.B) if rows is None else np.asarray(rows)
        cfg = self.cfg
        v, G = self.v[rows], self.G[rows]
        if cfg.obs == "global":
            out = np.concatenate([v / cfg.v_scale, G / cfg.gap_scale], axis=1)
        else:
            av = self.av[rows]
            ahead = np.where(av > 0, av - 1, self.n - 1)
            own = np.take_along_axis(v, av, axis=1)
            lead = np.take_along_axis(v, ahead, axis=1)
            gap = np.take_along_axis(G, av, axis=1)
            out = np.stack([own / cfg.v_scale, gap / cfg.gap_scale, lead / cfg.v_scale], axis=2).reshape(len(rows), -1)
        return out.astype(np.float32)

    def info(self, b: int) -> dict:
        return {
            "step": int(self.t[b]),
            "av_indices": self.av[b].copy(),
            "mean_speed": float(self.v[b].mean()),  # [m/s] over every vehicle, this state
            "min_gap": float(self.G[b].min()),  # [m] this state
            "loss": float(self.Q[b] - (self.S[b] ** 2).sum() / (self.t[b] + 1)),  # the paper's loss of states 0 .. t
        }
