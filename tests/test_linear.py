"""Linear Floquet theory: multipliers, neutral curve, critical point, Gamma_c, dispersion."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vibsand.errors import InputError
from vibsand.theory import ball, linear

TWO_PI = 2 * math.pi

# the paper's three fits to Bizon et al. (h0 = 2.98 mm): (B, D1 * omega, D2 * omega)
FITS = [(0.08, 2.1, 0.12), (0.14, 0.93, 0.94), (0.3, 0.1, 1.9)]
EXPERIMENT = {1.0: 2.7, 4.0: 2.3}


def _logu(lo, hi):
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


@settings(max_examples=600, deadline=None)
@given(q=st.floats(0.0, 30.0), v0=_logu(1e-4, 300.0), B=st.one_of(st.just(0.0), _logu(1e-4, 30.0)),
       D1=_logu(1e-3, 30.0), D2=_logu(1e-3, 30.0), T=_logu(1e-2, 60.0))
def test_instability_only_through_a_real_multiplier_below_minus_one(q, v0, B, D1, D2, T):
    sp, sm = linear.multipliers(q, v0, B, D1, D2, T)
    dom = sp if abs(sp) >= abs(sm) else sm
    if abs(dom) > 1 + 1e-12:
        assert dom.imag == 0.0
        assert dom.real < -1.0
    # never a real multiplier above +1 and complex pairs stay inside: |s|^2 = s1 s2 < 1
    for s in (sp, sm):
        assert not (s.real > 1 + 1e-12 and s.imag == 0)
        if s.imag != 0:
            assert abs(s) <= 1 + 1e-12


@settings(max_examples=300, deadline=None)
@given(q=st.floats(0.05, 5.0), B=_logu(1e-3, 3.0), D1=_logu(1e-2, 3.0), D2=_logu(1e-2, 3.0), T=_logu(0.3, 20.0))
def test_multiplier_is_minus_one_on_the_neutral_curve(q, B, D1, D2, T):
    v0c = linear.neutral_v0(q, B, D1, D2, T)
    assert v0c > 0
    assume(np.isfinite(v0c))            # beyond 1e308 (e^{Q^2} with Q^2 > 709) the kick is just inf
    sp, sm = linear.multipliers(q, v0c, B, D1, D2, T)
    s1 = math.exp(-D1 * q * q * T)
    s2 = math.exp(-(B + D2 * q * q) * T)
    # s = -1 is a root of s^2 - 2 rho s + s1 s2 = 0; the other root is -s1 s2 (product of roots)
    near = sm if abs(sm + 1) <= abs(sp + 1) else sp
    other = sp if near is sm else sm
    if abs(1 - s1 * s2) > 1e-3:          # away from a double root the root itself is well conditioned
        assert abs(near + 1) < 1e-9
        assert abs(other + s1 * s2) < 1e-9
    # the characteristic polynomial at s = -1, relative to its terms
    rho = 0.5 * (sp + sm).real
    assert abs(1 + 2 * rho + s1 * s2) < 1e-12 * (1 + 2 * abs(rho) + s1 * s2)


def test_neutral_curve_separates_stable_from_unstable_kicks():
    q, B, D1, D2, T = 0.7, 0.1, 0.5, 0.3, TWO_PI / 1.5
    v0c = linear.neutral_v0(q, B, D1, D2, T)
    for fac, unstable in ((0.99, False), (1.01, True)):
        s = linear.dominant_multiplier(q, fac * v0c, B, D1, D2, T)
        assert (abs(s) > 1) == unstable


def test_multipliers_vectorised_equal_scalar(rng):
    q = rng.uniform(0, 3, 40)
    v0 = rng.uniform(0, 10, 40)
    sp, sm = linear.multipliers(q, v0, 0.1, 0.7, 0.4, 2.0)
    for i in range(q.size):
        a, b = linear.multipliers(float(q[i]), float(v0[i]), 0.1, 0.7, 0.4, 2.0)
        assert a == sp[i] and b == sm[i]


def test_uniform_mode_has_multipliers_one_and_exp_minus_beta():
    sp, sm = linear.multipliers(0.0, 5.0, 0.2, 1.0, 1.0, 3.0)
    assert sorted([sp.real, sm.real]) == pytest.approx([math.exp(-0.6), 1.0], abs=1e-15)
    assert linear.neutral_v0(0.0, 0.2, 1.0, 1.0, 3.0) == math.inf


def test_equal_decay_rates_are_handled_without_zero_over_zero():
    # sigma1 = sigma2 when B + D2 q^2 = D1 q^2
    q, D1, D2 = 1.0, 1.5, 1.0
    B = (D1 - D2) * q * q
    sp, sm = linear.multipliers(q, 2.0, B, D1, D2, 1.0)
    sp2, sm2 = linear.multipliers(q, 2.0, B * (1 + 1e-9), D1, D2, 1.0)
    assert np.isfinite(sp) and sp == pytest.approx(sp2, rel=1e-7) and sm == pytest.approx(sm2, rel=1e-7)
    assert np.isfinite(linear.neutral_v0(q, B, D1, D2, 1.0))


def test_beta_to_infinity_gives_Q2c_root_of_exp_x_times_x_minus_one_and_q_c_0451_sqrt_omega_over_D1():
    x = linear.Q2_BETA_INF
    assert math.exp(x) * (x - 1) == pytest.approx(1.0, abs=1e-15)
    assert x == pytest.approx(1.2785, abs=1e-4)
    for delta in (0.057, 1.0, 19.0):
        assert linear.critical_Q2(1e7, delta) == pytest.approx(x, abs=1e-5)
    for delta in (0.057, 19.0):                    # the approach is ~ 1/beta
        errs = [abs(linear.critical_Q2(beta, delta) - x) for beta in (10.0, 100.0, 1e3, 1e5)]
        assert errs[0] > errs[1] > errs[2] > errs[3]
    omega, D1 = 2.0, 0.3
    B = 1e7 * omega / TWO_PI                       # beta = B T = 1e7
    c = linear.critical(B=B, D1=D1, D2=0.5, omega=omega)
    assert c.q_c / math.sqrt(omega / D1) == pytest.approx(0.451, abs=5e-4)
    assert c.q_c / math.sqrt(omega / D1) == pytest.approx(math.sqrt(x / TWO_PI), rel=1e-5)


@pytest.mark.parametrize("B,D1,D2,omega", [(0.08, 2.1, 0.12, 1.0), (0.3, 0.1 / 4, 1.9 / 4, 4.0), (0.0, 0.5, 0.5, 2.0),
                                           (2.0, 0.05, 3.0, 0.5)])
def test_critical_point_is_the_converged_minimum_of_the_neutral_curve(B, D1, D2, omega):
    from scipy.optimize import minimize_scalar

    c = linear.critical(B=B, D1=D1, D2=D2, omega=omega)
    T = TWO_PI / omega
    beta, delta = B * T, D2 / D1
    # stationary to rounding: d log v0_c / d Q^2 = 0 to 1e-12 at Q_c^2
    assert abs(linear._dlog_F(c.Q2_c, beta, delta)) < 1e-12
    # the bracket of the derivative's sign change is [Q2 (1 - 1e-10), Q2 (1 + 1e-10)]
    assert linear._dlog_F(c.Q2_c * (1 - 1e-10), beta, delta) < 0 < linear._dlog_F(c.Q2_c * (1 + 1e-10), beta, delta)
    # an independent bounded minimisation agrees (to its own 1e-8 precision)
    v = lambda lq: float(linear.neutral_v0(math.exp(lq), B, D1, D2, T))  # noqa: E731
    r = minimize_scalar(v, bounds=(math.log(c.q_c) - 2, math.log(c.q_c) + 2), method="bounded",
                        options={"xatol": 1e-12})
    assert math.exp(r.x) == pytest.approx(c.q_c, rel=1e-6)
    assert c.v0_c == pytest.approx(float(linear.neutral_v0(c.q_c, B, D1, D2, T)), rel=1e-14)
    assert c.v0_c <= r.fun * (1 + 1e-14)
    assert c.Q2_c == pytest.approx(D1 * c.q_c**2 * T, rel=1e-14)
    assert c.wavelength == pytest.approx(TWO_PI / c.q_c, rel=1e-15)
    assert c.f_c == pytest.approx(c.v0_c * omega, rel=1e-15)


def test_gamma_c_inverts_f_on_its_rising_branch():
    from scipy.optimize import brentq

    c = linear.critical(B=0.14, D1=0.93, D2=0.94, omega=1.0)
    # an independent inversion: the first grid cell of (1, Gamma_lock) where f reaches f_c,
    # then Brent's root in that cell; Gamma_c must be that first crossing
    grid = np.linspace(1.0 + 1e-9, ball.GAMMA_LOCK, 4001)
    k = int(np.argmax(ball.impact_speed(grid) >= c.f_c))
    assert k > 0, "f never reaches f_c below the locked state"
    first = brentq(lambda g: float(ball.impact_speed(g)) - c.f_c, grid[k - 1], grid[k], xtol=1e-15, rtol=1e-15)
    assert c.Gamma_c == pytest.approx(first, rel=1e-12)
    assert float(ball.impact_speed(c.Gamma_c)) == pytest.approx(c.f_c, abs=1e-12)
    # the rising branch: f stays below f_c on the whole of (1, Gamma_c) and rises through it
    below = np.linspace(1.0 + 1e-9, c.Gamma_c, 2001)[:-1]
    assert np.all(ball.impact_speed(below) < c.f_c)
    assert float(ball.impact_speed(c.Gamma_c * (1 + 1e-6))) > c.f_c
    f = np.array([0.5, 3.0, 6.0, 7.0])
    g = linear.gamma_for_impact_speed(f)
    np.testing.assert_allclose(ball.impact_speed(g[:3]), f[:3], atol=1e-12)
    assert np.isnan(g[3]) and linear.gamma_for_impact_speed(7.0) is None


def test_gamma_c_of_the_papers_three_fits_is_near_the_experiment(capsys):
    lines, worst = [], 0.0
    for omega, expt in EXPERIMENT.items():
        for B, d1, d2 in FITS:
            c = linear.critical(B=B, D1=d1 / omega, D2=d2 / omega, omega=omega)
            assert c.Gamma_c is not None, c.reason
            lines.append(f"omega={omega:g} B={B:g} D1={d1:g}/omega D2={d2:g}/omega: Gamma_c = {c.Gamma_c:.4f} "
                         f"(experiment {expt}), q_c = {c.q_c:.4f}")
            worst = max(worst, abs(c.Gamma_c - expt))
            assert abs(c.Gamma_c - expt) < 0.25
    with capsys.disabled():
        print("\n" + "\n".join(lines))
    # Gamma_c decreases with frequency for every fit, as in the experiment
    for B, d1, d2 in FITS:
        g1 = linear.critical(B=B, D1=d1, D2=d2, omega=1.0).Gamma_c
        g4 = linear.critical(B=B, D1=d1 / 4, D2=d2 / 4, omega=4.0).Gamma_c
        assert g4 < g1


def test_unreachable_gamma_c_is_reported_with_the_reason():
    c = linear.critical(B=0.5, D1=3.0, D2=3.0, omega=1.0)
    assert c.f_c > TWO_PI
    assert c.Gamma_c is None
    assert "exceeds" in c.reason and f"{c.f_c:.6g}" in c.reason and "6.28319" in c.reason


def test_dispersion_relation_for_D_proportional_to_one_over_omega():
    om = np.array([0.5, 1.0, 2.0, 4.0])
    B, d1, d2 = 0.08, 2.1, 0.12
    q = linear.dispersion(om, B=B, d1=d1, d2=d2)
    for w, qc in zip(om, q):
        assert qc == pytest.approx(linear.critical(B=B, D1=d1 / w, D2=d2 / w, omega=w).q_c, rel=1e-13)
    assert np.all(np.diff(q) > 0)
    # at B = 0, Q_c depends on delta only, so q_c = omega sqrt(Q_c^2 / (2 pi d1)) is linear in omega
    q0 = linear.dispersion(om, B=0.0, d1=d1, d2=d2)
    np.testing.assert_allclose(q0 / om, q0[0] / om[0], rtol=1e-12)


def test_q_c_scales_as_sqrt_omega_at_fixed_coefficients_without_friction():
    qs = [linear.critical(B=0.0, D1=0.4, D2=0.7, omega=w).q_c for w in (1.0, 4.0)]
    assert qs[1] / qs[0] == pytest.approx(2.0, rel=1e-12)


@pytest.mark.parametrize("kw,field", [
    (dict(B=0.1, D1=0.0, D2=1.0, omega=1.0), "D1"),
    (dict(B=0.1, D1=-1.0, D2=1.0, omega=1.0), "D1"),
    (dict(B=0.1, D1=1.0, D2=0.0, omega=1.0), "D2"),
    (dict(B=-0.1, D1=1.0, D2=1.0, omega=1.0), "B"),
    (dict(B=0.1, D1=1.0, D2=1.0, omega=0.0), "omega"),
    (dict(B=0.1, D1=1.0, D2=1.0, omega=-2.0), "omega"),
    (dict(B=float("nan"), D1=1.0, D2=1.0, omega=1.0), "B"),
    (dict(B=0.1, D1=float("inf"), D2=1.0, omega=1.0), "D1"),
])
def test_bad_coefficients_raise_input_error_naming_the_field(kw, field):
    with pytest.raises(InputError) as e:
        linear.critical(**kw)
    assert e.value.field == field
    if field in ("D1", "D2") and math.isfinite(kw[field]):
        assert "ill-posed" in str(e.value)


def test_bad_mode_arguments_raise_input_error():
    for args, field in [((-1.0, 1.0, 0.1, 1.0, 1.0, 1.0), "q"), ((1.0, -1.0, 0.1, 1.0, 1.0, 1.0), "v0"),
                        ((1.0, 1.0, 0.1, 1.0, 1.0, 0.0), "T"), ((np.array([1.0, np.nan]), 1.0, 0.1, 1.0, 1.0, 1.0), "q"),
                        ((1.0, 1.0, 0.1, 1.0, np.array([1.0, -2.0]), 1.0), "D2")]:
        with pytest.raises(InputError) as e:
            linear.multipliers(*args)
        assert e.value.field == field
    with pytest.raises(InputError) as e:
        linear.neutral_v0(-0.5, 0.1, 1.0, 1.0, 1.0)
    assert e.value.field == "q"
    with pytest.raises(InputError) as e:
        linear.dispersion([1.0, -1.0], B=0.1, d1=1.0, d2=1.0)
    assert e.value.field == "omega"
