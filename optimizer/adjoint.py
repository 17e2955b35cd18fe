"""Exact discrete adjoint of the ring simulator's horizon (Keane & Gao, section 3.2), compiled.

The forward map is s_{t+1} = u(s_t, a_t), a_t = f(p, s_t) with s = (x, v). Going backwards from the last
state, with lambda_t = dF/ds_t (the total derivative through all later states),

    lambda_N = dl/ds_N
    lambda_t = dl/ds_t + (du/ds_t + du/da_t df/ds_t)^T lambda_{t+1}
    dF/dp    = sum_t (du/da_t df/dp)^T lambda_{t+1}

Every partial is analytic (ringsumo.models, ringsumo.dynamics), taking the derivative of the active branch of
each piecewise part. The forward pass evaluates the partials instead of the bare accelerations (they give
the accelerations too, with the same operations) and stores them with the states: one model evaluation a
step, and only the cheap linear recursion runs backwards.

Memory: the states and partials of one ring per core (a batch shares its rings among the cores), seven
numbers per vehicle and step. When a ring's horizon would exceed ``memory_budget_mb`` it is cut into
segments: the forward pass keeps only each segment's first state (a checkpoint) and the backward pass
recomputes a segment's states and partials before pulling the adjoint through it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ringsumo._jit import check_cache, njit, over_rings, specialise
from ringsumo.errors import ConfigError
from ringsumo.kernels import (
    accel_partials,
    accelerations,
    advance,
    check_choice,
    cut_in,
    cut_in_at,
    get_row,
    lead_accel,
    leader_gap,
    put,
    put_rows,
    start_held,
    step_vjp,
)
from ringsumo.models.idm import ACTION, EIDM
from ringsumo.ring import Members

from .loss import (
    TTC,
    accumulate,
    finish,
    has_step_terms,
    penalty_grad,
    speed_grad,
    state_terms,
    step_terms,
    step_terms_grad,
    ttc_partials,
)

DEFAULT_MEMORY_BUDGET_MB = 512.0


@dataclass(frozen=True)
class GradientCheck:
    """The adjoint gradient against an independent derivative (:func:`check_gradient`)."""

    method: str  # "complex_step" or "finite_difference"
    reference: np.ndarray  # the independent dF/dp
    relative_error: np.ndarray  # per parameter |adjoint - reference| / |reference|
    relative_error_norm: float  # ||adjoint - reference|| / ||reference||
    worst: int  # the parameter that disagrees most

    CAVEAT = (
        "central finite differences of the long-horizon loss do not settle as the step shrinks "
        "(kinks at every scale); trust them on short horizons only, complex step otherwise"
    )


@dataclass(frozen=True)
class GradientResult:
    """The loss of a horizon and its exact gradient (``ringsumo gradient``, ``ringsumo.gradient``)."""

    loss: float | np.ndarray  # F (shape (B,) for a batch)
    grad: np.ndarray  # dF/dp, shape (P,) or (B, P)
    mean_speed: float | np.ndarray  # over all vehicles and states of the horizon [m/s]
    min_gap: float | np.ndarray  # [m]
    segment_steps: int  # steps per checkpoint segment (= steps when nothing was recomputed)
    stored_mb: float  # peak memory of one ring's stored states and partials [MB] (a batch: one ring per core)
    grad_finite: bool = True  # False: the adjoint overflowed (see loss_and_grad)
    param_names: tuple[str, ...] = ()
    params: np.ndarray | None = None  # where the gradient is taken
    check: GradientCheck | None = None  # with an independent derivative (check_gradient)

    def to_json(self) -> dict:
        """One parameter vector's result, as ``ringsumo gradient`` prints it (docs/results.md)."""
        out = {
            "param_names": list(self.param_names),
            "params": [float(v) for v in np.ravel(self.params)] if self.params is not None else [],
            "loss": float(self.loss),
            "gradient": [float(v) for v in np.ravel(self.grad)],
            "grad_finite": self.grad_finite,
            "mean_speed": float(self.mean_speed),
            "min_gap": float(self.min_gap),
            "stored_mb": self.stored_mb,
            "segment_steps": self.segment_steps,
        }
        c = self.check
        if c is not None:
            rel = [float(v) for v in c.relative_error]
            out.update(
                {
                    "check": c.method,
                    c.method: [float(v) for v in c.reference],
                    "relative_error": rel,
                    "relative_error_norm": c.relative_error_norm,
                    "worst_parameter": {"name": self.param_names[c.worst], "relative_error": rel[c.worst]},
                }
            )
            if c.method == "finite_difference":
                out["caveat"] = GradientCheck.CAVEAT
        return out


def check_gradient(problem, p, method: str = "cs", fd_step: float = 1e-5) -> GradientResult:
    """The adjoint gradient at p with an independent derivative beside it (``.check``): ``cs``, complex step
    through the very kernels compiled for complex numbers (it agrees with the adjoint to rounding), or ``fd``,
    central finite differences with relative step ``fd_step`` (on short horizons only: see GradientCheck)."""
    from .loss import objective

    p = np.asarray(p, dtype=float)
    g = loss_and_grad(problem, p)
    ref = np.zeros(len(p))
    for j in range(len(p)):
        if method == "cs":
            pc = p.astype(complex)
            pc[j] += 1e-30j
            X, V = problem.rollout(pc)
            F = objective(V, problem.system.gaps(X), problem.system, problem.moved(V))  # its every term
            ref[j] = F.imag / 1e-30
        else:
            h = fd_step * max(1.0, abs(p[j]))
            e = np.zeros(len(p))
            e[j] = h
            ref[j] = (loss_and_grad(problem, p + e).loss - loss_and_grad(problem, p - e).loss) / (2 * h)
    grad = np.asarray(g.grad)
    rel = np.abs(grad - ref) / np.maximum(np.abs(ref), 1e-300)
    check = GradientCheck(
        method="complex_step" if method == "cs" else "finite_difference",
        reference=ref,
        relative_error=rel,
        relative_error_norm=float(np.linalg.norm(grad - ref)) / max(float(np.linalg.norm(ref)), 1e-300),
        worst=int(np.argmax(rel)),
    )
    return replace(g, check=check)


def _bytes_per_step(problem) -> int:
    """Stored per step of a segment: x, v, a, da/dgap, da/dv, da/dv_ref and the reference index per vehicle
    (float64 / int64), and da/dp per AV."""
    layout = problem.system.layout
    return 8 * (7 * problem.system.n + layout.k * layout.P)


def segment_length(problem, steps: int | None = None, memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB) -> int:
    """Steps per checkpoint segment so that one ring's stored states and partials fit in the budget."""
    steps = problem.steps if steps is None else steps
    return int(max(1, min(steps, (memory_budget_mb * 2**20) // _bytes_per_step(problem) - 1)))


@njit
def ttc_grads(w, tau, g, v, tg, tc):
    """tg[i], tc[i]: the time-to-collision term's partials at a state by vehicle i's gap and closing speed."""
    n = v.shape[0]
    for i in range(n):
        _, tg[i], tc[i] = ttc_partials(w, tau, g[i], v[i], v[i - 1 if i > 0 else n - 1])


@specialise(
    check_choice,
    calls={"accel_partials": accel_partials, "accelerations": accelerations, "advance": advance},
    what="the adjoint's forward pass",
)
def forward(flavour, form, geo):
    def forward(rings, b, x, v, a, t0, t1, K, seg, s1, s2, CX, CV, CA, moved):
        """States t0 .. t1 of ring b from (x, v) at t0, in place; ``a`` holds what humans with an action step
        hold at t0 (ringsumo.kernels.start_held) and is scratch otherwise; moved[e] receives the vehicle cut-in
        e moved (ringsumo.kernels.cut_in), or -1.

        With ``seg`` (the segment's buffers XS, VS, A, DG, DV, DVL, REF, DP; rows when wanted) every state and the
        partials of its accelerations are stored, for the backward pass: the partials give the accelerations too,
        so a stored segment costs one evaluation a step. Without, the accelerations alone. The loss sums take
        states t0 .. t1-1 (when s1 has rows), a checkpoint is kept every K steps (when CX has rows; with CA the
        held accelerations too). Returns the penalty and the minimum gap of the states summed."""
        XS, VS, A, DG, DV, DVL, REF, DP = seg
        n = x.shape[0]
        g = np.empty_like(x)
        far = np.empty(n, np.int64)
        store = XS.shape[0] > 0
        pen = 0.0
        mg = np.inf
        E, dt = rings.energy, rings.dt  # the loss's terms of consecutive states (optimizer.loss)
        terms = has_step_terms(E)
        v_before = np.empty_like(v)
        cuts = rings.cut_ins[b]
        for t in range(t0, t1):
            if CX.shape[0] and t % K == 0:
                put_rows(CX, CV, t // K, x, v)
                if form == ACTION:
                    for i in range(n):
                        CA[t // K, i] = a[i]
            a_lead = lead_accel(geo, rings, t, v[0])
            if store:
                j = t - t0
                put_rows(XS, VS, j, x, v)
                if form == ACTION:  # the partials read the held accelerations where they write
                    for i in range(n):
                        A[j, i] = a[i]
                accel_partials(rings, b, x, v, A[j], g, DG[j], DV[j], DVL[j], REF[j], DP[j], far, a_lead, t)
                get_row(a, A, j)
            else:
                accelerations(rings, b, x, v, a, g, far, a_lead, t)
            if s1.shape[0]:
                pen += accumulate(v, g, s1, s2)
                pen += state_terms(E, v, g)
                for i in range(n):
                    mg = min(mg, g[i])
            if s1.shape[0] and terms:
                put(v_before, v)
            advance(rings, b, x, v, a)
            e = cut_in_at(cuts, t)
            j_moved = -1
            if e >= 0:
                j_moved = moved[e] = cut_in(geo, rings, b, x, v, e)
            if s1.shape[0] and terms:  # summed with the penalty: both enter F as they are
                pen += step_terms(E, dt, v_before, v, j_moved)
        if store:
            put_rows(XS, VS, t1 - t0, x, v)
        return pen, mg

    return forward


@specialise(check_choice, calls={"forward": forward}, what="the adjoint")
def loss_and_grad_rings(flavour, form, geo):
    """The adjoint for a choice (better whole: the builder of the one kernel below)."""

    def loss_and_grad_rings(rings, x0, v0, steps, K, F, mean_speed, min_gap, grad, b0, b1):
        """F, dF/dp (into grad[b]) and what the forward pass measures, for rings b = b0 .. b1 - 1 of a batch, one
        after the other (``rings``: ringsumo.kernels.Rings). A batch shares its rings among the cores in blocks
        (ringsumo._jit.over_rings), each by this kernel, so each ring's arithmetic is the same (bit-equal).

        Better whole: a compiled kernel whose forward pass, checkpoints and backward recursion share the
        segment's stored states and partials and the adjoint vectors; split, each part would take those buffers
        as a dozen more arguments."""
        for b in range(b0, b1):
            n = x0.shape[1]
            av, dt = rings.av, rings.dt
            E = rings.energy  # the loss's terms of consecutive states: energy, braking (optimizer.loss)
            terms = has_step_terms(E)
            k, n_p = av.shape[0], rings.P.shape[2]
            n_states = steps + 1
            n_seg = (steps + K - 1) // K
            stored = K >= steps
            empty, none = np.empty((0, n)), np.empty(0)  # "not wanted" for forward's optional outputs
            no_seg = (empty, empty, empty, empty, empty, empty, np.empty((0, n), np.int64), np.empty((0, k, n_p)))
            seg = (
                np.empty((K + 1, n)),
                np.empty((K + 1, n)),
                np.empty((K, n)),
                np.empty((K, n)),
                np.empty((K, n)),
                np.empty((K, n)),
                np.empty((K, n), np.int64),
                np.zeros((K, k, n_p)),
            )
            XS, VS, A, DG, DV, DVL, REF, DP = seg
            # -- forward: the loss sums, and the one segment stored, or one checkpoint per segment ---------------
            x, v = x0[b].copy(), v0[b].copy()
            held = np.zeros(n)  # (not ``a``: the backward loop binds that to the stored rows)
            start_held(form, rings, b, held)
            s1, s2 = np.zeros(n), np.zeros(n)
            CA = np.empty((n_seg if (form == ACTION and not stored) else 0, n))
            moved = np.full(rings.cut_ins.shape[1], -1, np.int64)  # the vehicle each cut-in moved (cut_in)
            if stored:
                pen, mg = forward(rings, b, x, v, held, np.int64(0), steps, K, seg, s1, s2, empty, empty, CA, moved)
            else:
                CX, CV = np.empty((n_seg, n)), np.empty((n_seg, n))
                pen, mg = forward(rings, b, x, v, held, np.int64(0), steps, K, no_seg, s1, s2, CX, CV, CA, moved)
            gN = np.empty(n)
            for i in range(n):
                gN[i] = leader_gap(geo, rings, b, x, i)
            pen += accumulate(v, gN, s1, s2)
            pen += state_terms(E, v, gN)
            for i in range(n):
                mg = min(mg, gN[i])
            F[b] = finish(s1, s2, pen, n_states)
            mean_speed[b] = s1.sum() / (n_states * n)
            min_gap[b] = mg
            vbar = s1 / n_states
            # -- backward --------------------------------------------------------------------------------------
            lx, lv = np.empty(n), np.empty(n)
            for i in range(n):
                j = i + 1 if i < n - 1 else 0  # vehicle i's follower: its gap grows with x_i
                lx[i] = penalty_grad(gN[j]) - penalty_grad(gN[i])
                lv[i] = speed_grad(v[i], vbar[i])
            w_t, tau_t = E[TTC], E[TTC + 1]  # the time-to-collision term (optimizer.loss.state_terms): 0, none
            tg, tc = np.zeros(n), np.zeros(n)  # its partials at a state by each vehicle's gap and closing speed
            if w_t != 0.0:
                ttc_grads(w_t, tau_t, gN, v, tg, tc)
                for i in range(n):
                    j = i + 1 if i < n - 1 else 0
                    lx[i] += tg[j] - tg[i]
                    lv[i] += tc[i] - tc[j]
            g, pg = np.empty(n), np.empty(n)
            nlx, nlv = np.empty(n), np.empty(n)
            la = np.empty(n)
            le = np.zeros(n)  # the energy term's partials at state t (stay 0 without it)
            # humans with an action step between decisions: their planned speed's partial by the speed one state
            # back, times la, joins lambda_v of that state in the next iteration (0 for every other vehicle and form)
            carry = np.zeros(n)
            cuts = rings.cut_ins[b]
            for s in range(n_seg - 1, -1, -1):
                t0 = s * K
                t1 = min(t0 + K, steps)
                if not stored:
                    x, v = CX[s].copy(), CV[s].copy()
                    if form == ACTION:
                        for i in range(n):
                            held[i] = CA[s, i]
                    forward(rings, b, x, v, held, t0, t1, K, seg, none, none, empty, empty, empty, moved)
                for t in range(t1 - 1, t0 - 1, -1):
                    j = t - t0
                    xs, vs, a, dg, dv, dvl, ref = XS[j], VS[j], A[j], DG[j], DV[j], DVL[j], REF[j]
                    for i in range(n):
                        g[i] = leader_gap(geo, rings, b, xs, i)
                        pg[i] = penalty_grad(g[i])
                    if w_t != 0.0:  # the gap's partial joins the penalty's, the speeds' join the direct terms below
                        ttc_grads(w_t, tau_t, g, vs, tg, tc)
                        for i in range(n):
                            pg[i] += tg[i]
                    e = cut_in_at(cuts, t)
                    c = moved[e] if e >= 0 else -1  # the vehicle a cut-in moved after this step, or -1
                    if terms:
                        # a term of step t -> t+1 has a partial at each end: the one at s_t+1 completes lambda_t+1
                        # before it is pulled back, the one at s_t is a direct term of lambda_t, like speed_grad
                        for i in range(n):
                            if i == c:  # moved: no term of this step (optimizer.loss.step_terms)
                                le[i] = 0.0
                                continue
                            le[i], d_next = step_terms_grad(E, dt, vs, VS[j + 1], i)
                            lv[i] += d_next
                    if c >= 0:  # the cut-in, transposed: x_c' = x_i + length + gap, v_c' = max(v_i + dv, 0) of AV i
                        i_av = av[int(rings.cut_ins[b, e, 1])]
                        lx[i_av] += lx[c]
                        if VS[j + 1, c] > 0.0:
                            lv[i_av] += lv[c]
                        lx[c] = 0.0
                        lv[c] = 0.0
                    # one step, transposed: la = gamma lx' + eps lv';  lg = la dg  (gap_i = x_ref(i) - x_i + c)
                    #   lx = lx' + scatter_ref(lg) - lg + dl/dx
                    #   lv = alpha lx' + beta lv' + la dv + scatter_ref(la dvl) + dl/dv
                    for i in range(n):
                        alpha, beta, gamma, eps = step_vjp(flavour, form, vs[i], a[i], dt)
                        la[i] = gamma * lx[i] + eps * lv[i]
                        nlx[i] = lx[i] - la[i] * dg[i] + (pg[i + 1 if i < n - 1 else 0] - pg[i])
                        nlv[i] = alpha * lx[i] + beta * lv[i] + la[i] * dv[i] + speed_grad(vs[i], vbar[i]) + le[i]
                        nlv[i] += tc[i] - tc[i + 1 if i < n - 1 else 0]  # as the closer, and as its follower's leader
                        if form == ACTION:
                            nlv[i] += carry[i]
                            carry[i] = 0.0
                    for i in range(n):
                        r = ref[i]
                        if form == ACTION and r < 0:  # a held step: no leader, a partial one state back
                            carry[i] = la[i] * dvl[i]
                            continue
                        nlx[r] += la[i] * dg[i]
                        nlv[r] += la[i] * dvl[i]
                    for q in range(k):
                        w = la[av[q]]
                        for m in range(n_p):
                            grad[b, q, m] += w * DP[j, q, m]
                    lx, nlx = nlx, lx
                    lv, nlv = nlv, lv

    return loss_and_grad_rings


def differentiates(problem) -> bool:
    """Whether the adjoint runs this problem (a Horizon, or Members: every member's): not where the humans are
    EIDM's (ringsumo.models.eidm has no partials). A problem of another family (the calibration's, which has
    its own adjoint) does."""
    problems = getattr(problem, "problems", [problem])
    return all(getattr(q, "system", None) is None or q.system.form != EIDM for q in problems)


def loss_and_grad(problem, p, memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB) -> GradientResult:
    """F and dF/dp for the horizon ``problem`` (ringsumo.ring.Horizon) under controller parameters p
    ((P,) or a batch (B, P))."""
    if isinstance(problem, Members):  # ringsumo.ring.Members: its members' losses joined (mean, worst, CVaR)
        rs = [loss_and_grad(q, p, memory_budget_mb) for q in problem.problems]

        def each(field: str) -> np.ndarray:
            return np.stack([np.asarray(getattr(r, field)) for r in rs])

        W = problem.weights(each("loss"))
        return GradientResult(
            loss=problem.join(problem.regrets(each("loss")), W),
            grad=problem.join(each("grad"), W),
            mean_speed=each("mean_speed").mean(axis=0),
            min_gap=each("min_gap").min(axis=0),
            segment_steps=min(r.segment_steps for r in rs),
            stored_mb=max(r.stored_mb for r in rs),
            grad_finite=all(r.grad_finite for r in rs),
            param_names=rs[0].param_names,
            params=rs[0].params,
        )
    system = problem.system
    if np.iscomplexobj(p):
        raise TypeError("loss_and_grad is real-valued; differentiate rollouts for a complex-step check")
    if not differentiates(problem):
        raise ConfigError(
            "scenario.sumo.human_model",
            "the adjoint does not run EIDM humans (their action points and stop list are discrete: no partials); "
            "use a gradient-free method (method = global, polish = 0)",
        )
    batched = problem.batched or (p is not None and np.ndim(p) == 2)
    rings, x0, v0 = problem.kernel_input(p)
    B = x0.shape[0]
    steps = problem.steps
    K = segment_length(problem, steps, memory_budget_mb)
    F, ms, mg = np.empty(B), np.empty(B), np.empty(B)
    grad = np.zeros(rings.P.shape)
    over_rings(loss_and_grad_rings[system.choice], B, rings, x0, v0, steps, K, F, ms, mg, grad)
    g = system.layout.reduce(grad[..., : system.layout.P])  # (a row's appended inputs have no gradient)
    n_seg = -(-steps // K)
    mb = (_bytes_per_step(problem) * (K + 1) + (16 * system.n * n_seg if K < steps else 0)) / 2**20
    # Where the linearised dynamics grow fast (a stop-and-go wave, steep controller gains) the exact adjoint
    # can outgrow float range over a long horizon; the result then says so (grad_finite).
    return GradientResult(
        loss=F if batched else float(F[0]),
        grad=g if batched else g[0],
        mean_speed=ms if batched else float(ms[0]),
        min_gap=mg if batched else float(mg[0]),
        segment_steps=K,
        stored_mb=float(mb),
        grad_finite=bool(np.all(np.isfinite(g))),
        param_names=tuple(problem.spec.param_names),
        params=None if p is None else np.asarray(p, dtype=float),
    )


check_cache()  # the optimizer's kernels (see ringsumo._jit)
