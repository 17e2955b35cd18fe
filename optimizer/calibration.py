"""Calibration of the human drivers' IDM to observed trajectories: a trajectory-fitting loss and its exact
gradient with respect to the humans' IDM parameters (v0, T, s0, a, b; delta fixed) by a discrete adjoint,
compiled.

The data: n vehicles' positions and speeds at every step of the scenario's dt (:class:`Observed`), positions
unwrapped along the ring (or the road) so that vehicle i's leader i - 1 is ahead of it (vehicle 0 follows
n - 1 across the seam on a ring: gap_0 = x_{n-1} + L - x_0 - length).

Which vehicles are simulated ("fitted") and whom they react to is the mode:

- ``leader-replay``: every fitted vehicle follows its *observed* leader (the classical method: each
  vehicle's fit is independent of every other's, and a chaotic ring cannot amplify one vehicle's error into
  its followers');
- ``platoon``: the fitted vehicles follow each other as in the simulator; a vehicle that is not fitted (an
  AV, the road's leader) is replayed from the data, and its follower sees the replayed state.

The record is cut into segments of K steps, each restarted from the observed state (``segment_steps``): the
adjoint of a segment ends at its start (the state there is data, not a function of the parameters), so the
segments are independent and a long record stays well conditioned. The loss is a sum, over every simulated
state after each segment's first, of

    (v_i - v_obs_i)^2 + w (gap_i - gap_obs_i)^2            [m^2/s^2; w in 1/s^2]

A sum and not a mean: L-BFGS-B's stopping test is relative above 1 and absolute below, and a mean near an
exact fit (1e-12) would stop it far from the minimum.

Backwards through a segment, with the step s_{t+1} = u(s_t, a_t), a_t = f(p, s_t):

    lambda_t = dl/ds_t + (du/ds_t + du/da_t df/ds_t)^T lambda_{t+1},     dF/dp += (du/da_t df/dp)^T lambda_{t+1}

The partials are the model's own (ringsumo.models.idm.idm_partials_of, which also gives da/dv0 .. da/db) and the
flavour's transposed step (ringsumo.dynamics.vjp_coeffs). Positions here are continuous ring coordinates for
every flavour: the sumo flavours' lane arithmetic differs from them by rounding only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ringsumo._jit import check_cache, njit, specialise
from ringsumo.dynamics import (
    FORWARD_EULER,
    SUMO_BALLISTIC,
    SUMO_EULER,
    forward_euler,
    sumo_ballistic,
    sumo_euler,
    vjp_coeffs,
)
from ringsumo.errors import ConfigError
from ringsumo.kernels import RING, check_choice, fill, put2, put_rows
from ringsumo.models.idm import idm_inline as idm
from ringsumo.models.idm import idm_partials

MODES = ("leader-replay", "platoon")
FIT_NAMES = ("v0", "T", "s0", "a", "b")  # the fittable IDM parameters: columns 0..4 of the human table
FIT_UNITS = ("m/s", "s", "m", "m/s^2", "m/s^2")
# [units above] the box a fit stays in: wide around every published IDM calibration (Treiber & Kesting, ch. 16;
# Punzo et al. 2021), v0 below the lane's 50 m/s, every value positive (the model divides by v0, a and b)
DEFAULT_BOUNDS = {"v0": (5.0, 50.0), "T": (0.1, 5.0), "s0": (0.1, 10.0), "a": (0.1, 5.0), "b": (0.1, 8.0)}
# L-BFGS-B's stopping tests for a fit: the loss of an exact fit falls towards 0, below scipy's absolute
# 2.2e-9, long before the parameters are found to 1e-6 (measured: 1.5e-6 with scipy's defaults on the
# paper's ring); these let it run until the line search can gain nothing
FIT_FTOL = 1e-15
FIT_GTOL = 1e-12
FIT_MAXITER = 1000
DEFAULT_SPACING_WEIGHT = 0.1  # [1/s^2] w: a 1 m spacing error weighs as a 0.32 m/s speed error


@dataclass(frozen=True)
class Observed:
    """Trajectories to fit, one row per step of dt: positions x (T+1, n) [m] in continuous ring (road)
    coordinates with vehicle i - 1 ahead of vehicle i, speeds v (T+1, n) [m/s]."""

    x: np.ndarray
    v: np.ndarray
    dt: float  # [s] between rows: the scenario's step
    vehicle_length: float  # [m]
    ring_length: float | None  # [m] the ring; None: an open road (vehicle 0 leads, nothing ahead of it)
    av_index: tuple[int, ...] = ()  # vehicles driven by a controller: replayed, never fitted
    vehicle_id: tuple[str, ...] = ()
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (T+1,) [s] the rows' times

    @classmethod
    def from_positions(cls, x, v, dt: float, vehicle_length: float, ring_length: float | None, **kw) -> "Observed":
        """From positions (T+1, n) along the ring, wrapped to [0, L) or not (each row a step): unwrapped in
        time (a vehicle moves on by less than half a lap a step), then laid out so that at the first row
        every vehicle's leader is less than a lap ahead of it. On a road the positions are taken as they are."""
        x = np.array(x, dtype=float)
        v = np.array(v, dtype=float)
        if ring_length is not None:
            L = float(ring_length)
            moved = np.diff(x, axis=0)
            x = np.concatenate([x[:1], x[:1] + np.cumsum(moved - L * np.round(moved / L), axis=0)])
            for i in range(1, x.shape[1]):  # vehicle i behind i - 1 by less than a lap at the start
                x[:, i] += L * np.floor((x[0, i - 1] - x[0, i]) / L)
        return cls(x=x, v=v, dt=float(dt), vehicle_length=float(vehicle_length), ring_length=ring_length, **kw)

    @property
    def n(self) -> int:
        return int(self.x.shape[1])

    @property
    def steps(self) -> int:
        return int(self.x.shape[0] - 1)

    def gaps(self) -> np.ndarray:
        """(T+1, n) bumper-to-bumper gap of every vehicle to its leader [m] (vehicle 0 on a road: inf)."""
        g = np.empty_like(self.x)
        g[:, 1:] = self.x[:, :-1] - self.x[:, 1:] - self.vehicle_length
        if self.ring_length is None:
            g[:, 0] = np.inf
        else:
            g[:, 0] = self.x[:, -1] + self.ring_length - self.x[:, 0] - self.vehicle_length
        return g


# -- the compiled forward and backward passes ----------------------------------------------------------------
@njit(inline="always")
def _step(flavour, x, v, a, dt):
    # the codes as module globals, not module attributes: numba prunes a branch on a global constant before it
    # types anything, but not one on an attribute of a module (it would type every flavour's step)
    if flavour == FORWARD_EULER:
        return forward_euler.step(x, v, a, dt)
    if flavour == SUMO_EULER:
        return sumo_euler.step(x, v, a, dt)
    if flavour == SUMO_BALLISTIC:
        return sumo_ballistic.step(x, v, a, dt)
    raise ValueError("a flavour code with no branch in ringsumo.optimizer.calibration")


@njit(inline="always")
def _lead(i, n, ring):
    """Vehicle i's leader and the length to add to its gap (the ring's seam)."""
    return (i - 1, 0.0) if i > 0 else (n - 1, 1.0 if ring else 0.0)


def _check_fit(choice) -> str:
    """The calibration kernel's choice (flavour, IDM form), checked like the core's (ringsumo.kernels.check_choice)."""
    return check_choice((*choice, RING)).rsplit(", ", 1)[0]


# the form's IDM and partials bound per choice (ringsumo.models.idm says why, above idm_of)
@specialise(
    _check_fit,
    calls={"idm": idm, "idm_partials": idm_partials},
    what="the calibration's loss and gradient",
)
def fit_kernel(flavour, form):
    """The calibration's kernel for a flavour and IDM form (better whole: the builder of the one kernel below)."""

    def fit_kernel(dt, length, L, ring, hp, sim, obs_lead, XO, VO, GO, w, K, want_grad, grad, SV, SG, SS, XF, VF):
        """The loss of every segment, and with ``want_grad`` its gradient with respect to hp[:, :5] into grad
        (n, 5). hp (n, 6): every vehicle's IDM parameters (real, or complex for a complex step); sim (n,): the
        fitted (simulated) vehicles; obs_lead (n,): whose leader is replayed from the data; XO, VO, GO (T+1, n):
        the observed positions, speeds and gaps; w [1/s^2] the spacing weight; K steps per segment. SV, SG, SS (n,)
        receive each vehicle's sums of squared speed and gap errors and of its simulated speeds; XF, VF (T+1, n),
        when they have rows, every simulated state (the data's where a vehicle is replayed or a segment starts).
        Returns the loss.

        Better whole: a compiled kernel whose forward and backward sweeps of a segment share its state, partials
        and adjoint buffers; split, each part would take those buffers as a dozen more arguments."""
        T1, n = XO.shape
        steps = T1 - 1
        zero = 0.0 * hp[0, 0]  # the number type of the computation
        x = np.zeros(n) + zero
        v = np.zeros(n) + zero
        XS = np.zeros((K + 1, n)) + zero
        VS = np.zeros((K + 1, n)) + zero
        A = np.zeros((K, n)) + zero
        Kp = K if want_grad else 0  # the partials are stored for the backward pass only
        DG = np.zeros((Kp, n)) + zero
        DV = np.zeros((Kp, n)) + zero
        DVL = np.zeros((Kp, n)) + zero
        DP = np.zeros((Kp, n, 5)) + zero
        lx, lv = np.zeros(n) + zero, np.zeros(n) + zero
        nlx, nlv = np.zeros(n) + zero, np.zeros(n) + zero
        F = zero
        for t0 in range(0, steps, K):
            t1 = min(t0 + K, steps)
            for i in range(n):
                x[i], v[i] = XO[t0, i] + zero, VO[t0, i] + zero
            put_rows(XS, VS, 0, x, v)
            if XF.shape[0]:
                put_rows(XF, VF, t0, x, v)
            # -- forward: states t0 + 1 .. t1 and the partials of every acceleration on the way ------------------
            for t in range(t0, t1):
                j = t - t0
                for i in range(n):
                    if not sim[i]:
                        continue
                    m, seam = _lead(i, n, ring)
                    xl, vl = (XO[t, m], VO[t, m]) if obs_lead[i] else (XS[j, m], VS[j, m])
                    gap = xl + seam * L - XS[j, i] - length
                    if not want_grad:  # the loss alone: the bare acceleration (the partials give it, to the bit)
                        A[j, i] = idm(gap, VS[j, i], vl, hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5])
                        continue
                    r = idm_partials(gap, VS[j, i], vl, hp[i, 0], hp[i, 1], hp[i, 2], hp[i, 3], hp[i, 4], hp[i, 5])
                    A[j, i], DG[j, i], DV[j, i], DVL[j, i] = r[0], r[1], r[2], r[3]
                    DP[j, i, 0], DP[j, i, 1], DP[j, i, 2], DP[j, i, 3], DP[j, i, 4] = r[4], r[5], r[6], r[7], r[8]
                for i in range(n):
                    if sim[i]:
                        x[i], v[i] = _step(flavour, XS[j, i], VS[j, i], A[j, i], dt)
                    else:
                        x[i], v[i] = XO[t + 1, i] + zero, VO[t + 1, i] + zero
                put_rows(XS, VS, j + 1, x, v)
                if XF.shape[0]:
                    put_rows(XF, VF, t + 1, x, v)
                for i in range(n):
                    if sim[i]:
                        m, seam = _lead(i, n, ring)
                        xl = XO[t + 1, m] if obs_lead[i] else x[m]
                        ev = v[i] - VO[t + 1, i]
                        eg = (xl + seam * L - x[i] - length) - GO[t + 1, i]
                        SV[i] += ev * ev
                        SG[i] += eg * eg
                        SS[i] += v[i]
                        F += ev * ev + w * eg * eg
            if not want_grad:
                continue
            # -- backward through the segment: the adjoint of state t1 down to state t0 + 1 -----------------------
            fill(lx, zero)
            fill(lv, zero)
            for t in range(t1, t0, -1):
                j = t - t0
                for i in range(n):  # the loss at state t
                    if sim[i]:
                        m, seam = _lead(i, n, ring)
                        xl = XO[t, m] if obs_lead[i] else XS[j, m]
                        eg = (xl + seam * L - XS[j, i] - length) - GO[t, i]
                        lv[i] += 2.0 * (VS[j, i] - VO[t, i])
                        lx[i] -= 2.0 * w * eg
                        if not obs_lead[i]:
                            lx[m] += 2.0 * w * eg
                jj = j - 1  # the step from state t - 1 to t
                fill(nlx, zero)
                fill(nlv, zero)
                for i in range(n):
                    if not sim[i]:
                        continue
                    alpha, beta, gamma, eps = vjp_coeffs(flavour, VS[jj, i], A[jj, i], dt)
                    la = gamma * lx[i] + eps * lv[i]
                    for q in range(5):
                        grad[i, q] += la * DP[jj, i, q]
                    # gap_i = x_lead - x_i + const: d gap / d x_i = -1, d gap / d x_lead = +1 (a simulated leader)
                    nlx[i] += lx[i] - la * DG[jj, i]
                    nlv[i] += alpha * lx[i] + beta * lv[i] + la * DV[jj, i]
                    if not obs_lead[i]:
                        m, seam = _lead(i, n, ring)
                        nlx[m] += la * DG[jj, i]
                        nlv[m] += la * DVL[jj, i]
                put2(lx, nlx, lv, nlv)
        return F

    return fit_kernel


# -- the problem: parameters, their layout, the loss and its gradient ------------------------------------------
@dataclass(frozen=True)
class FitSpec:
    """The fitted parameters as the optimisers read a controller's (optimizer.optimize.check_start): names
    (``T`` shared, ``T@3`` vehicle 3's own), the start and the box [the units of FIT_UNITS]."""

    name: str
    param_names: tuple[str, ...]
    x0: np.ndarray
    bounds: tuple[tuple[float, float], ...]

    @property
    def n_params(self) -> int:
        return len(self.param_names)


@dataclass(frozen=True)
class FitLoss:
    """The loss at parameters p (arrays (B,) for a batch (B, P)), with what a report needs."""

    loss: float | np.ndarray  # [m^2/s^2] the sum over every simulated state (see the module docstring)
    mean_speed: float | np.ndarray  # [m/s] of the simulated vehicles over the simulated states
    speed_sq: np.ndarray  # (n,) or (B, n): each vehicle's sum of squared speed errors [m^2/s^2] (0: not fitted)
    gap_sq: np.ndarray  # (n,) or (B, n): each vehicle's sum of squared gap errors [m^2]


@dataclass(frozen=True)
class FitGradient:
    loss: float  # [m^2/s^2]
    grad: np.ndarray  # (P,) dF/dp, in the units of loss over the parameters' own
    mean_speed: float  # [m/s]
    grad_finite: bool = True


def _check_names(fit) -> tuple[str, ...]:
    names = tuple(fit)
    for f in names:
        if f not in FIT_NAMES:
            raise ConfigError("fit", f"unknown IDM parameter {f!r}; allowed: {', '.join(FIT_NAMES)}")
    if not names or len(set(names)) != len(names):
        raise ConfigError("fit", f"must name each of {', '.join(FIT_NAMES)} at most once, at least one")
    return tuple(f for f in FIT_NAMES if f in names)  # the table's order


class CalibrationProblem:
    """The fit of the humans' IDM parameters ``fit`` to ``observed`` under the scenario's flavour.

    ``humans`` (n, 6): every vehicle's IDM table (HUMAN_FIELDS order) the fit starts from; the parameters not
    fitted keep its values, delta always. ``vehicles``: the fitted vehicles (default: every vehicle that is
    not an AV and, on a road, not the leader). ``per_vehicle``: each fitted vehicle its own values (names
    ``T@3``), else one value shared by them all (the start: the mean over the fitted vehicles).
    ``segment_steps``: steps per segment restarted from the data (default: the whole record)."""

    def __init__(
        self,
        observed: Observed,
        flavour: int,
        form: int,
        humans,
        mode: str = "leader-replay",
        fit=FIT_NAMES,
        per_vehicle: bool = False,
        segment_steps: int | None = None,
        spacing_weight: float = DEFAULT_SPACING_WEIGHT,
        bounds: dict | None = None,
        vehicles=None,
    ):
        if mode not in MODES:
            raise ConfigError("mode", f"must be one of {', '.join(MODES)} (got {mode!r})")
        self.observed, self.flavour, self.form, self.mode = observed, int(flavour), int(form), mode
        _check_fit((self.flavour, self.form))  # an unknown flavour or form fails here, before any compile
        self.fit = _check_names(fit)
        self.cols = np.array([FIT_NAMES.index(f) for f in self.fit], dtype=np.int64)
        n = observed.n
        self.humans = np.array(humans, dtype=float)
        if self.humans.shape != (n, 6):
            raise ConfigError("humans", f"must be an (n, 6) IDM table for the n = {n} observed vehicles")
        if vehicles is None:
            fixed = set(observed.av_index) | ({0} if observed.ring_length is None else set())
            vehicles = [i for i in range(n) if i not in fixed]
        self.vehicles = np.array(sorted(int(i) for i in vehicles), dtype=np.int64)
        if self.vehicles.size == 0:
            raise ConfigError("vehicles", "no vehicle to fit: every observed vehicle is an AV or the road's leader")
        if observed.ring_length is None and 0 in self.vehicles:
            raise ConfigError("vehicles", "the road's leader (vehicle 0) follows nobody and cannot be fitted")
        self.sim = np.zeros(n, dtype=np.bool_)
        self.sim[self.vehicles] = True
        lead = np.roll(np.arange(n), 1)  # vehicle i's leader i - 1 (0's: n - 1)
        self.obs_lead = np.ones(n, dtype=np.bool_) if mode == "leader-replay" else ~self.sim[lead]
        steps = observed.steps
        if steps < 1:
            raise ConfigError("trajectories", "need at least two recorded states")
        K = steps if segment_steps is None else int(segment_steps)
        if not 1 <= K:
            raise ConfigError("segment-s", f"must give at least one step of dt = {observed.dt:g} s")
        self.K = min(K, steps)
        if not (np.isfinite(spacing_weight) and spacing_weight >= 0):
            raise ConfigError("spacing-weight", f"must be a finite number >= 0 [1/s^2] (got {spacing_weight!r})")
        self.w = float(spacing_weight)
        self.per_vehicle = bool(per_vehicle)
        box = dict(DEFAULT_BOUNDS, **(bounds or {}))
        if self.per_vehicle:
            names = tuple(f"{f}@{i}" for i in self.vehicles for f in self.fit)
            x0 = self.humans[np.ix_(self.vehicles, self.cols)].ravel()
            lims = tuple(box[f] for _ in self.vehicles for f in self.fit)
        else:
            names = self.fit
            x0 = self.humans[np.ix_(self.vehicles, self.cols)].mean(axis=0)
            lims = tuple(box[f] for f in self.fit)
        x0 = np.clip(x0, [lo for lo, _ in lims], [hi for _, hi in lims])
        self.spec = FitSpec("idm-calibration", names, x0, tuple((float(lo), float(hi)) for lo, hi in lims))
        self.XO = np.ascontiguousarray(observed.x, dtype=float)
        self.VO = np.ascontiguousarray(observed.v, dtype=float)
        self.GO = np.ascontiguousarray(np.where(np.isfinite(observed.gaps()), observed.gaps(), 0.0))
        self.L = 0.0 if observed.ring_length is None else float(observed.ring_length)

    @property
    def n_states(self) -> int:
        """Simulated vehicle-states the loss sums over."""
        return int(self.vehicles.size * self.observed.steps)

    def table(self, p) -> np.ndarray:
        """(n, 6) the IDM table at parameters p (complex where p is)."""
        p = np.asarray(p)
        hp = self.humans.astype(p.dtype if np.iscomplexobj(p) else float)
        if self.per_vehicle:
            hp[np.ix_(self.vehicles, self.cols)] = p.reshape(self.vehicles.size, self.cols.size)
        else:
            hp[np.ix_(self.vehicles, self.cols)] = p[None, :]
        return hp

    def _run(self, p, want_grad: bool, record: bool = False):
        hp = self.table(p)
        n = self.observed.n
        dtype = hp.dtype
        grad = np.zeros((n, 5), dtype)
        SV, SG, SS = np.zeros(n, dtype), np.zeros(n, dtype), np.zeros(n, dtype)
        o = self.observed
        rows = o.steps + 1 if record else 0
        XF, VF = np.zeros((rows, n), dtype), np.zeros((rows, n), dtype)
        F = fit_kernel[self.flavour, self.form](
            o.dt,
            o.vehicle_length,
            self.L,
            o.ring_length is not None,
            hp,
            self.sim,
            self.obs_lead,
            self.XO,
            self.VO,
            self.GO,
            self.w,
            self.K,
            want_grad,
            grad,
            SV,
            SG,
            SS,
            XF,
            VF,
        )
        return F, grad, SV, SG, SS, XF, VF

    def simulate(self, p) -> tuple[np.ndarray, np.ndarray]:
        """(X, V) (T+1, n): the states the loss compares with the data at parameters p, segment by segment
        (each segment's first state and every replayed vehicle's are the data's)."""
        r = self._run(np.asarray(p, dtype=float), False, record=True)
        return r[5], r[6]

    def pair(self, i: int) -> "CalibrationProblem":
        """Vehicle i's own fit in leader-replay: its loss depends on its parameters, its data and its leader's
        data alone, so the problem of two columns (the leader replayed, as a road's first vehicle, shifted by a
        lap across the ring's seam; then vehicle i) has the same loss and gradient and costs 2 / n of a step."""
        o = self.observed
        lead = (i - 1) % o.n
        xl = o.x[:, lead] + (o.ring_length if (i == 0 and o.ring_length is not None) else 0.0)
        two = Observed(np.stack([xl, o.x[:, i]], axis=1), o.v[:, [lead, i]], o.dt, o.vehicle_length, None)
        return CalibrationProblem(
            two,
            self.flavour,
            self.form,
            self.humans[[lead, i]],
            self.mode,
            self.fit,
            True,
            self.K,
            self.w,
            dict(zip(self.fit, self.spec.bounds[: len(self.fit)], strict=True)),
            vehicles=[1],
        )

    def reduce(self, grad) -> np.ndarray:
        """dF/dp from the kernel's (n, 5) table of dF/d(v0, T, s0, a, b) per vehicle."""
        G = grad[np.ix_(self.vehicles, self.cols)]
        return G.ravel() if self.per_vehicle else G.sum(axis=0)

    def fit_loss(self, p) -> FitLoss:
        """The loss at p (P,), or at every row of a batch (B, P); complex p: a complex step through the kernel."""
        P = np.asarray(p)
        rows = P[None] if P.ndim == 1 else P
        out = [self._run(q, False) for q in rows]
        F = np.array([r[0] for r in out])
        SV, SG = np.array([r[2] for r in out]), np.array([r[3] for r in out])
        ms = np.array([r[4].sum() for r in out]) / self.n_states
        if P.ndim == 1:
            return FitLoss(F[0], ms[0].real, SV[0], SG[0])
        return FitLoss(F, ms.real, SV, SG)

    def fit_loss_and_grad(self, p, memory_budget_mb: float | None = None) -> FitGradient:
        """The loss and its exact gradient at p (P,) (``memory_budget_mb``: the optimisers' keyword; the
        segment's buffers are what is stored, K steps of n vehicles)."""
        p = np.asarray(p, dtype=float)
        F, grad, _, _, SS, _, _ = self._run(p, True)
        g = self.reduce(grad)
        return FitGradient(float(F), g, float(SS.sum() / self.n_states), bool(np.all(np.isfinite(g))))


@dataclass(frozen=True)
class CalibrationResult:
    """A fit: the parameters at full precision, the table they make, and the errors before and after."""

    mode: str
    fit: tuple[str, ...]  # the fitted IDM parameters
    per_vehicle: bool
    param_names: tuple[str, ...]
    params: np.ndarray  # (P,) in the units of FIT_UNITS
    humans: np.ndarray  # (n, 6) the fitted IDM table (HUMAN_FIELDS order)
    vehicles: np.ndarray  # the fitted vehicles' indices
    loss_before: float  # [m^2/s^2] at the start (the scenario's humans)
    loss_after: float  # [m^2/s^2]
    rmse_speed_mps: np.ndarray  # (n,) each vehicle's speed RMSE after the fit [m/s] (nan: not fitted)
    rmse_gap_m: np.ndarray  # (n,) each vehicle's spacing RMSE after the fit [m] (nan: not fitted)
    rmse_speed_before_mps: np.ndarray  # (n,) the same at the start
    rmse_gap_before_m: np.ndarray
    overall_rmse_speed_mps: float  # over every fitted vehicle-state
    overall_rmse_gap_m: float
    overall_rmse_speed_before_mps: float
    overall_rmse_gap_before_m: float
    n_evals: int  # loss evaluations of every fit (rollouts and gradients)
    n_gradients: int
    wall_s: float
    fits: int  # independent fits made (leader-replay per vehicle: one a vehicle)
    messages: tuple[str, ...]
    success: bool


def _rmse(problem: CalibrationProblem, r: FitLoss):
    steps = problem.observed.steps
    n = problem.observed.n
    rv, rg = np.full(n, np.nan), np.full(n, np.nan)
    sv, sg = np.real(np.asarray(r.speed_sq)), np.real(np.asarray(r.gap_sq))
    rv[problem.vehicles] = np.sqrt(sv[problem.vehicles] / steps)
    rg[problem.vehicles] = np.sqrt(sg[problem.vehicles] / steps)
    n_states = problem.n_states
    return rv, rg, float(np.sqrt(sv.sum() / n_states)), float(np.sqrt(sg.sum() / n_states))


def calibrate(problem: CalibrationProblem, method: str = "global", **options) -> CalibrationResult:
    """Fit ``problem`` by ``method`` (optimizer.METHODS: the global search and L-BFGS-B polish of
    ``optimize``, or the local method alone; ``options`` are the method's). In ``leader-replay`` with
    per-vehicle parameters every vehicle is fitted on its own (its loss depends on its own parameters only):
    n small fits rather than one of n times the size."""
    import time

    from ._minimize import minimize

    if method == "multistart":  # it batches a Horizon's adjoint; a calibration has none to batch
        raise ConfigError("method", "must be global or local for a calibration (got 'multistart')")
    t0 = time.perf_counter()
    if problem.mode == "leader-replay" and problem.per_vehicle and problem.vehicles.size > 1:
        parts = [problem.pair(i) for i in problem.vehicles]
    else:
        parts = [problem]
    options = {"ftol": FIT_FTOL, "gtol": FIT_GTOL, "maxiter": FIT_MAXITER, **options}
    results = [minimize(q, method=method, **options) for q in parts]
    params = np.concatenate([np.asarray(o.params, dtype=float) for o in results])
    before, after = problem.fit_loss(problem.spec.x0), problem.fit_loss(params)
    rv0, rg0, ov0, og0 = _rmse(problem, before)
    rv, rg, ov, og = _rmse(problem, after)
    return CalibrationResult(
        mode=problem.mode,
        fit=problem.fit,
        per_vehicle=problem.per_vehicle,
        param_names=problem.spec.param_names,
        params=params,
        humans=problem.table(params),
        vehicles=problem.vehicles.copy(),
        loss_before=float(np.real(before.loss)),
        loss_after=float(np.real(after.loss)),
        rmse_speed_mps=rv,
        rmse_gap_m=rg,
        rmse_speed_before_mps=rv0,
        rmse_gap_before_m=rg0,
        overall_rmse_speed_mps=ov,
        overall_rmse_gap_m=og,
        overall_rmse_speed_before_mps=ov0,
        overall_rmse_gap_before_m=og0,
        n_evals=sum(o.n_evals for o in results),
        n_gradients=sum(o.n_gradients for o in results),
        wall_s=time.perf_counter() - t0,
        fits=len(results),
        messages=tuple(o.message for o in results),
        success=all(o.success for o in results),
    )


check_cache()  # the calibration's kernels (see ringsumo._jit)
