"""Each controller's regimes and each model's analytic partials (against complex-step derivatives)."""

import math

import numpy as np
import pytest

from ringsumo.models import follower_stopper as fs
from ringsumo.models import linear_cav as lin
from ringsumo.models import pi_saturation as pi
from ringsumo.models.controllers import (
    CONTROLLERS,
    idm_paper_accel,
    idm_paper_partials_of,
    idm_sumo_accel,
    idm_sumo_partials_of,
)
from ringsumo.models.idm import (
    free_term,
    free_term_paper,
    idm_paper,
    idm_paper_partials,
    idm_sumo,
    idm_sumo_partials,
)

FS_P = np.array(CONTROLLERS["fs"].default_params)  # d1..d3, dx1..dx3 = 4.5, 5.25, 6.0, U = 16.4, k = 1
PI_P = np.array(CONTROLLERS["pi"].default_params)  # U 15, v_catch 1, g_l 7, g_u 30, gamma 2, dxs 4, t_s 2, k 4
LIN_P = np.array(CONTROLLERS["linear"].x0)  # s_jam 1, kappa .6, v_max 16, alpha .2, beta0 .4, s_short 30, s_long 70


def _a(f, gap, v, vl, p):
    return float(f(gap, v, vl, np.asarray(p, dtype=float)))


class TestPISaturation:
    def test_far_behind_tracks_target_plus_catch_up(self):
        # alpha = 1, beta = 1/2: half way from v to U + v_catch, tracked with k = 4 /s
        assert _a(pi.accel, 100.0, 14.0, 14.0, PI_P) == pytest.approx(min(4 * 0.5 * (16.0 - 14.0), pi.A_MAX))

    def test_catch_up_ramps_between_g_l_and_g_u(self):
        p = PI_P.copy()
        p[7] = 0.1  # a small gain keeps the clamp out of the way
        # gap 18.5 m: half way from g_l = 7 to g_u = 30, so v_target = U + v_catch / 2
        assert _a(pi.accel, 18.5, 15.0, 15.0, p) == pytest.approx(0.1 * 0.5 * (15.5 - 15.0))

    def test_inside_the_safety_distance_follows_the_leader(self):
        # gap below dxs: alpha = 0, beta = 1, v_cmd = v_l
        assert _a(pi.accel, 3.0, 10.0, 9.5, PI_P) == pytest.approx(4 * (9.5 - 10.0))

    def test_safety_distance_widens_with_the_approach_speed(self):
        # 10 m gap closing at 5 m/s: dxs = 2 s x 5 m/s = 10 m, alpha = 0: the leader's speed, not the target
        assert _a(pi.accel, 10.0, 15.0, 10.0, PI_P) == pytest.approx(pi.A_MIN)  # 4 (10 - 15), clamped
        # the same gap at the same speeds apart: the floor of 4 m, alpha = 1: a blend towards the target
        assert _a(pi.accel, 10.0, 10.0, 15.0, PI_P) > 0

    def test_clamp(self):
        assert _a(pi.accel, 0.5, 30.0, 0.0, PI_P) == pi.A_MIN
        assert _a(pi.accel, 200.0, 0.0, 30.0, PI_P) == pi.A_MAX

    def test_g_u_must_exceed_g_l(self):
        from ringsumo.errors import ConfigError

        bad = PI_P.copy()
        bad[3] = bad[2]
        with pytest.raises(ConfigError, match="params.g_u: must be greater than g_l"):
            CONTROLLERS["pi"].check_params(bad)


class TestFollowerStopper:
    def test_stop_region_commands_zero_speed(self):
        assert _a(fs.accel, 4.0, 1.0, 1.0, FS_P) == pytest.approx(-1.0)  # k (0 - v)

    def test_slow_region_scales_leader_speed(self):
        # no closing speed: dx = dx0; gap halfway between dx1 and dx2 -> v_cmd = vbar / 2
        assert _a(fs.accel, 4.875, 0.0, 10.0, FS_P) == pytest.approx(2.0)  # clipped at A_MAX
        assert _a(fs.accel, 4.875, 4.0, 10.0, FS_P) == pytest.approx(5.0 - 4.0)

    def test_follow_region_uses_leader_speed_not_ego(self):
        # gap halfway between dx2 and dx3: v_cmd = vbar + (U - vbar)/2 with vbar = v_l = 14 (Stern et al.);
        # Flow's copy would use the ego speed 13.5 there and give 1.45
        a = _a(fs.accel, 5.625, 13.5, 14.0, FS_P)
        assert a == pytest.approx((14.0 + (16.4 - 14.0) / 2) - 13.5)

    def test_free_region_tracks_U(self):
        assert _a(fs.accel, 50.0, 15.0, 20.0, FS_P) == pytest.approx(1.4)

    def test_closing_speed_widens_thresholds(self):
        # closing at 3 m/s: dx1 = 4.5 + 9/3 = 7.5 > gap 6.5 -> stop region
        assert _a(fs.accel, 6.5, 3.0, 0.0, FS_P) == pytest.approx(-3.0)

    def test_crossed_thresholds_stop_first(self):
        # dx1 = 7 > dx2 = 3 (inside the paper's bounds): below dx1 the command is still zero
        p = np.array([2.0, 0.4, 0.4, 7.0, 3.0, 7.5, 15.0, 1.0])
        assert _a(fs.accel, 6.0, 1.0, 1.0, p) == pytest.approx(-1.0)
        # at and above dx1 the follow region (dx2 <= gap < dx3) applies
        assert _a(fs.accel, 7.25, 14.0, 14.0, p) == pytest.approx(14.0 + 1.0 * (4.25 / 4.5) - 14.0)

    def test_clamp(self):
        assert _a(fs.accel, 3.0, 20.0, 20.0, FS_P) == fs.A_MIN
        assert _a(fs.accel, 500.0, 0.0, 20.0, FS_P) == fs.A_MAX


class TestLinear:
    def test_short_gap_uses_alpha_beta0(self):
        a = _a(lin.accel, 20.0, 8.0, 10.0, LIN_P)  # V = min(.6 * 19, 16) = 11.4, W = 10
        assert a == pytest.approx(0.2 * (11.4 - 8.0) + 0.4 * (10.0 - 8.0))

    def test_ramp_between_short_and_long(self):
        a = _a(lin.accel, 50.0, 8.0, 10.0, LIN_P)  # B = .4 * (70 - 50)/40 = .2; V capped at 16
        assert a == pytest.approx(0.2 * (16.0 - 8.0) + 0.2 * (10.0 - 8.0))

    def test_long_gap_tracks_range_policy(self):
        assert _a(lin.accel, 80.0, 8.0, 10.0, LIN_P) == pytest.approx(16.0 - 8.0)

    def test_leader_speed_capped_at_v_max(self):
        a = _a(lin.accel, 10.0, 5.0, 30.0, LIN_P)
        assert a == pytest.approx(0.2 * (0.6 * 9.0 - 5.0) + 0.4 * (16.0 - 5.0))


class TestIDM:
    def test_paper_form_equilibrium_zero(self):
        h = dict(v0=33.33, T=1.2, s0=2.0, a=1.1, b=1.5)
        v = 15.0
        s_eq = (2.0 + 1.2 * v) / np.sqrt(1 - (v / 33.33) ** 4)
        assert idm_paper(s_eq, v, v, *h.values(), 4.0) == pytest.approx(0.0, abs=1e-12)
        assert idm_sumo(s_eq, v, v, *h.values(), free_term(v, 33.33, 4.0)) == pytest.approx(0.0, abs=1e-12)

    def test_sumo_form_clamps_dynamic_term(self):
        # leader much faster: paper's s* may drop below s0, SUMO's never does
        h = dict(v0=33.33, T=1.2, s0=2.0, a=1.1, b=1.5)
        gap, v, vl = 10.0, 1.0, 20.0
        s_paper = 2.0 + 1.2 - 19.0 / (2 * np.sqrt(1.65))
        assert idm_paper(gap, v, vl, *h.values(), 4.0) == pytest.approx(
            1.1 * (1 - (1 / 33.33) ** 4 - (s_paper / gap) ** 2)
        )
        assert idm_sumo(gap, v, vl, *h.values(), free_term(v, 33.33, 4.0)) == pytest.approx(
            1.1 * (1 - (1 / 33.33) ** 4 - (2.0 / gap) ** 2)
        )

    def test_controller_clamp(self):
        p = np.array([33.33, 1.2, 2.0, 1.1, 1.5])
        assert idm_paper_accel(0.5, 20.0, 0.0, np.append(p, 4.0)) == -7.0  # (the humans' delta appended)

    def test_sumo_form_uses_c_pow_and_paper_form_rounds_correctly(self):
        # SUMO calls C's pow: the sumo form must too, to the bit
        rng = np.random.default_rng(5)
        v = rng.uniform(0.0, 30.0, 20000)
        assert all(free_term(x, 33.33, 4.0) == math.pow(x / 33.33, 4.0) for x in v)
        # the paper's form: (v/v0)^4 correctly rounded (exact rational arithmetic is the judge)
        from fractions import Fraction

        for x in v[:300]:
            u = x / 33.33
            exact = Fraction(u) ** 4
            got = free_term_paper(x, 33.33, 4.0)
            assert abs(Fraction(got) - exact) <= abs(Fraction(math.pow(u, 4.0)) - exact)
            assert abs(Fraction(got) - exact) <= Fraction(math.ulp(got)) / 2
        assert free_term_paper(15.0, 33.33, 3.5) == math.pow(15.0 / 33.33, 3.5)


def _complex_step_check(partials, accel, gap, v, vl, p, n_p):
    """The compiled scalar functions at every sample point: partials against complex-step derivatives of the
    very accel code (compiled for complex128)."""
    h = 1e-30
    m = len(gap)
    a, dg, dv, dvl = (np.empty(m) for _ in range(4))
    dp = np.empty((m, n_p))
    cs = np.empty((m, 3 + n_p))
    pc = p.astype(complex)
    for s in range(m):
        a[s], dg[s], dv[s], dvl[s] = partials(gap[s], v[s], vl[s], p, dp[s])
        cs[s, 0] = accel(gap[s] + 1j * h, complex(v[s]), complex(vl[s]), pc).imag / h
        cs[s, 1] = accel(complex(gap[s]), v[s] + 1j * h, complex(vl[s]), pc).imag / h
        cs[s, 2] = accel(complex(gap[s]), complex(v[s]), vl[s] + 1j * h, pc).imag / h
        for j in range(n_p):
            q = pc.copy()
            q[j] += 1j * h
            cs[s, 3 + j] = accel(complex(gap[s]), complex(v[s]), complex(vl[s]), q).imag / h
    np.testing.assert_allclose(cs[:, 0], dg, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cs[:, 1], dv, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cs[:, 2], dvl, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cs[:, 3:], dp, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(a, [accel(gap[s], v[s], vl[s], p) for s in range(m)])


@pytest.mark.parametrize("name", ["fs", "linear", "pi", "idm-paper", "idm-sumo"])
def test_controller_partials_match_complex_step(name):
    rng = np.random.default_rng(1)
    m = 400
    gap = rng.uniform(2.0, 90.0, m)
    v = rng.uniform(0.0, 25.0, m)
    vl = np.clip(v + rng.normal(0, 3, m), 0, None)
    if name == "fs":
        accel, partials, p = fs.accel, fs.partials, FS_P
    elif name == "linear":
        accel, partials, p = lin.accel, lin.partials, LIN_P
    elif name == "pi":
        # a small gain keeps most samples off the acceleration clamp, so every branch's partials are tested
        accel, partials, p = pi.accel, pi.partials, PI_P * np.array([1, 1, 1, 1, 1, 1, 1, 0.1]) * 1.013
    else:
        # the kernels' functions of the form, the humans' delta appended to the row (ControllerSpec.appends_delta)
        own_a, own_p = (
            (idm_paper_accel, idm_paper_partials_of) if name == "idm-paper" else (idm_sumo_accel, idm_sumo_partials_of)
        )

        def accel(g, v_, l_, p_):
            return own_a(g, v_, l_, np.append(p_, 4.0))

        def partials(g, v_, l_, p_, dp):
            d6 = np.zeros(6, dp.dtype)
            r = own_p(g, v_, l_, np.append(p_, 4.0), d6)
            dp[:] = d6[:5]
            return r

        p = np.array(CONTROLLERS["idm"].x0)
    _complex_step_check(partials, accel, gap, v, vl, p, len(p))


@pytest.mark.parametrize("form", ["paper", "sumo"])
def test_human_idm_partials_match_complex_step(form):
    rng = np.random.default_rng(2)
    gap = rng.uniform(1.0, 80.0, 300)
    v = rng.uniform(0.0, 30.0, 300)
    vl = rng.uniform(0.0, 30.0, 300)
    pr = np.array([33.33, 1.2, 2.0, 1.1, 1.5])

    def accel(g, v_, l_, p):
        if form == "paper":
            return idm_paper(g, v_, l_, p[0], p[1], p[2], p[3], p[4], 4.0)
        return idm_sumo(g, v_, l_, p[0], p[1], p[2], p[3], p[4], free_term(v_, p[0], 4.0))

    def partials(g, v_, l_, p, dp):
        fp = idm_paper_partials if form == "paper" else idm_sumo_partials
        extra = (4.0,) if form == "paper" else (free_term(v_, p[0], 4.0), 4.0)
        r = fp(g, v_, l_, p[0], p[1], p[2], p[3], p[4], *extra)
        dp[:] = r[4:]
        return r[:4]

    _complex_step_check(partials, accel, gap, v, vl, pr, 5)


def test_batched_parameters_broadcast_over_avs():
    """One place lays parameters out for the kernels: a batch of shared vectors gives every AV its batch row;
    per-AV vectors give each AV its own."""
    from ringsumo.ring import ParamLayout

    p = np.stack([FS_P, FS_P * 1.1])
    P, batched = ParamLayout(8, 2, per_av=False).expand(p)
    assert batched and P.shape == (2, 2, 8)
    assert np.array_equal(P[0, 1], FS_P) and np.array_equal(P[1, 0], FS_P * 1.1)
    assert _a(fs.accel, 5.0, 10.0, 10.0, P[0, 0]) == _a(fs.accel, 5.0, 10.0, 10.0, FS_P)
    assert _a(fs.accel, 20.0, 10.0, 10.0, P[1, 1]) == _a(fs.accel, 20.0, 10.0, 10.0, FS_P * 1.1)
    Q, batched = ParamLayout(8, 2, per_av=True).expand(np.concatenate([FS_P, FS_P * 1.1]))
    assert not batched and np.array_equal(Q[0], p)
    G = np.arange(16.0).reshape(1, 2, 8)
    assert np.array_equal(ParamLayout(8, 2, per_av=False).reduce(G)[0], G[0].sum(axis=0))
    assert np.array_equal(ParamLayout(8, 2, per_av=True).reduce(G)[0], G.ravel())
