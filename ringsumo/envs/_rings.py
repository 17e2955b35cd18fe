"""What every environment of ringsumo.envs shares: the configuration, the episodes of B rings stepped by one
compiled call (ringsumo.envs._kernels.env_step), the observations and the rewards. RingEnv is B = 1, the
vector environment B = num_envs, the PettingZoo environment one ring whose AVs are the agents; the SUMO
backend replaces only the stepping (ringsumo.envs.sumo_backend).

An episode. ``reset(seed)`` draws a warm-up seed w from the environment's generator (seeded by ``seed``):
uniformly among 0 .. warmup_seeds - 1 (the bank of K = warmup_seeds warm-ups, default WARMUP_SEEDS), or among
all 63-bit integers with ``warmup_seeds=None``. Warm-up seed w fixes the warm-up's perturbation, drawn from
``numpy.random.default_rng(w)``: the perturbed vehicle uniformly among all, its position and speed offsets
the scenario's perturb_position and perturb_speed times U(0.5, 1) each (:func:`perturbed`). The human-only
warm-up (scenario.warmup_steps, the internal simulator's own, ringsumo.ring.warmup_rollout) then forms the
wave, the AVs are placed by the scenario's rule (tail-of-jam: at the end of the jam, so which vehicle it is
depends on the perturbation), and the horizon's horizon_steps steps are the episode: truncated after them,
terminated at once when a gap is <= 0 (a collision). A road has no perturbation (its leader's profile is the
disturbance): its episodes do not depend on the seed.

Cut-ins (the scenario's ``cut_ins`` > 0, ringsumo.cut_ins): every episode draws its own events from the
reset's generator, after the warm-up seed: a seed (kept in RingBatch.cut_in_seed), from which
ringsumo.cut_ins.draw gives ``cut_ins`` events per AV at distinct steps of the episode, with the scenario's
gap and speed distributions. At an event's step the AV's leader jumps back into its gap, as in the
internal horizon (the same kernel code: an episode equals the horizon's run under the same events, to the bit).
Humans with an action step (a reaction time: the ``sumo-ballistic`` flavour with
``[sumo] action_step_length``) hold their accelerations between decisions; the environment keeps them from
step to step and starts each episode from the warm-up's.

The warm-up's end state (and the AVs placed on it) depends only on the perturbed scenario, so it is computed
once per process and kept in memory (:func:`episode_start`, keyed by the perturbed scenario without the
fields the warm-up does not read, ringsumo.ring.warmup_key): the first reset that draws a warm-up seed runs the
warm-up, every later one copies its end state. The episode that follows is the same to the bit either way
(tests/test_envs.py).

Rewards (``reward=``):

- ``"desired-velocity"`` (default): Flow's wave-attenuation reward with a headway term and a collision
  penalty. r = max(|v*| - |v - v*|, 0) / |v*| - headway_weight * c_h, with v the speeds of all vehicles, v*
  the vector of target_speed [m/s] (default: the scenario's equilibrium speed) and |.| the Euclidean norm (1
  when every vehicle drives at the target, 0 at or beyond a distance |v*|); c_h = the mean over the AVs of
  max(1 - h / headway_min, 0), h = gap / speed [s] the AV's time headway (no cost at a standstill), so the
  term lies in [-headway_weight, 0] and is 0 while every AV keeps headway_min or more (Flow's merge
  environment's form). The step that ends in a collision gives r = -collision_penalty instead.
- ``"loss"``: the paper's loss (ringsumo.optimizer.loss), negated, step by step. Its terms are
  l(s_t) = sum_i (v_i,t - vbar_i)^2 - vbar_i + P(gap_i,t) with vbar_i the mean over the whole horizon, which
  is not known at step t; so the reward of step t is the loss's increment, r_t = F_{t-1} - F_t, where F_t is
  the paper's loss of the states 0 .. t (vbar_i taken over those states; F_{-1} = 0, so the first reward holds
  the start state's terms too). By
  F_t = sum_{s<=t} sum_i (v_i,s^2 - v_i,s + P(gap_i,s)) - sum_i S_i,t^2 / (t + 1),  S_i,t = sum_{s<=t} v_i,s,
  it is computed from running sums, and the undiscounted return of a full episode is exactly -F of the
  horizon, what the adjoint minimises (tests/test_envs.py checks it against optimizer.loss.objective). The
  reward depends on the running sums S, not only on the observation; a collision costs the loss's own gap
  penalty P (headway_weight and collision_penalty do not apply). PPO does not learn from it
  (docs/results/rl.md): it is for comparing with the adjoint.

Observations (``obs=``), float32:

- ``"local"``: for each AV in index order its own speed / v_scale, its gap / gap_scale and its leader's speed /
  v_scale, (3 k,); v_scale the humans' desired speed human.v0 [m/s], gap_scale the equilibrium spacing
  scenario.spacing [m] (ring length / n on a ring).
- ``"global"``: every vehicle's speed / v_scale, then every gap / gap_scale, (2 n,).

The action: each AV's acceleration command [m/s^2], a Box (k,) within ``accel_bounds`` (default the AV
controllers' clamp, ringsumo.models.controllers.IDM_A_MIN .. IDM_A_MAX), stepped by the flavour exactly as an
AV's controller output is (the kernels replace the controller's value by the command). With ``safety=True``
(the scenario's ``safety`` field, ringsumo.models.safety) the command is first capped by the safety layer, as
a controller's output is: min(command, cap(gap, speed, leader speed)), with the scenario's safety_decel,
safety_gap and safety_tau.

Every option, its unit and default: :meth:`EnvConfig.make`.
"""

from __future__ import annotations

import inspect
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from .. import cut_ins as cut_ins_mod
from .. import soa
from .._jit import cores, over_rings, specialised
from ..errors import ConfigError
from ..models.controllers import IDM_A_MAX, IDM_A_MIN
from ..models.idm import ACTION
from ..ring import RingSystem, place_avs, warmup_key, warmup_rollout
from ..scenario import Scenario, load_scenario
from . import _kernels

OBSERVATIONS = ("local", "global")
REWARDS = ("desired-velocity", "loss")
PERTURB_SCALE = (0.5, 1.0)  # the warm-up's perturbation: the scenario's offsets times U(0.5, 1) [-]
WARMUP_SEEDS = 64  # the default bank of warm-up seeds a reset draws from (see the module docstring)
# the defaults of the desired-velocity reward's safety terms (EnvConfig.make documents them)
HEADWAY_MIN = 1.0  # [s] Flow's merge environment's t_min
HEADWAY_WEIGHT = 0.1  # [-] Flow's merge environment's eta2
COLLISION_PENALTY = 100.0  # [-] a hundred steps' best reward
# below this the thread pool's start costs more than sharing the rings saves; on a machine whose cores are busy
# with other work the parallel step is slower at any size (benchmarks/bench_envs.py): make_vec(parallel=False)
PARALLEL_MIN_RINGS = 64


@dataclass(frozen=True)
class EnvConfig:
    """An environment's settings, checked once (one-line ConfigError naming the field); every environment of
    ringsumo.envs takes them as keywords (:meth:`make` documents each)."""

    scenario: Scenario
    obs: str = "local"
    reward: str = "desired-velocity"
    accel_low: float = IDM_A_MIN  # [m/s^2] the action's lower bound
    accel_high: float = IDM_A_MAX  # [m/s^2] its upper bound
    target_speed: float = math.nan  # [m/s] desired-velocity reward's target; nan: the equilibrium speed
    headway_min: float = HEADWAY_MIN  # [s] the AVs' time headway below which the desired-velocity reward costs
    headway_weight: float = HEADWAY_WEIGHT  # [-] weight of that headway term
    collision_penalty: float = COLLISION_PENALTY  # [-] the desired-velocity reward of the colliding step, negated
    warmup_seeds: int | None = WARMUP_SEEDS  # the bank of warm-up seeds a reset draws from; None: unbounded

    @classmethod
    def make(
        cls,
        scenario: Any = "sumo-twin",
        obs: str = "local",
        reward: str = "desired-velocity",
        accel_bounds=None,
        target_speed=None,
        headway_min: float = HEADWAY_MIN,
        headway_weight: float = HEADWAY_WEIGHT,
        collision_penalty: float = COLLISION_PENALTY,
        safety: bool | None = None,
        warmup_seeds: int | None = WARMUP_SEEDS,
        **unknown: Any,
    ) -> "EnvConfig":
        """The settings, each checked:

        - ``scenario``: a built-in name, a TOML file or a ringsumo.scenario.Scenario (default ``sumo-twin``);
        - ``obs``: ``"local"`` (default; each AV's speed, gap, leader speed) or ``"global"`` (the whole ring);
        - ``reward``: ``"desired-velocity"`` (default) or ``"loss"`` (the module docstring defines both);
        - ``accel_bounds``: (low, high) [m/s^2] of the action's Box, low < 0 < high (default the AV
          controllers' clamp, -7 .. 3);
        - ``target_speed`` [m/s] > 0: the desired-velocity reward's target (default the equilibrium speed);
        - ``headway_min`` [s] >= 0: the AVs' time headway under which the desired-velocity reward's headway
          term costs (default 1 s; 0 turns the term off);
        - ``headway_weight`` [-] >= 0: that term's weight (default 0.1: at most 0.1 a step);
        - ``collision_penalty`` [-] >= 0: the step that collides rewards -collision_penalty (default 100, a
          hundred steps' best reward);
        - ``safety``: True runs the AVs' commands through the safety layer (the scenario's ``safety`` field,
          ringsumo.models.safety), False not; None (default) keeps the scenario's own;
        - ``warmup_seeds``: K >= 1, the bank of warm-up seeds 0 .. K - 1 a reset draws from (default 64;
          each one's end state is computed once per process), or None: any 63-bit seed (a new warm-up nearly
          every reset)."""
        if unknown:
            name = next(iter(unknown))
            raise ConfigError(name, f"is not an environment option; the options are {', '.join(OPTIONS)}")
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
        if sc.human_model == "eidm":  # (a start state would have to carry their memory: ringsumo.models.eidm)
            raise ConfigError(
                "scenario.sumo.human_model",
                "the environments do not run EIDM humans (an episode's start would need what they remember); "
                "use idm or krauss",
            )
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
        for name, value, unit in (
            ("headway_min", headway_min, "s"),
            ("headway_weight", headway_weight, ""),
            ("collision_penalty", collision_penalty, ""),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.0 <= value < math.inf):
                raise ConfigError(name, f"must be a finite number >= 0{' ' + unit if unit else ''} (got {value!r})")
        if safety is not None:
            if not isinstance(safety, bool):
                raise ConfigError("safety", f"must be True, False or None (the scenario's own) (got {safety!r})")
            sc = sc.replace(safety=safety)
        if warmup_seeds is not None and (
            isinstance(warmup_seeds, bool) or not isinstance(warmup_seeds, (int, np.integer)) or warmup_seeds < 1
        ):
            raise ConfigError("warmup_seeds", f"must be an integer >= 1 or None (got {warmup_seeds!r})")
        return cls(
            sc,
            obs,
            reward,
            lo,
            hi,
            target,
            float(headway_min),
            float(headway_weight),
            float(collision_penalty),
            None if warmup_seeds is None else int(warmup_seeds),
        )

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


OPTIONS = tuple(inspect.signature(EnvConfig.make).parameters)[1:-1]  # the keywords make takes, scenario aside


def perturbed(sc: Scenario, rng: np.random.Generator) -> Scenario:
    """The scenario with the warm-up's perturbation drawn from ``rng`` (see the module docstring)."""
    if not sc.geo.periodic:  # an open road: the leader's profile makes the wave
        return sc
    j = int(rng.integers(sc.n_vehicles))
    dx, dv = rng.uniform(*PERTURB_SCALE, size=2)
    return sc.replace(
        perturb_vehicle=j, perturb_position=sc.perturb_position * float(dx), perturb_speed=sc.perturb_speed * float(dv)
    )


def draw_warmup_seed(rng: np.random.Generator, warmup_seeds: int | None) -> int:
    """The warm-up seed a reset draws from its generator: uniform in 0 .. warmup_seeds - 1 (None: 0 .. 2^63 - 1)."""
    return int(rng.integers(2**63 - 1 if warmup_seeds is None else warmup_seeds))


def warmup_scenario(sc: Scenario, warmup_seed: int) -> Scenario:
    """The scenario perturbed as warm-up seed ``warmup_seed`` perturbs it."""
    return perturbed(sc, np.random.default_rng(warmup_seed))


START_CACHE_SIZE = 4096  # end states kept (one is 2 n doubles and the AVs: 41 cars, under 1 kB)
_STARTS: OrderedDict = OrderedDict()  # warmup_key(perturbed scenario) -> episode_start_gaps, least recently used first


def episode_start(psc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, v, AVs) at the horizon's start of the perturbed scenario ``psc``: its human-only warm-up's end state
    and the AVs placed on it, computed once per process and then copied (read-only arrays)."""
    return episode_start_gaps(psc)[:3]


def episode_start_gaps(psc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`episode_start`, the start state's gaps (what a reset hands the ring: computed with the state,
    once, not at every reset) and, for humans with an action step, their held accelerations [m/s^2] at the
    start ((v - v_prev) / dt of the warm-up's last two states, as a horizon's record holds them; (0,) for the
    other human models)."""
    key = warmup_key(psc)
    start = _STARTS.get(key)
    if start is None:
        system = RingSystem.from_scenario(psc)
        if system.form == ACTION:  # the held accelerations too: the last two states' speeds (as Horizon's v_prev)
            X, V = warmup_rollout(psc, record=True)
            x, v = X[-1].copy(), V[-1].copy()
            held = (v - V[-2]) / system.dt if len(V) > 1 else np.zeros_like(v)
        else:
            x, v = warmup_rollout(psc, record=False)
            held = np.zeros(0)
        g = system.gaps(x)
        start = (x, v, np.array(place_avs(psc, v), np.int64), g, held)  # (a copy: frozen below)
        for a in start:
            a.setflags(write=False)
        _STARTS[key] = start
        if len(_STARTS) > START_CACHE_SIZE:
            _STARTS.popitem(last=False)
    else:
        _STARTS.move_to_end(key)
    return start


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

    def __init__(self, cfg: EnvConfig, B: int, parallel: bool | None = None, simd: bool | None = None):
        """``parallel``: share the rings among the cores (None: from PARALLEL_MIN_RINGS rings on). ``simd``:
        False steps the rings one by one even where they could be laid out for SIMD (None: where
        ringsumo.soa.applies; the same numbers either way)."""
        self.cfg, self.B = cfg, int(B)
        sc = cfg.scenario
        self.system = RingSystem.from_scenario(sc)  # humans only: the AVs come in as commands
        self.k, self.n = cfg.n_avs, sc.n_vehicles
        # one record for every step (no controller, no AVs; its leader profile from the horizon's start), without
        # the partials' function value, which the step does not call (numba types a function value in Python on
        # every call)
        # Cut-ins (the scenario's cut_ins per AV over the horizon) are drawn for each episode at its reset into the
        # record's cut_ins[b], in episode steps; before the first reset none fires (step -1)
        events = np.full((sc.cut_in_events(self.k).shape[0], len(cut_ins_mod.COLUMNS)), -1.0)
        self.rings = self.system.rings(np.zeros((self.B, 0, 0)), t0=sc.warmup_steps, cut_ins=events)
        self.rings = self.rings._replace(ctrl_p=None)
        self.cut_in_seed = np.zeros(self.B, np.int64)  # the seed each ring's episode drew its cut-ins from
        safety = sc.safety_numbers
        self.spec = (
            _kernels.LOSS if cfg.reward == "loss" else _kernels.DESIRED_VELOCITY,
            _kernels.LOCAL if cfg.obs == "local" else _kernels.GLOBAL,
            int(sc.horizon_steps),
            float(cfg.target_speed),
            float(cfg.v_scale),
            float(cfg.gap_scale),
            cfg.headway_min,
            cfg.headway_weight,
            cfg.collision_penalty,
            safety is not None,
            *(float(x) for x in safety or (0.0, 0.0, 0.0)),  # the safety layer's (b [m/s^2], s [m], tau [s])
            *self.action_bounds,
        )
        B, n = self.B, self.n
        # the paper's rings, from SOA_MIN_RINGS on, are laid out across rings for SIMD (ringsumo.soa): x, v, G and
        # S are then (B, n) views of (n, B) arrays, which the compiled step takes as they are
        self.soa = soa.applies(self.system.choice, self.rings, B) and simd is not False
        if self.soa:
            XT, VT, GT, ST = (np.zeros((n, B)) for _ in range(4))
            self.x, self.v, self.G, self.S = XT.T, VT.T, GT.T, ST.T
            # the humans' parameters and ring lengths as ringsumo.soa.load lays them out, chunk by chunk of rings
            K, C = -(-B // soa.CHUNK), soa.CHUNK
            hp = np.zeros((K * C, n, 6))
            hp[:B] = self.rings.hp
            hp[B:, :, 0] = 1.0  # (padding beyond the batch: never stepped)
            HP = np.empty((5, n, K * C))
            HP[:4] = hp[..., :4].transpose(2, 1, 0)
            HP[4] = (2.0 * np.sqrt(hp[..., 3] * hp[..., 4])).T
            HP = np.ascontiguousarray(HP.reshape(5, n, K, C).transpose(2, 0, 1, 3))
            L = np.zeros(K * C)
            L[:B] = self.rings.L
            self._soa_in = (HP, L.reshape(K, C), XT, VT, GT, ST)
        else:
            self.x, self.v, self.G = np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, n))
            self.S = np.zeros((B, n))  # running sums of every vehicle's speed, states 0 .. t
        self.av = np.zeros((B, self.k), np.int64)
        self.t = np.zeros(B, np.int64)  # steps taken in the episode
        self.Q = np.zeros(B)  # running sum of sum_i (v^2 - v + P(gap)) over states 0 .. t
        self.F = np.zeros(B)  # the paper's loss of states 0 .. t (0 at the start: see set_state)
        self.obs = np.zeros((B, cfg.obs_size), np.float32)
        self.r, self.term, self.trunc = np.zeros(B), np.zeros(B, bool), np.zeros(B, bool)
        # each ring's mean speed [m/s], minimum gap [m] and the paper's loss of its states 0 .. t, this state
        self.stats = np.zeros((B, 3))
        self.warmup_seed = np.zeros(B, np.int64)  # the warm-up seed each ring's episode started from
        self._starts: dict[int, tuple] = {}  # warm-up seed -> episode_start (skips the key's cost on a repeat)
        self._u = np.zeros((B, self.k))
        self.parallel = (B >= PARALLEL_MIN_RINGS and cores() > 1) if parallel is None else bool(parallel)
        kernel = _kernels.soa_env_step if self.soa else _kernels.env_step
        self._step: Any = kernel[self.system.choice]  # then (after its first call) its specialisation
        self._args: tuple | None = None

    def _out(self):
        return self.spec, self.obs, self.r, self.term, self.trunc, self.stats

    # -- episodes --------------------------------------------------------------------------------------
    def start(self, b: int, rng: np.random.Generator) -> None:
        """A new episode on ring b: a warm-up seed from rng, that warm-up's end state (computed once:
        :func:`episode_start`), the AVs on it, running sums from state 0."""
        self.start_many(np.array([b]), [rng])

    def start_many(self, rows: np.ndarray, rngs) -> None:
        """:meth:`start` of the rings ``rows`` (int array), each with its own generator (rngs[k] for rows[k]),
        their states set at once and accounted by one compiled call (a vector environment's autoresets)."""
        starts = []
        for b, rng in zip(rows, rngs, strict=True):
            w = draw_warmup_seed(rng, self.cfg.warmup_seeds)
            start = self._starts.get(w)
            if start is None:
                start = episode_start_gaps(warmup_scenario(self.cfg.scenario, w))
                if self.cfg.warmup_seeds is not None:  # (a bounded bank: every entry may come again)
                    self._starts[w] = start
            starts.append(start)
            self.warmup_seed[b] = w
            # (drawn after the warm-up seed: an episode without cut-ins draws as before)
            if self.rings.cut_ins.shape[1]:
                self.cut_in_seed[b] = seed = int(rng.integers(2**63 - 1))
                self.rings.cut_ins[b] = self.episode_cut_ins(seed)
        x, v, av, G, held = (np.stack(a) for a in zip(*starts, strict=True))
        self._set_states(np.asarray(rows, np.int64), x, v, av, G, held)

    def episode_cut_ins(self, seed: int) -> np.ndarray:
        """The cut-ins (E, 4) an episode draws from ``seed`` (ringsumo.cut_ins.draw, with the scenario's
        distribution; the columns of ringsumo.cut_ins.COLUMNS, steps counted from the episode's start)."""
        sc = self.cfg.scenario
        return cut_ins_mod.draw(
            sc.cut_ins, self.k, sc.horizon_steps, sc.cut_in_gap, sc.cut_in_gap_sd, sc.cut_in_dv, sc.cut_in_dv_sd, seed
        )

    def set_state(self, b: int, x, v, av) -> None:
        """Ring b at the horizon's start state (x, v) with AVs av (what the SUMO backend hands over)."""
        x = np.asarray(x, float)
        self._set_states(
            np.array([b]), x[None], np.asarray(v, float)[None], np.asarray(av)[None], self.system.gaps(x)[None]
        )

    def _set_states(self, rows: np.ndarray, x, v, av, G, held=None) -> None:
        """Rings ``rows`` at the horizon's start states x, v (len(rows), n), AVs av, gaps G, held accelerations
        ``held`` (humans with an action step; None: none held); running sums from state 0."""
        self.x[rows], self.v[rows], self.av[rows], self.G[rows] = x, v, av, G
        if self.rings.held.shape[1]:
            self.rings.held[rows] = 0.0 if held is None else held
        self.t[rows] = 0
        self.S[rows], self.Q[rows], self.F[rows] = 0.0, 0.0, 0.0
        self.account(rows)
        # reset hands out no reward: the first step's reward carries the start state's terms (F_{-1} = 0)
        self.F[rows] = 0.0

    def account(self, rows) -> None:
        """Rewards, verdicts and observations of rings ``rows`` from their states x, v, G and counters t (set from
        outside: a reset, the SUMO backend): the compiled step's own code."""
        _kernels.account(rows, self.v, self.G, self.av, self.t, self.S, self.Q, self.F, *self._out())

    @property
    def action_bounds(self) -> tuple[float, float]:
        """The action Box's float32 bounds [m/s^2], as the commands (float64) are compared with them."""
        return float(np.float32(self.cfg.accel_low)), float(np.float32(self.cfg.accel_high))

    def in_bounds(self, u) -> bool:
        lo, hi = self.action_bounds
        return bool(u.min() >= lo and u.max() <= hi)  # (NaN fails both)

    def step(self, u) -> bool:
        """Every ring one step under the AVs' commands u (B, k) [m/s^2]; the rewards, verdicts and observations
        land in r, term, trunc and obs. False, with nothing stepped, where a command is outside the action's
        bounds or not a number (checked by the compiled step itself, except on the step that compiles it and
        on the cores' blocks, where Python checks first: no block may step while another refuses)."""
        self._u[:] = u
        args = self._args  # the step's arrays, built once (the step writes into them in place)
        if args is None:
            if self.soa:
                HP, L, XT, VT, GT, ST = self._soa_in
                args = (self.rings, HP, L, XT, VT, self.av, self._u, self.t, GT, ST, self.Q, self.F, *self._out())
            else:
                args = (self.rings, self.x, self.v, self.av, self._u, self.t, self.G, self.S, self.Q, self.F)
                args += self._out()
            self._args = args
        if isinstance(self._step, numba.core.registry.CPUDispatcher):
            if not self.in_bounds(self._u):
                return False
            self._step = specialised(self._step, *args, 0, self.B)  # (makes this step, all rings in this thread)
        elif self.parallel:
            if not self.in_bounds(self._u):
                return False
            over_rings(self._step, self.B, *args, parallel=True, align=soa.CHUNK if self.soa else 1)
        else:  # (the call itself: a step of one ring is a few microseconds)
            return self._step(*args, 0, self.B) == 0
        return True

    # -- what the agent sees ----------------------------------------------------------------------------
    def observe(self, rows=None) -> np.ndarray:
        """(len(rows), obs_size) float32 observations (see the module docstring), a new array."""
        return self.obs.copy() if rows is None else self.obs[rows]

    def info(self, b: int) -> dict:
        mean_speed, min_gap, loss = self.stats[b].tolist()  # (the compiled step's: one conversion for the three)
        return {
            "step": int(self.t[b]),
            "mean_speed": mean_speed,  # [m/s] over every vehicle, this state
            "min_gap": min_gap,  # [m] this state
            "loss": loss,  # the paper's loss of states 0 .. t
            "warmup_seed": int(self.warmup_seed[b]),  # the warm-up this episode started from
        }
