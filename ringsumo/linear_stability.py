"""Linear stability of a scenario's uniform flow: why a ring or a platoon forms a wave, and what a controller
does to it. No SUMO: the simulator's own compiled partials, linearised at the equilibrium. (The module is
``linear_stability``: ``ringsumo.stability`` is the API's function, ringsumo.api.)

**Equilibrium.** Every vehicle drives at one speed v_e with zero acceleration. A human's gap is the IDM's
s_h(v) = (s0 + v T) / sqrt(1 - (v / v0)^delta) (both IDM forms: at equal speeds SUMO's max(0, .) is
inactive). An AV's equilibrium gaps at speed v (:func:`av_gaps`: its controller's, ``ControllerSpec.equilibria``,
ringsumo.models.equilibrium; checked against the compiled acceleration, which must vanish there):

- ``none``: the AV drives as a human.
- ``idm`` (v0, T, s0, a, b): the IDM's gap with the AV's parameters (and the humans' delta), for v < v0.
- ``fs`` (FollowerStopper): below U its command equals the leader's speed at the one gap dx2 (the start of
  its third region, where v_cmd = min(v_l, U)): s = dx2, which needs dx1 <= dx2 < dx3. At v = U every gap
  >= max(dx1, dx2) commands U. Above U none. The gap dx2 is a boundary of its piecewise law: the one-sided
  derivative taken is that of the region above it, the branch the compiled partials take at gap = dx2 (the
  analysis nudges the computed gap onto that side by an ulp); below it the gap gain is U-independent.
- ``linear``: below v_max its range policy gives s = s_jam + v / kappa (kappa > 0); at v = v_max every gap
  beyond that; above v_max none.
- ``pi``: its target speed U + v_catch clip((gap - g_l)/(g_u - g_l), 0, 1) equals v: at v = U any gap in
  [dxs_min, g_l], between U and U + v_catch the one gap where the ramp gives v, at U + v_catch every gap
  >= g_u. Below U the only equilibria are gaps <= dxs_min at any speed, where PI copies its leader's speed:
  no isolated equilibrium; refused.
- an external controller: its ExternalController's ``equilibria``, where it gives one; else refused.
- any other (``mlp``): no definition; refused.

On a ring the gaps must fill it: sum_i s_i = L - n * vehicle_length. The speed solves that (bisection on a
residual that is monotone in v); where an AV's gaps form an interval, the AVs share what the humans leave.
On a road the leader drives at v_eq and every follower sits at its gap at v_eq.

**Jacobian of one step.** With s = (x, v), a_i = f_i(gap_i, v_i, v_ref(i)), gap_i = x_ref - x_i + c, the
flavour's step x' = X(x, v, a), v' = V(v, a) has partials (alpha, beta, gamma, eps) = (dx'/dv, dv'/dv,
dx'/da, dv'/da) (``ringsumo.dynamics.vjp_coeffs``, whose transpose the adjoint pulls backwards) and the
acceleration's (f_gap, f_v, f_vref) are ``ringsumo.kernels.accel_partials``, the same compiled code the
adjoint stores. So, per vehicle i with reference r,

    dx_i'/dx_i = 1 - gamma f_gap,  dx_i'/dx_r = gamma f_gap,  dx_i'/dv_i = alpha + gamma f_v,
    dx_i'/dv_r = gamma f_vref,     dv_i'/dx_i = -eps f_gap,   dv_i'/dx_r = eps f_gap,
    dv_i'/dv_i = beta + eps f_v,   dv_i'/dv_r = eps f_vref.

The gaps are those of the plain ring (or road): SUMO's lane arithmetic changes them at rounding level, and
its second candidate leader (the next lane's last car) is, in uniform flow, the leader itself or farther.

On a ring the translation of every vehicle is an eigenvector of eigenvalue 1 (and 0 in continuous time);
it is no dynamics and is removed (the map on positions modulo a common shift). The growth rate of the least
stable mode is ln|mu| / dt [1/s] over the other eigenvalues mu; ``stable`` when it is <= STABLE_TOL.
The continuous counterpart of all three flavours is x' = v, v' = a: its Jacobian [[0, I], [F_x, F_v]] gives
the continuous-time eigenvalues (the limit dt -> 0 of (mu - 1)/dt).

**Homogeneous rings** (every vehicle the same partials: no AV, no spread of the humans) are circulant: the
mode exp(i theta j), theta = 2 pi m / n, reduces the map to a 2x2 block per m, whose eigenvalues are exact.
A ring of more than LOOP_MIN_N vehicles of few kinds (identical humans and a few AVs) is solved through its
loop transfer (:func:`loop_eigenvalues`; each mode's number of waves is the one of the homogeneous ring's mode
it is followed from, 0 for the modes localised on an AV), where its roots can be vouched for. Otherwise the
(2n - 1)-square Jacobian is solved densely (O(n^3): see benchmarks/bench_stability.py), and the wave number
of a mode is the dominant spatial Fourier component of its speed eigenvector.

**Road.** The platoon is a chain: each follower's transfer from its leader's (x, v) to its own, at
z = exp(i omega dt), is (zI - D_i)^-1 C_i; the leader's position follows its speed by the flavour's step
(prescribed speeds: a_0 = (v_0' - v_0) / dt). The head-to-tail |G(omega)| = |V_last / V_leader| is their
product; its maximum over omega is the largest amplification (above 1: the platoon is not string stable).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels
from .errors import ConfigError
from .models.controllers import CONTROLLERS, EXTERNAL, get_controller
from .models.equilibrium import Equilibria
from .ring import Ring, RingSystem, place_avs, resolve_params, warmup
from .scenario import Scenario

STABLE_TOL = 1e-9  # [1/s]: growth rates within this of 0 are rounding (a marginal mode), counted as stable
EQUILIBRIUM_RESIDUAL_TOL = 1e-8  # [m/s^2]: the compiled acceleration at the equilibrium must vanish to this
NUDGE_ATTEMPTS = 64  # [-] ulp steps that bring an AV's computed gap onto its equilibrium gap or above
HOMOGENEOUS_RTOL = 1e-9  # [-] partials this close are one vehicle's (rounding of the gaps); the circulant
# eigenvalues then differ from the dense ones by about as much
N_FREQUENCIES = 400  # points of |G(omega)| on a road, log-spaced up to the step's Nyquist frequency pi / dt
OMEGA_MIN = 1e-3  # [rad/s] lowest frequency of |G|


# -- the equilibrium ---------------------------------------------------------------------------------------
def human_gaps(hp, v: float) -> np.ndarray:
    """The IDM's equilibrium gaps [m] at speed v [m/s] for rows (v0, T, s0, a, b, delta) of hp (m, 6); inf
    where v >= v0."""
    hp = np.atleast_2d(hp)
    rest = 1.0 - (v / hp[:, 0]) ** hp[:, 5]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rest > 0, (hp[:, 2] + hp[:, 1] * v) / np.sqrt(np.maximum(rest, 0.0)), np.inf)


NO_AV = "no AV: every vehicle at the IDM's equilibrium gap"  # the definition where no AV is controlled


def equilibria_of(controller: str) -> Equilibria:
    """The controller's uniform-flow equilibrium (ControllerSpec.equilibria); a one-line ConfigError where it
    defines none."""
    eq = get_controller(controller).equilibria
    if eq is None:
        defined = ["none", *(name for name, spec in CONTROLLERS.items() if spec.equilibria is not None)]
        raise ConfigError("controller", f"'{controller}' has no defined equilibrium (defined for {', '.join(defined)})")
    return eq


def av_gaps(controller: str, p: np.ndarray, delta: float, v: float) -> tuple[float, float]:
    """(lo, hi) [m]: the gaps at which an AV of ``controller`` (parameters p, the humans' IDM exponent delta)
    is at rest relative to a leader at its own speed v [m/s] (module docstring). lo == hi: one gap; inf/inf:
    none, the speed must be lower; -inf/-inf: none, the speed must be higher."""
    return equilibria_of(controller).gaps(p, delta, v)


@dataclass(frozen=True)
class Equilibrium:
    """The uniform flow the analysis linearises at."""

    speed_mps: float  # every vehicle's speed [m/s]
    gaps_m: np.ndarray  # (n,) each vehicle's gap [m] (a road's leader: kernels.NO_LEADER_GAP)
    av_gap_m: list[float]  # the AVs' gaps [m], in the order of av_indices
    human_gap_m: float  # the mean human gap [m]
    definition: str  # how the AVs' equilibrium is defined (module docstring), one sentence

    def to_json(self) -> dict:
        return {
            "speed_mps": self.speed_mps,
            "human_gap_m": self.human_gap_m,
            "av_gap_m": self.av_gap_m,
            "definition": self.definition,
        }


def _solve_ring_speed(sc: Scenario, hp, av_idx, controller, P) -> tuple[float, list[float]]:
    """(v_e, the AVs' gaps): the ring's uniform flow."""
    n = sc.n_vehicles
    room = sc.length - n * sc.vehicle_length  # [m] the gaps must add up to this
    is_av = np.zeros(n, bool)
    is_av[av_idx] = True
    humans = hp[~is_av]
    delta = [float(hp[i, 5]) for i in av_idx]
    v_top = float(np.min(hp[~is_av, 0])) if humans.size else math.inf
    law = equilibria_of(controller) if len(av_idx) else None  # (None: no AV)
    v_top = min([v_top, *(law.top_speed(P[q]) for q in range(len(av_idx)))]) if law else v_top

    def split(v):
        """(residual [m], the AVs' gaps [m]): what the humans leave beyond the AVs' admissible gaps at v (0
        inside them), and the AVs' gaps, what is left shared by those whose gap is not fixed."""
        left = room - (float(np.sum(human_gaps(humans, v))) if humans.size else 0.0)
        if law is None:
            return left, []
        ivs = [law.gaps(P[q], delta[q], v) for q in range(len(av_idx))]
        lo, hi = sum(i[0] for i in ivs), sum(i[1] for i in ivs)
        residual = left - hi if left > hi else left - lo if left < lo else 0.0
        gaps = [i[0] for i in ivs]
        free = [q for q, i in enumerate(ivs) if i[1] > i[0]] or list(range(len(ivs)))
        extra = left - lo  # to the AVs whose gap is not fixed (all of them: the rounding of a crossing)
        for q in free:
            gaps[q] = min(ivs[q][1], ivs[q][0] + extra / len(free))
        return residual, gaps

    top = v_top * (1.0 - 1e-15) if math.isfinite(v_top) else 100.0
    lo, hi = 0.0, top
    if not split(lo)[0] >= 0:
        raise ConfigError(
            "scenario", f"no uniform flow: the ring ({sc.length:g} m) is too short for its vehicles at rest"
        )
    for _ in range(200):  # the residual falls with v: bisect on its sign
        mid = 0.5 * (lo + hi)
        if split(mid)[0] > 0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 4e-16 * max(1.0, hi):
            break
    # where the AVs' gaps open to an interval (a controller's cap) the crossing is at that speed exactly
    breaks = [b for q in range(len(av_idx)) for b in law.breakpoints(P[q])] if law else []
    candidates = [b for b in breaks if abs(b - lo) <= 1e-9 * max(1.0, b)] + [lo, hi]
    tol = 1e-9 * max(1.0, room) / max(1, n)  # [m]: a continuous crossing's residual at the bisection's end
    for v in candidates:
        r, gaps = split(v)
        if abs(r) <= tol:
            return v, gaps
    left = room - (float(np.sum(human_gaps(humans, lo))) if humans.size else 0.0)
    raise ConfigError(
        "controller",
        f"{controller}: no uniform flow on this ring: at {lo:.6g} m/s the humans leave "
        f"{left / max(1, len(av_idx)):.4g} m per AV, {_why_not(controller, P[0], lo)}",
    )


def _why_not(controller: str, p: np.ndarray, v: float) -> str:
    """Why an AV has no equilibrium near speed v [m/s], for the refusal's one line."""
    law = equilibria_of(controller)
    return law.why_not(p, v) or f"outside the gaps at which it holds its speed ({law.definition})"


def equilibrium(sc: Scenario, controller: str, params, av_idx) -> Equilibrium:
    """The scenario's uniform flow (module docstring) with the AVs av_idx under ``controller`` and params."""
    spec = get_controller(controller)
    if spec.code == EXTERNAL and spec.equilibria is None:
        raise ConfigError("controller", f"'{controller}' is external: its equilibrium is not defined here")
    hp = sc.internal_human_table()  # (the drivers the internal simulator runs: speed factors included)
    n = sc.n_vehicles
    system = RingSystem(
        n, sc.dt, sc.vehicle_length, sc.flavour, Ring(1.0), hp, av_idx, controller, sc.av_policy == "per-av"
    )
    k = len(av_idx) if system.has_controller else 0
    av = np.asarray(av_idx, dtype=np.int64)[:k]
    P = system.layout.expand(params)[0][0] if k else np.zeros((0, 0))
    if sc.geo.driven:  # a road: its leader sets the speed
        assert sc.v_eq is not None
        v = float(sc.v_eq)
        gaps = np.array([kernels.NO_LEADER_GAP, *human_gaps(hp[1:], v)])
        av_gap = []
        for q, i in enumerate(av):
            lo, hi = av_gaps(controller, P[q], float(hp[i, 5]), v)
            if not math.isfinite(lo):
                why = equilibria_of(controller).definition
                raise ConfigError("controller", f"{controller}: no equilibrium at the road's v_eq = {v:g} m/s ({why})")
            gaps[i] = lo  # an interval: its lower end
            av_gap.append(lo)
    else:
        v, av_gap = _solve_ring_speed(sc, hp, av, controller, P)
        gaps = human_gaps(hp, v)
        gaps[av] = av_gap
    humans = np.setdiff1d(np.arange(n), [*av, *sc.geo.driven])
    return Equilibrium(
        speed_mps=v,
        gaps_m=gaps,
        av_gap_m=[float(g) for g in av_gap],
        human_gap_m=float(np.mean(gaps[humans])) if humans.size else math.nan,
        definition=NO_AV if not k else equilibria_of(controller).definition,
    )


# -- the Jacobian ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepPartials:
    """Per vehicle at the equilibrium: the acceleration's partials (kernels.accel_partials) and the step's
    (dynamics.vjp_coeffs), and each vehicle's reference vehicle."""

    a: np.ndarray  # [m/s^2] the acceleration (zero at an equilibrium, to rounding)
    f_gap: np.ndarray  # [1/s^2] da/dgap
    f_v: np.ndarray  # [1/s] da/dv (own speed)
    f_vref: np.ndarray  # [1/s] da/dv_ref (the leader's speed)
    ref: np.ndarray  # int: the vehicle each one reacts to
    alpha: np.ndarray  # [s] dx'/dv
    beta: np.ndarray  # [-] dv'/dv
    gamma: np.ndarray  # [s^2] dx'/da
    eps: np.ndarray  # [s] dv'/da

    def homogeneous(self, rtol: float = HOMOGENEOUS_RTOL) -> bool:
        """Every vehicle the same partials, each following the one ahead: a circulant ring. The gaps are
        differences of positions, so identical vehicles differ in their partials at rounding level."""
        n = self.ref.size
        cols = (self.f_gap, self.f_v, self.f_vref, self.alpha, self.beta, self.gamma, self.eps)
        same = all(np.allclose(c, c[0], rtol=rtol, atol=0.0) for c in cols)
        return same and bool(np.all(self.ref == (np.arange(n) - 1) % n))


def state_at(sc: Scenario, eq: Equilibrium) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] and speeds [m/s] of the equilibrium: vehicle n-1 at 0, each leader a gap and a length ahead."""
    n = sc.n_vehicles
    x = np.zeros(n)
    for i in range(n - 1, 0, -1):
        x[i - 1] = x[i] + eq.gaps_m[i] + sc.vehicle_length
    return x, np.full(n, eq.speed_mps)


def _system(sc: Scenario, controller: str, av_idx) -> RingSystem:
    geometry = sc.geo.kernel_geometry(sc, sc.length, lanes=False)  # (the leader's profile is not read: a = 0)
    return RingSystem.from_scenario(sc, controller, av_idx, geometry=geometry)


def step_partials(sc: Scenario, controller: str, params, av_idx, eq: Equilibrium) -> StepPartials:
    """The compiled partials at the equilibrium. The computed gaps are nudged by ulps onto the equilibrium's
    gaps or above, so that a piecewise controller takes the branch at or above its boundary every time."""
    system = _system(sc, controller, av_idx)
    x, v = state_at(sc, eq)
    rings, x2, v2 = system.kernel_input(x, v, params if system.has_controller else None)
    x, v = x2[0], v2[0]
    n = sc.n_vehicles
    a, g, dg, dv, dvl = (np.empty(n) for _ in range(5))
    ref = np.empty(n, np.int64)
    dP = np.zeros(rings.P.shape[1:])
    law = system.controller.equilibria if system.controlled_avs.size else None
    from_above = law is not None and law.from_above
    for attempt in range(NUDGE_ATTEMPTS):
        kernels.partials_at[system.choice](rings, 0, x, v, a, g, dg, dv, dvl, ref, dP)
        # an equilibrium gap on a boundary of the law's regions (FollowerStopper's dx2) is met from above
        short = [i for i in system.controlled_avs if g[i] < eq.gaps_m[i]] if from_above else []
        if not short:
            break
        if attempt == NUDGE_ATTEMPTS - 1:  # never linearise a piecewise controller on the wrong branch silently
            raise RuntimeError(f"the AVs' gaps {g[short]} stay below their equilibrium {eq.gaps_m[short]}")
        for i in short:  # move its leader forward by the gap's deficit, then an ulp at a time
            j = i - 1 if i > 0 else n - 1
            x[j] = np.nextafter(x[j] + (eq.gaps_m[i] - g[i]) * (attempt == 0), np.inf)
    coeffs = np.array([system.flavour.vjp_coeffs(v[i], a[i], sc.dt) for i in range(n)])
    for d in sc.geo.driven:  # the leader is prescribed: no partials (its state is the input of the chain)
        dg[d] = dv[d] = dvl[d] = 0.0
    worst = float(np.max(np.abs(np.delete(a, sc.geo.driven))))
    if not worst <= EQUILIBRIUM_RESIDUAL_TOL:
        raise ConfigError(
            "controller", f"{controller}: the acceleration at the computed equilibrium is {worst:.3g} m/s^2, not 0"
        )
    return StepPartials(a, dg.copy(), dv.copy(), dvl.copy(), ref.copy(), *(coeffs[:, j].copy() for j in range(4)))


def jacobian(sp: StepPartials) -> tuple[np.ndarray, np.ndarray]:
    """(J, A): the step's Jacobian (2n x 2n, state (x_0..x_n-1, v_0..v_n-1)) and the continuous one."""
    n = sp.ref.size
    i, r = np.arange(n), sp.ref
    J = np.zeros((2 * n, 2 * n))
    A = np.zeros((2 * n, 2 * n))
    J[i, i] = 1.0 - sp.gamma * sp.f_gap
    np.add.at(J, (i, r), sp.gamma * sp.f_gap)
    J[i, n + i] = sp.alpha + sp.gamma * sp.f_v
    np.add.at(J, (i, n + r), sp.gamma * sp.f_vref)
    J[n + i, i] = -sp.eps * sp.f_gap
    np.add.at(J, (n + i, r), sp.eps * sp.f_gap)
    J[n + i, n + i] = sp.beta + sp.eps * sp.f_v
    np.add.at(J, (n + i, n + r), sp.eps * sp.f_vref)
    A[i, n + i] = 1.0
    A[n + i, i] = -sp.f_gap
    np.add.at(A, (n + i, r), sp.f_gap)
    A[n + i, n + i] = sp.f_v
    np.add.at(A, (n + i, n + r), sp.f_vref)
    return J, A


def without_translation(M: np.ndarray) -> np.ndarray:
    """The map on states modulo a common shift of every position (the ring's translation: M t = t or 0):
    coordinates x_i - x_{n-1}, i < n-1, and the speeds; its spectrum is M's less one translation eigenvalue."""
    n = M.shape[0] // 2
    keep = np.r_[0 : n - 1, n : 2 * n]
    Q = M[keep][:, keep].copy()  # S embeds with x_{n-1} = 0; Q subtracts row n-1 from the position rows
    Q[: n - 1] -= M[n - 1, keep][None, :]
    return Q


# -- results -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Transfer:
    """A road's head-to-tail transfer from the leader's speed to the last vehicle's."""

    omega_rad_per_s: np.ndarray  # frequencies [rad/s]
    gain: np.ndarray  # |G(omega)| = |V_last / V_leader| [-]
    max_amplification: float  # max |G| [-]
    at_omega_rad_per_s: float  # where [rad/s]

    @property
    def string_stable(self) -> bool:
        return self.max_amplification <= 1.0 + 1e-12

    def to_json(self) -> dict:
        return {
            "max_amplification": self.max_amplification,
            "at_omega_rad_per_s": self.at_omega_rad_per_s,
            "string_stable": self.string_stable,
            "omega_rad_per_s": self.omega_rad_per_s,
            "gain": self.gain,
        }


@dataclass(frozen=True)
class StabilityResult:
    scenario: str
    controller: str
    params: np.ndarray
    flavour: str
    dt: float  # [s]
    geometry: str
    n_vehicles: int
    av_indices: np.ndarray
    equilibrium: Equilibrium
    eigenvalues: np.ndarray  # complex: the step's, translation removed (ring)
    continuous_eigenvalues: np.ndarray  # complex: of x' = v, v' = a [1/s]
    growth_rate_per_s: float  # ln|mu| / dt of the least stable mode [1/s]
    least_stable_eigenvalue: complex
    continuous_growth_rate_per_s: float  # max Re lambda [1/s]
    wave_number: int  # waves around the ring of the least stable mode (0 on a road)
    method: str  # "circulant", "loop" or "dense"
    transfer: Transfer | None = None  # road only
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def stable(self) -> bool:
        return self.growth_rate_per_s <= STABLE_TOL

    @property
    def wave_number_rad_per_m(self) -> float:
        return 0.0 if self.transfer is not None else 2.0 * math.pi * self.wave_number / self.length_m

    @property
    def length_m(self) -> float:
        return float(self.extra.get("length_m", math.nan))

    def plot(self, kind: str = "eigenvalues"):
        """The figure ``ringsumo stability`` writes, as a matplotlib Figure: ``kind`` "eigenvalues" (one step's
        eigenvalues with the unit circle, and a close-up of the least stable: eigenvalues.png) or, on a road,
        "transfer" (the head-to-tail gain over frequency: transfer.png)."""
        from .plots import stability_figure

        return stability_figure(self, kind)

    def to_frame(self):
        """One step's eigenvalues (``eigenvalues``: the figure's points) as a pandas DataFrame (the "pandas"
        extra), one row each: ``eigenvalue`` (complex), ``modulus`` (|mu|; above 1 the mode grows),
        ``growth_rate_per_s`` (ln|mu| / dt), ``least_stable`` (True for the one ``growth_rate_per_s`` and
        ``wave_number`` describe). Sorted from the least stable down."""
        from .frames import pandas

        mu = np.asarray(self.eigenvalues, dtype=complex)
        order = np.argsort(-np.abs(mu), kind="stable")
        mu = mu[order]
        least = np.zeros(mu.size, dtype=bool)
        least[int(np.argmin(np.abs(mu - self.least_stable_eigenvalue)))] = True
        return pandas().DataFrame(
            {
                "eigenvalue": mu,
                "modulus": np.abs(mu),
                "growth_rate_per_s": np.log(np.abs(mu)) / self.dt,
                "least_stable": least,
            }
        )

    def to_json(self) -> dict:
        def pairs(z):
            return [[float(c.real), float(c.imag)] for c in np.asarray(z)]

        out = {
            "scenario": self.scenario,
            "controller": self.controller,
            "params": [float(p) for p in self.params],
            "flavour": self.flavour,
            "dt": self.dt,
            "geometry": self.geometry,
            "n_vehicles": self.n_vehicles,
            "av_indices": [int(i) for i in self.av_indices],
            "equilibrium": self.equilibrium.to_json(),
            "stable": self.stable,
            "growth_rate_per_s": self.growth_rate_per_s,
            "least_stable_eigenvalue": pairs([self.least_stable_eigenvalue])[0],
            "wave_number": self.wave_number,
            "wave_number_rad_per_m": self.wave_number_rad_per_m,
            "continuous_growth_rate_per_s": self.continuous_growth_rate_per_s,
            "method": self.method,
            "eigenvalues": pairs(self.eigenvalues),
            "continuous_eigenvalues": pairs(self.continuous_eigenvalues),
            "transfer": None if self.transfer is None else self.transfer.to_json(),
            "wall_s": self.wall_s,
        }
        return out


# -- the analysis ----------------------------------------------------------------------------------------
def _circulant(sp: StepPartials) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues of a homogeneous ring by Fourier mode: (discrete (n, 2), continuous (n, 2), mode index m).
    Mode m: x_j ~ exp(i theta j), theta = 2 pi m / n, so a leader j - 1 contributes w = exp(-i theta)."""
    n = sp.ref.size
    m = np.arange(n)
    w = np.exp(-2j * np.pi * m / n)
    g, h, q = sp.f_gap[0], sp.f_v[0], sp.f_vref[0]
    al, be, ga, ep = sp.alpha[0], sp.beta[0], sp.gamma[0], sp.eps[0]
    a11 = 1.0 - ga * g + ga * g * w
    a12 = al + ga * h + ga * q * w
    a21 = -ep * g + ep * g * w
    a22 = be + ep * h + ep * q * w
    disc = np.sqrt((a11 - a22) ** 2 + 4 * a12 * a21 + 0j)
    mu = np.stack([0.5 * (a11 + a22 + disc), 0.5 * (a11 + a22 - disc)], axis=1)
    b = h + q * w  # lambda^2 - b lambda - g (w - 1) = 0
    dl = np.sqrt(b * b + 4 * g * (w - 1.0) + 0j)
    lam = np.stack([0.5 * (b + dl), 0.5 * (b - dl)], axis=1)
    # the translation: m = 0's root at mu = 1 (lambda = 0)
    j = int(np.argmin(np.abs(mu[0] - 1.0)))
    mu[0, j] = np.nan
    lam[0, int(np.argmin(np.abs(lam[0])))] = np.nan
    return mu, lam, m


def _eigenvector(M: np.ndarray, mu: complex) -> np.ndarray:
    """M's eigenvector of eigenvalue mu, by inverse iteration with the sparse M (the shift a hair off mu)."""
    import scipy.sparse as sps
    import scipy.sparse.linalg as spl

    shift = mu + 1e-10 * max(1.0, abs(mu))
    lu = spl.splu(sps.csc_matrix(M - shift * np.eye(M.shape[0]), dtype=complex))
    x = np.ones(M.shape[0], complex)
    for _ in range(3):
        x = lu.solve(x)
        x /= np.linalg.norm(x)
    return x


def _wave_number(vec_v: np.ndarray) -> int:
    """The dominant spatial Fourier component of a mode's speeds, folded to 0 .. n/2."""
    n = vec_v.size
    spec = np.abs(np.fft.fft(vec_v))
    m = int(np.argmax(spec))
    return min(m, n - m)


def transfer_function(sp: StepPartials, dt: float, omega: np.ndarray) -> np.ndarray:
    """G(omega) = V_last / V_leader of a road's chain at z = exp(i omega dt) (complex, shape omega)."""
    n = sp.ref.size
    z = np.exp(1j * omega * dt)
    # the leader: x0' = x0 + alpha v0 + gamma a0 with a0 = (v0' - v0)/dt
    X = (sp.alpha[0] + sp.gamma[0] * (z - 1.0) / dt) / (z - 1.0)
    V = np.ones_like(z)
    for i in range(1, n):
        g, h, q = sp.f_gap[i], sp.f_v[i], sp.f_vref[i]
        al, be, ga, ep = sp.alpha[i], sp.beta[i], sp.gamma[i], sp.eps[i]
        u = g * X + q * V  # the acceleration's response to the leader's (x, v)
        # (z I - D) y = c u,  D = [[1 - ga g, al + ga h], [-ep g, be + ep h]], c = (ga, ep) ... plus its own -g x
        d11, d12, d21, d22 = z - (1.0 - ga * g), -(al + ga * h), ep * g, z - (be + ep * h)
        det = d11 * d22 - d12 * d21
        Xi = (d22 * ga * u - d12 * ep * u) / det
        Vi = (-d21 * ga * u + d11 * ep * u) / det
        X, V = Xi, Vi
    return V


# -- a large ring of few kinds of vehicles: its loop transfer ------------------------------------------------
LOOP_MIN_N = 200  # [-] rings with more vehicles than this, not homogeneous, of few kinds, use the loop solver
LOOP_MAX_KINDS = 16  # [-] distinct (vehicle, follower) pairs the loop solver takes (its cost grows with them)
LOOP_STEPS = 24  # homotopy steps from the homogeneous reference ring to the scenario's
LOOP_NEWTON = 6  # Newton iterations a step (twice as many at the end)
LOOP_TOL = 1e-9  # [-] the roots must satisfy the loop equation and the trace identities to this
LOOP_MAX_MISSING = 12  # [-] roots left after following and the localised ones, found from the power sums


def _loop_residual(z: complex, D, c, k, count) -> float:
    """How far mu = z is from a root of the loop: |prod_j h_j(z) - 1|, through the logs (inf where not finite)."""
    h = _loop_h(np.array([[z]]), D, c, k)[0][0]
    total = np.log(h) @ count
    r = abs(np.exp(1j * total.imag) * np.exp(total.real) - 1.0) if np.isfinite(total) else np.inf
    return float(r) if np.isfinite(r) else np.inf


def _power_traces(M: np.ndarray, p_max: int) -> list[float]:
    """trace(M^p), p = 1 .. p_max, with the sparse M (a ring's Jacobian: each power stays banded)."""
    import scipy.sparse as sps

    Ms = sps.csr_matrix(M)
    P = Ms
    out = [float(P.diagonal().sum().real)]
    for _ in range(p_max - 1):
        P = P @ Ms
        out.append(float(P.diagonal().sum().real))
    return out


def _blocks(cols, continuous: bool):
    """(D (T, 2, 2), c (T, 2), k (T, 2)) of vehicles with scalars cols (T, 9) = (g, h, q, alpha, beta, gamma,
    eps) and the follower's (g, q): own dynamics, how the acceleration enters, how the follower reads them."""
    g, h, q, al, be, ga, ep, gf, qf = (cols[:, j] for j in range(9))
    one, zero = np.ones_like(g), np.zeros_like(g)
    if continuous:
        D = np.stack([np.stack([zero, one], -1), np.stack([-g, h], -1)], -2)
        c = np.stack([zero, one], -1)
    else:
        D = np.stack([np.stack([1.0 - ga * g, al + ga * h], -1), np.stack([-ep * g, be + ep * h], -1)], -2)
        c = np.stack([ga, ep], -1)
    return D, c, np.stack([gf, qf], -1)


def _loop_h(mu, D, c, k):
    """h(mu) = k^T (mu I - D)^-1 c, its derivative, and det(mu I - D), for roots mu (R, 1) and kinds (T, ...)."""
    m11, m12 = mu - D[:, 0, 0], -D[:, 0, 1]
    m21, m22 = -D[:, 1, 0], mu - D[:, 1, 1]
    det = m11 * m22 - m12 * m21
    y1 = (m22 * c[:, 0] - m12 * c[:, 1]) / det
    y2 = (-m21 * c[:, 0] + m11 * c[:, 1]) / det
    z1 = (m22 * y1 - m12 * y2) / det  # (mu I - D)^-2 c
    z2 = (-m21 * y1 + m11 * y2) / det
    return k[:, 0] * y1 + k[:, 1] * y2, -(k[:, 0] * z1 + k[:, 1] * z2), det


def loop_eigenvalues(sp: StepPartials, continuous: bool = False):
    """(every eigenvalue, translation removed; each one's number of waves) of a ring whose vehicles each react
    to the one ahead and are of few kinds; None where the solver cannot vouch for its roots.

    Vehicle j reacts to its leader through one scalar, its acceleration input u_j = k_j . y_{j-1}, so an
    eigenvalue mu makes the loop's transfer one: prod_j h_j(mu) = 1, h_j = k_{j+1}^T (mu I - D_j)^-1 c_j, i.e.
    sum_j log h_j(mu) = 2 pi i m. On a homogeneous ring the roots are the circulant ones, each log h_j =
    2 pi i m / n. Each of the 2n roots is followed (Newton, every log h_j carried on by continuity) while every
    vehicle's partials move in LOOP_STEPS steps from the ring's median vehicle to its own. A vehicle kind whose
    own modes stand apart from the ring's (an AV's block) has modes localised on it, within rounding of its
    block's eigenvalues, that no followed root reaches: they are found from those eigenvalues, by Newton on
    det(mu I - D_t) - adj-numerator x (the other vehicles' transfer) (one root per c-th root of unity for c
    vehicles of the kind), and replace the followed roots that fell onto another's. Up to LOOP_MAX_MISSING
    roots still missing come from the power sums trace(J^p) the whole set must make up (Newton's identities).
    The roots are vouched for when their power sums match trace(J^p) for three powers beyond those used (the
    characteristic polynomial's coefficients)."""
    n = sp.ref.size
    if not np.all(sp.ref == (np.arange(n) - 1) % n):
        return None
    cols = np.stack([sp.f_gap, sp.f_v, sp.f_vref, sp.alpha, sp.beta, sp.gamma, sp.eps], axis=1)
    pair = np.concatenate([cols, cols[(np.arange(n) + 1) % n][:, [0, 2]]], axis=1)
    # identical vehicles differ in their partials at rounding level (their gaps are differences of positions)
    colscale = np.maximum(np.max(np.abs(pair), axis=0), 1e-300)
    key = np.round(pair / colscale / HOMOGENEOUS_RTOL)
    _, first, inverse, count = np.unique(key, axis=0, return_index=True, return_inverse=True, return_counts=True)
    if first.size > LOOP_MAX_KINDS:
        return None
    kinds = pair[first]
    ref7 = np.median(cols, axis=0)
    ref = np.concatenate([ref7, ref7[[0, 2]]])[None, :]
    with np.errstate(all="ignore"):
        roots, good, modes = _followed_roots(kinds, count, ref, n, continuous)
        found, waves, scale = _localised_roots(roots, good, modes, kinds, count, ref, colscale, n, continuous)
    J, Ac = jacobian(sp)
    traces = _power_traces(Ac if continuous else J, LOOP_MAX_MISSING + 3)
    done = _completed(np.array(found), waves, traces, n, scale)
    if done is None:
        return None
    roots, waves = done
    trans = 0.0 if continuous else 1.0
    translation = int(np.argmin(np.abs(roots - trans)))
    keep = np.arange(roots.size) != translation
    return roots[keep], np.array(waves)[keep]


def _followed_roots(kinds, count, ref, n: int, continuous: bool):
    """:func:`loop_eigenvalues`' 2n roots followed from the homogeneous ring of the reference vehicle to the
    ring's kinds (Newton on sum_j log h_j = 2 pi i m, each log carried on by continuity): (roots, which of them
    converged, each one's wave number m)."""
    m = np.arange(n)
    m_signed = np.where(m <= n // 2, m, m - n)
    w = np.exp(-2j * np.pi * m / n)
    Dr, cr, kr = _blocks(ref, continuous)
    A = Dr[0][None] + np.einsum("i,j->ij", cr[0], kr[0])[None] * w[:, None, None]
    tr, dt_ = A[:, 0, 0] + A[:, 1, 1], A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    disc = np.sqrt(tr * tr - 4.0 * dt_ + 0j)
    mu = np.concatenate([0.5 * (tr + disc), 0.5 * (tr - disc)])[:, None]  # (2n, 1)
    modes = np.concatenate([m_signed, m_signed])
    target = 2j * np.pi * modes
    logs = np.repeat(target[:, None] / n, kinds.shape[0], axis=1)
    h_prev = _loop_h(mu, *_blocks(np.repeat(ref, kinds.shape[0], axis=0), continuous))[0]
    for step in range(1, LOOP_STEPS + 1):
        s = step / LOOP_STEPS
        D, c, k = _blocks((1.0 - s) * ref + s * kinds, continuous)
        for _ in range(LOOP_NEWTON * (2 if step == LOOP_STEPS else 1)):
            h, dh, _ = _loop_h(mu, D, c, k)
            logs = logs + np.log(h / h_prev)  # each log carried on from its last value
            h_prev = h
            # (elementwise sums: a matmul with 3 columns goes through BLAS's threads, far slower here)
            mu = mu - (((logs * count).sum(1) - target) / ((dh / h * count).sum(1)))[:, None]
        h = _loop_h(mu, D, c, k)[0]
        logs, h_prev = logs + np.log(h / h_prev), h
    roots = mu[:, 0]
    good = np.isfinite(roots) & (np.abs((logs * count).sum(1) - target) <= LOOP_TOL * n)
    return roots, good, modes


def _localised_roots(roots, good, modes, kinds, count, ref, colscale, n: int, continuous: bool):
    """The followed roots that converged, one of each where two fell together, and the modes localised on a kind
    of vehicle, found from its block's eigenvalues (:func:`loop_eigenvalues`): (roots, wave numbers, the
    roots' scale)."""
    from scipy.spatial import cKDTree

    scale = max(1.0, float(np.max(np.abs(roots[good])))) if good.any() else 1.0
    idx = np.flatnonzero(good)
    drop: set[int] = set()
    for pa, pb in sorted(cKDTree(np.c_[roots[idx].real, roots[idx].imag]).query_pairs(1e-7 * scale)):
        if pa not in drop:
            drop.add(pb)
    kept = [int(idx[i]) for i in range(idx.size) if i not in drop]
    found = list(roots[kept])
    waves = list(np.abs(modes[kept]))
    D, c, k = _blocks(kinds, continuous)
    for t in range(kinds.shape[0]):
        if len(found) >= 2 * n or np.all(np.abs(kinds[t] - ref[0]) <= 1e-6 * colscale):  # the reference's kind
            continue
        others = np.arange(kinds.shape[0]) != t
        for e in np.linalg.eigvals(D[t]):
            for r in range(int(count[t])):
                z = _localised_root(complex(e), np.exp(2j * np.pi * r / count[t]), t, others, D, c, k, count)
                # (c vehicles of a kind: c nearly equal roots, one per branch; only the followed ones may
                # already hold it)
                if (
                    _loop_residual(z, D, c, k, count) <= LOOP_TOL * n
                    and np.min(np.abs(roots[kept] - z), initial=np.inf) > 1e-7 * scale
                ):
                    found.append(z)
                    waves.append(0)
    return found, waves, scale


def _localised_root(z, omega, t, others, D, c, k, count):
    """Newton from z on det(mu I - D_t) - adj-numerator x (the other vehicles' transfer) x omega, for kind t."""
    for _ in range(60):
        h, dh, det = _loop_h(np.array([[z]]), D, c, k)
        rest = np.exp((np.log(h[0, others]) @ count[others]) / count[t]) * omega
        num = h[0, t] * det[0, t]  # the adjugate numerator of h_t, linear in mu
        f = det[0, t] - num * rest
        dlog_rest = (dh[0, others] / h[0, others]) @ count[others] / count[t]
        ddet = 2.0 * z - (D[t, 0, 0] + D[t, 1, 1])
        dnum = dh[0, t] * det[0, t] + h[0, t] * ddet
        df = ddet - (dnum + num * dlog_rest) * rest
        step_ = f / df
        z = z - step_
        if abs(step_) <= 1e-15 * max(1.0, abs(z)):
            break
    return z


def _completed(roots, waves, traces, n: int, scale: float):
    """All 2n roots: up to LOOP_MAX_MISSING missing ones from the power sums trace(J^p) the set must make up
    (Newton's identities), vouched for by three more power sums than were used; None where they do not match."""
    missing = 2 * n - roots.size
    if not 0 <= missing <= LOOP_MAX_MISSING or not np.all(np.isfinite(roots)):
        return None
    if missing:
        p_sums = [traces[p - 1] - (roots**p).sum() for p in range(1, missing + 1)]
        e = [1.0 + 0j]
        for k in range(1, missing + 1):
            e.append(sum((-1) ** (i - 1) * e[k - i] * p_sums[i - 1] for i in range(1, k + 1)) / k)
        roots = np.concatenate([roots, np.roots([(-1) ** k * e[k] for k in range(missing + 1)])])
        waves = waves + [0] * missing
    for p in range(1, missing + 4):
        if not abs((roots**p).sum() - traces[p - 1]) <= LOOP_TOL * n * scale**p:
            return None
    return roots, waves


def _check_humans(sc: Scenario) -> None:
    """Refuse humans other than the IDM deciding every step: the equilibria and partials here are that model's."""
    if sc.human_model != "idm":
        if sc.human_model == "idm-action":
            raise ConfigError(
                "scenario.sumo.action_step_length",
                "the stability analysis linearises IDM humans deciding every step; this scenario's decide every "
                f"{sc.action_steps} steps (unset it)",
            )
        raise ConfigError(
            "scenario.sumo.human_model",
            f"the stability analysis linearises IDM humans; this scenario's are {sc.human_model} (use idm)",
        )


def analyse(sc: Scenario, controller: str = "none", params=None, av_idx=None) -> StabilityResult:
    """The stability of ``sc``'s uniform flow under ``controller`` (its defaults unless params) with the AVs
    where the scenario places them (or at av_idx)."""
    t0 = time.perf_counter()
    _check_humans(sc)
    p = resolve_params(sc, controller, params)
    if av_idx is None and get_controller(controller).name == "none":
        av_idx = np.zeros(0, np.int64)  # every vehicle a human: no warm-up needed to place the AVs
    elif av_idx is None:
        av_idx = warmup(sc).av_idx if sc.av_placement == "tail-of-jam" else place_avs(sc, None)
    av_idx = np.asarray(av_idx, dtype=np.int64)
    eq = equilibrium(sc, controller, p, av_idx)
    sp = step_partials(sc, controller, p, av_idx, eq)
    n = sc.n_vehicles
    transfer = None
    if sc.geo.driven:  # a road: an input-output chain behind its leader
        J, A = jacobian(sp)
        keep = np.r_[1:n, n + 1 : 2 * n]  # the followers; the leader's state is their input
        mu = np.linalg.eigvals(J[keep][:, keep])
        lam = np.linalg.eigvals(A[keep][:, keep])
        k = int(np.argmax(np.abs(mu)))
        least, wave, method = mu[k], 0, "dense"
        nyquist = math.pi / sc.dt
        omega = np.geomspace(OMEGA_MIN, nyquist * (1 - 1e-9), N_FREQUENCIES)
        gain = np.abs(transfer_function(sp, sc.dt, omega))
        j = int(np.argmax(gain))
        transfer = Transfer(omega, gain, float(gain[j]), float(omega[j]))
    elif sp.homogeneous():
        mu2, lam2, m = _circulant(sp)
        flat = np.abs(mu2).copy()
        flat[np.isnan(flat)] = -1.0
        r, c = np.unravel_index(int(np.argmax(flat)), flat.shape)
        least, wave, method = mu2[r, c], int(min(m[r], n - m[r])), "circulant"
        mu = mu2[~np.isnan(mu2)]
        lam = lam2[~np.isnan(lam2)]
    elif (
        n > LOOP_MIN_N
        and (loop := loop_eigenvalues(sp)) is not None
        and (cont := loop_eigenvalues(sp, continuous=True)) is not None
    ):
        mu, waves = loop
        lam = cont[0]
        k = int(np.argmax(np.abs(mu)))
        least, wave, method = mu[k], int(waves[k]), "loop"
    else:
        J, A = jacobian(sp)
        Jr = without_translation(J)
        w = np.linalg.eigvals(Jr)  # without eigenvectors: a third of the time; the one needed comes next
        lam = np.linalg.eigvals(without_translation(A))
        k = int(np.argmax(np.abs(w)))
        least, mu, method = w[k], w, "dense"
        wave = _wave_number(_eigenvector(Jr, w[k])[n - 1 :])
    growth = math.log(abs(least)) / sc.dt
    result = StabilityResult(
        scenario=sc.name,
        controller=controller,
        params=p,
        flavour=sc.flavour,
        dt=sc.dt,
        geometry=sc.geometry,
        n_vehicles=n,
        av_indices=av_idx if controller != "none" else np.zeros(0, np.int64),
        equilibrium=eq,
        eigenvalues=mu,
        continuous_eigenvalues=lam,
        growth_rate_per_s=growth,
        least_stable_eigenvalue=complex(least),
        continuous_growth_rate_per_s=float(np.max(lam.real)),
        wave_number=wave,
        method=method,
        transfer=transfer,
        wall_s=time.perf_counter() - t0,
        extra={"length_m": sc.length},
    )
    return result


# -- the classical criterion ------------------------------------------------------------------------------
def string_stability_margin(f_gap: float, f_v: float, f_vref: float) -> float:
    """The classical long-wave (string) stability criterion of a car-following model a(s, v, v_l) at
    equilibrium, in the partials the kernels give (f_gap = da/ds, f_v = da/dv own, f_vref = da/dv_l):
    stable iff  F_v^2 / 2 - F_dv F_v - F_s >= 0,  with F_s = f_gap, F_dv = da/d(v_l - v) = f_vref and
    F_v = da/dv at fixed relative speed = f_v + f_vref (Wilson & Ward 2011, "Car-following models: fifty
    years of linear stability analysis -- a mathematical perspective", Transp. Planning & Technology 34(1),
    eq. for the long-wave limit; Treiber & Kesting, "Traffic Flow Dynamics", 2013, sec. 15.4).

    Derivation (continuous time, homogeneous ring or infinite platoon): y_j'' = f_gap (y_{j-1} - y_j)
    + f_v y_j' + f_vref y_{j-1}'. The mode y_j = exp(lambda t + i theta j) gives
    lambda^2 - (f_v + f_vref w) lambda - f_gap (w - 1) = 0, w = exp(-i theta). Expanding the root through
    lambda(0) = 0 in eps = i theta: lambda = l1 eps + l2 eps^2 + ..., with F = F_v,
    l1 = f_gap / F (the kinematic wave speed, in vehicles per second) and
    l2 = (l1^2 + f_vref l1 - f_gap / 2) / F. Re lambda = -l2 theta^2 + O(theta^4); with F < 0 and f_gap > 0,
    Re lambda <= 0 iff l2 >= 0 iff F^2/2 - f_vref F - f_gap >= 0. Returns that left-hand side [1/s^2]."""
    F = f_v + f_vref
    return 0.5 * F * F - f_vref * F - f_gap
