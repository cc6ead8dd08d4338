"""The completely inelastic ball: landing solver accuracy, attractor structure, known bifurcations."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from vibsand.errors import InputError
from vibsand.theory import ball

TWO_PI = 2 * math.pi
G_LOCK = math.sqrt(1 + math.pi**2)
G_PD = math.sqrt(4 + math.pi**2)


def _independent_landing(gamma: float, phi0: float) -> tuple[float, float]:
    """First landing after phi0 by a dense sign scan of y_b - y_p and scipy brentq at xtol 1e-14."""

    def delta(phi):
        t = phi - phi0
        return gamma * math.sin(phi0) + gamma * math.cos(phi0) * t - 0.5 * t * t - gamma * math.sin(phi)

    grid = phi0 + np.linspace(1e-4, 25.0, 250001)
    t = grid - phi0
    vals = gamma * math.sin(phi0) + gamma * math.cos(phi0) * t - 0.5 * t * t - gamma * np.sin(grid)
    j = int(np.flatnonzero(vals < 0)[0])
    assert vals[j - 1] > 0
    phi1 = brentq(delta, grid[j - 1], grid[j], xtol=1e-14, rtol=1e-15, maxiter=200)
    f = gamma * (math.cos(phi1) - math.cos(phi0)) + (phi1 - phi0)
    return phi1, f


def test_flight_time_is_one_period_at_sqrt_one_plus_pi_squared():
    at = ball.attractor([G_LOCK])
    assert at.period[0] == 1 and at.n_flights[0] == 1
    assert at.landing[0, 0] - at.takeoff[0, 0] == pytest.approx(TWO_PI, abs=1e-10)
    assert at.f[0, 0] == pytest.approx(TWO_PI, abs=1e-10)
    phi0 = math.asin(1 / G_LOCK)
    phi1, f = ball.flight(G_LOCK, phi0)
    assert float(phi1) - phi0 == pytest.approx(TWO_PI, abs=1e-10)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_impact_speed_is_two_pi_across_the_locked_state(seed):
    g = np.linspace(G_LOCK + 1e-3, G_PD - 1e-3, 60)
    at = ball.attractor(g, seed=seed)
    assert np.all(at.period == 1) and np.all(at.n_flights == 1) and not at.chaotic.any()
    np.testing.assert_allclose(at.f[:, 0], TWO_PI, atol=1e-10)
    # never rests: the ball lands exactly one period after its take-off and leaves at once
    np.testing.assert_allclose(at.landing[:, 0], at.takeoff[:, 0] + TWO_PI, atol=1e-10)
    assert np.all(g * np.sin(at.landing[:, 0]) > 1)
    np.testing.assert_allclose(ball.impact_speed(g), TWO_PI, atol=1e-10)


@pytest.mark.parametrize("d", [1e-3, 1e-4])
def test_first_period_doubling_is_at_sqrt_four_plus_pi_squared(d):
    at = ball.attractor([G_PD - d, G_PD + d])
    assert at.period[0] == 1 and at.n_flights[0] == 1
    assert at.period[1] == 2 and at.n_flights[1] == 2
    f_lo, f_hi = sorted(at.f[1, :2])
    assert f_lo < TWO_PI < f_hi          # two different kicks, T1 + T2 = 2T
    assert at.landing[1, 1] - at.takeoff[1, 0] == pytest.approx(2 * TWO_PI, abs=1e-9)


def test_no_flights_and_zero_impact_speed_for_gamma_at_most_one():
    g = np.array([0.0, 0.3, 0.999, 1.0])
    at = ball.attractor(g)
    assert np.all(at.n_flights == 0) and np.all(at.period == 1) and np.all(at.span == 1)
    assert np.all(at.f_mean() == 0) and np.all(np.isnan(at.f))
    assert np.all(ball.impact_speed(g) == 0)


def test_impact_speed_matches_independent_high_precision_solve(rng):
    gammas = rng.uniform(1.02, 8.0, 25)
    for g in gammas:
        a = math.asin(1 / g)
        # a take-off after rest and a take-off straight from a landing (Gamma sin(phi0) > 1)
        for phi0 in (a, a + rng.uniform(0.05, 0.95) * (math.pi - 2 * a)):
            phi1_ref, f_ref = _independent_landing(g, phi0)
            phi1, f = ball.flight(g, phi0)
            assert float(phi1) == pytest.approx(phi1_ref, abs=1e-9)
            assert float(f) == pytest.approx(f_ref, abs=1e-8)


def test_landing_equation_residual_is_at_rounding_level_and_landing_is_the_first_contact(rng):
    g = rng.uniform(1.0001, 8.0, 400)
    at = ball.attractor(g)
    for i in range(g.size):
        n = at.n_flights[i]
        t0, t1 = at.takeoff[i, :n], at.landing[i, :n]
        res = ball.landing_residual(g[i], t0, t1)
        assert np.abs(res).max() < 1e-11 * max(1.0, g[i])
        # strictly above the plate inside each flight: no earlier landing was missed
        s = np.linspace(0, 1, 2001)[1:-1]
        phi = t0[:, None] + s[None, :] * (t1 - t0)[:, None]
        gap = ball.landing_residual(g[i], t0[:, None], phi)
        assert np.all(gap > -1e-12)
        # f is the relative impact speed Gamma (cos phi1 - cos phi0) + (phi1 - phi0)
        np.testing.assert_allclose(at.f[i, :n], g[i] * (np.cos(t1) - np.cos(t0)) + (t1 - t0), atol=1e-9)


def test_near_threshold_flights_are_resolved():
    for eps in (1e-8, 1e-5, 1e-3):
        g = 1 + eps
        at = ball.attractor([g])
        assert at.n_flights[0] == 1 and at.f[0, 0] > 0
        assert abs(ball.landing_residual(g, at.takeoff[0, 0], at.landing[0, 0])) < 1e-15
    f = ball.impact_speed(np.linspace(1.0, G_LOCK, 2001))
    assert np.all(np.diff(f) > 0)       # the rising branch used to invert f is monotonic


def test_vectorised_attractor_equals_per_gamma_results(rng):
    g = np.concatenate([rng.uniform(0, 8, 60), [G_LOCK, 3.5, G_PD + 0.01, 6.4, 7.3]])
    at = ball.attractor(g)
    for i, gi in enumerate(g):
        one = ball.attractor([gi])
        assert one.period[0] == at.period[i] and one.n_flights[0] == at.n_flights[i]
        assert one.span[0] == at.span[i] and one.chaotic[0] == at.chaotic[i]
        n = at.n_flights[i]
        np.testing.assert_allclose(one.f[0, :n], at.f[i, :n], rtol=0, atol=1e-9)
        np.testing.assert_allclose(one.takeoff[0, :n], at.takeoff[i, :n], rtol=0, atol=1e-9)


def test_vectorised_impact_speed_equals_scalar(rng):
    g = rng.uniform(0, 8, 50)
    vec = ball.impact_speed(g)
    for gi, fv in zip(g, vec):
        assert float(ball.impact_speed(gi)) == fv


def _check_sequence(at, i):
    g = at.gamma[i]
    n = at.n_flights[i]
    t0, t1 = at.takeoff[i, :n], at.landing[i, :n]
    assert 0 <= t0[0] < TWO_PI
    assert np.all(t1 > t0) and np.all(np.diff(t0) > 0)
    end = t0[0] + TWO_PI * at.span[i]
    assert t1[-1] <= end + 1e-12
    nxt = np.append(t0[1:], end)
    assert np.all(nxt >= t1 - 1e-12)
    # each take-off follows the rule: at once if Gamma sin(landing) > 1, else at the next arcsin(1/Gamma)
    if not at.chaotic[i]:
        np.testing.assert_allclose(ball.next_takeoff(g, t1), nxt, atol=1e-9)
    else:
        np.testing.assert_allclose(ball.next_takeoff(g, t1[:-1]), nxt[:-1], atol=1e-9)
    assert np.all(np.isnan(at.f[i, n:])) and np.all(np.isfinite(at.f[i, :n]))


def test_attractor_sequences_are_closed_cycles_of_legal_flights(rng):
    g = np.concatenate([rng.uniform(1.0001, 8, 300), np.linspace(3.2, 4.0, 40), np.linspace(6.3, 7.5, 60)])
    at = ball.attractor(g)
    for i in range(g.size):
        _check_sequence(at, i)
        if not at.chaotic[i]:
            assert at.span[i] == at.period[i] >= 1
            # one more flight from the cycle's start reproduces its first landing one cycle later
            n = at.n_flights[i]
            phi1, f = ball.flight(g[i], at.takeoff[i, 0] + TWO_PI * at.period[i])
            assert float(phi1) == pytest.approx(at.landing[i, 0] + TWO_PI * at.period[i], abs=1e-7)
            assert float(f) == pytest.approx(at.f[i, 0], abs=1e-7)
            assert n >= 1


def test_cycles_longer_than_max_period_give_a_seeded_deterministic_sample():
    # Gamma = 7.3 has a 5-period cycle; with max_period = 2 it counts as 'no cycle found'
    a1 = ball.attractor([7.3, 2.0], max_period=2, sample_periods=40)
    a2 = ball.attractor([7.3, 2.0], max_period=2, sample_periods=40)
    assert a1.chaotic.tolist() == [True, False]
    assert a1.period[0] == -1 and a1.span[0] >= 40
    _check_sequence(a1, 0)
    np.testing.assert_array_equal(a1.f, a2.f)
    assert ball.attractor([7.3]).period[0] == 5


def test_seed_changes_the_start_but_not_a_unique_attractor():
    g = np.linspace(1.5, 3.2, 20)
    a0 = ball.attractor(g, seed=0)
    a3 = ball.attractor(g, seed=3)
    np.testing.assert_allclose(a0.f[:, 0], a3.f[:, 0], atol=1e-12)
    u = ball._u01(g, 3)
    assert np.all((u >= 0) & (u < 1)) and np.unique(u).size == u.size


def test_f_mean_is_the_mean_over_the_cycle_impacts():
    at = ball.attractor([2.0, 4.0])
    assert at.f_mean()[0] == pytest.approx(at.f[0, 0])
    assert at.f_mean()[1] == pytest.approx(0.5 * (at.f[1, 0] + at.f[1, 1]))


@pytest.mark.parametrize("bad", [-0.1, 8.01, float("nan"), float("inf")])
def test_gamma_outside_zero_to_eight_is_an_input_error_naming_gamma(bad):
    with pytest.raises(InputError) as e:
        ball.attractor([2.0, bad])
    assert e.value.field == "gamma"
    with pytest.raises(InputError):
        ball.impact_speed(bad)
