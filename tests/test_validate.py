"""The solver against the linear Floquet theory: multipliers and convergence orders."""
import numpy as np
import pytest

from vibsand.sim.validate import monodromy, simulate_floquet


def analytic_dominant(q, v0, B, D1, D2, omega):
    """eq13 of the paper, written out here independently of vibsand.theory.linear."""
    T = 2 * np.pi / omega
    g1, g2 = -D1 * q * q, -B - D2 * q * q
    s1, s2 = np.exp(g1 * T), np.exp(g2 * T)
    rho = 0.5 * (s1 + s2 - v0 * q * q * (s1 - s2) / (g1 - g2))
    r = np.sqrt(rho * rho - s1 * s2 + 0j)
    s = np.array([rho + r, rho - r])
    return s[np.argmax(np.abs(s))]


# a stable, a near-neutral and an unstable case (|s| < 1, ~1, > 1)
CASES = {
    "stable": dict(q=1.0, v0=1.0, B=0.1, D1=0.5, D2=0.3, omega=1.0),
    "near_neutral": dict(q=0.9, v0=2.05, B=0.14, D1=0.37, D2=0.37, omega=1.6),
    "unstable": dict(q=0.9, v0=3.0, B=0.14, D1=0.37, D2=0.37, omega=1.6),
}


@pytest.mark.parametrize("geometry", ["planar", "radial"])
@pytest.mark.parametrize("name", list(CASES))
def test_simulated_multiplier_matches_floquet_theory_to_1e_3(name, geometry):
    case = CASES[name]
    s_theory = analytic_dominant(**case)
    s_sim = simulate_floquet(**case, geometry=geometry)["s_simulated"]
    assert abs(s_sim - s_theory) / abs(s_theory) < 1e-3


def test_cases_cover_stable_near_neutral_and_unstable():
    mags = {k: abs(analytic_dominant(**c)) for k, c in CASES.items()}
    assert mags["stable"] < 0.9
    assert 0.9 < mags["near_neutral"] < 1.1
    assert mags["unstable"] > 1.1


def assert_converges_at_order(steps, errs, *, lo, hi, floor):
    """The error against the step size (dx, or the time-step safety factor) falls at an order
    p with lo <= p <= hi: on every refinement, and as the log-log slope fitted over the whole
    sequence; and the finest error stays above `floor` (far above round-off), so the order is
    measured on discretisation error, not on noise. Returns the fitted slope."""
    steps, errs = np.asarray(steps, dtype=float), np.asarray(errs, dtype=float)
    assert np.all(errs > floor), errs
    per_step = np.log(errs[:-1] / errs[1:]) / np.log(steps[:-1] / steps[1:])
    assert np.all((per_step >= lo) & (per_step <= hi)), (errs, per_step)
    slope = float(np.polyfit(np.log(steps), np.log(errs), 1)[0])
    assert lo <= slope <= hi, (errs, slope)
    return slope


def test_order_check_rejects_a_wrong_order_and_a_round_off_floor():
    """The convergence assertion itself can fail: on a first-order sequence, on one step of
    the right order hiding a stalled one, and on errors at round-off level."""
    steps = [1.0, 0.5, 0.25]
    ok = np.array([4e-3, 1e-3, 2.5e-4])
    assert assert_converges_at_order(steps, ok, lo=1.9, hi=2.1, floor=1e-9) == pytest.approx(2.0)
    for errs in (np.array([4e-3, 2e-3, 1e-3]),          # first order
                 np.array([4e-3, 2.5e-4, 2.4e-4]),      # slope ~2 overall, last step stalls
                 ok * 1e-11):                           # right ratios, but noise-sized
        with pytest.raises(AssertionError):
            assert_converges_at_order(steps, errs, lo=1.9, hi=2.1, floor=1e-9)


def _dominant(mat):
    s = np.linalg.eigvals(mat)
    return s[np.argmax(np.abs(s))]


@pytest.mark.heavy
@pytest.mark.parametrize("geometry", ["planar", "radial"])
def test_error_falls_at_second_order_in_dx(geometry):
    case = CASES["unstable"]
    s_theory = analytic_dominant(**case)
    ns = np.array([32, 64, 128])
    errs = [abs(simulate_floquet(**case, geometry=geometry, n_cells=int(n))["s_simulated"] - s_theory) for n in ns]
    # measured (2026-12-16): ratios 4.9, 4.2 planar and 4.7, 4.2 radial (p = 2.29, 2.07,
    # 2.23, 2.07); finest error 5e-5
    assert_converges_at_order(1.0 / ns, errs, lo=1.8, hi=2.4, floor=1e-8)


@pytest.mark.parametrize("geometry", ["planar", "radial"])
def test_forward_euler_error_falls_at_first_order_in_dt(geometry):
    case = CASES["unstable"]
    kw = dict(case, geometry=geometry, n_cells=48, eps=1e-4, time_order=1)
    ref = _dominant(monodromy(**kw, safety=0.005))
    safeties = np.array([0.8, 0.4, 0.2])
    errs = [abs(_dominant(monodromy(**kw, safety=float(s))) - ref) for s in safeties]
    # measured: ratios 2.01, 2.03 in both geometries; finest error 2e-3
    assert_converges_at_order(safeties, errs, lo=0.9, hi=1.1, floor=1e-6)


@pytest.mark.parametrize("geometry", ["planar", "radial"])
def test_error_falls_at_second_order_in_dt(geometry):
    # fixed grid; the reference is the same grid at a 40x smaller time step, so only the
    # time-stepping error remains (eps = 1e-4 keeps round-off far below it)
    case = CASES["unstable"]
    kw = dict(case, geometry=geometry, n_cells=48, eps=1e-4)
    ref = _dominant(monodromy(**kw, safety=0.01))
    safeties = np.array([0.8, 0.4, 0.2])
    errs = [abs(_dominant(monodromy(**kw, safety=float(s))) - ref) for s in safeties]
    # measured: ratios 4.01, 4.02 in both geometries; finest error 3e-6
    assert_converges_at_order(safeties, errs, lo=1.9, hi=2.1, floor=1e-9)
