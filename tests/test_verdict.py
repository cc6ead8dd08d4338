"""The verdict classifier on synthetic observable series: each class is recognised, and each
threshold moves the boundary it is documented to move."""
import dataclasses

import numpy as np
import pytest

from vibsand.kernels.observe import NOBS, OBS
from vibsand.scan.verdict import EXTENDED, FLAT, INVALID, OSCILLON, SEVERAL, Thresholds, classify

K, L = 40, 40.0


def series(amp, *, extent=5.0, n_regions=1, d1=0.3, d2=0.001, hmin=0.5, k=K):
    """One member's (K, NOBS) samples; amp may be a scalar or a (K,) array."""
    o = np.zeros((k, NOBS))
    o[:, OBS["t"]] = np.arange(k) * 3.9
    o[:, OBS["amp"]] = amp
    o[:, OBS["mass"]] = L
    o[:, OBS["hmin"]] = hmin
    o[:, OBS["hmax"]] = hmin + np.asarray(amp)
    o[:, OBS["d1"]] = d1
    o[:, OBS["d2"]] = d2
    o[:, OBS["extent"]] = extent
    o[:, OBS["center"]] = 20.0
    o[:, OBS["n_regions"]] = n_regions
    o[:, OBS["vmax"]] = 0.5
    return o


DEFAULT_THRESHOLDS = Thresholds()


def run(*members, status=None, thr=DEFAULT_THRESHOLDS):
    obs = np.stack(members)
    st = np.zeros(len(members), dtype=int) if status is None else np.asarray(status)
    code, metrics = classify(obs, st, np.full(len(members), L), thr)
    return code, metrics


def test_flat_layer_with_decaying_noise_is_flat():
    code, _ = run(series(0.02 * np.exp(-np.arange(K) / 5.0), extent=0.0, n_regions=0, d1=1e-4, d2=1e-4))
    assert code[0] == FLAT


def test_localized_steady_period2_single_region_is_oscillon():
    # a period-2 oscillon: the amplitude alternates between peak and trough phase but repeats every 2T
    amp = np.where(np.arange(K) % 2 == 0, 1.2, 0.6)
    code, m = run(series(amp, extent=6.0, n_regions=1, d1=0.3, d2=0.002))
    assert code[0] == OSCILLON
    assert m["steadiness"][0] == pytest.approx(0.0)
    assert m["p2_ratio"][0] < 0.01


def test_two_localized_regions_are_several_oscillons():
    code, _ = run(series(1.0, extent=10.0, n_regions=2))
    assert code[0] == SEVERAL


def test_pattern_covering_the_domain_is_extended():
    code, m = run(series(1.0, extent=0.9 * L, n_regions=6))
    assert code[0] == EXTENDED
    assert m["extent_frac"][0] == pytest.approx(0.9)


def test_localized_but_not_period2_is_extended():
    code, _ = run(series(1.0, extent=5.0, n_regions=1, d1=0.3, d2=0.3))
    assert code[0] == EXTENDED


def test_localized_but_growing_is_not_steady():
    amp = 0.5 * 1.05 ** np.arange(K)
    code, m = run(series(amp, extent=5.0, n_regions=1))
    assert code[0] == EXTENDED
    assert m["steadiness"][0] > 0.1


def test_static_bump_is_not_period2():
    # d1 = d2 = 0: a period-1 steady state is not an oscillon (d1 below d1_min)
    code, _ = run(series(1.0, extent=5.0, d1=0.0, d2=0.0))
    assert code[0] == EXTENDED


def test_crater_phase_with_more_regions_still_counts_as_one_oscillon():
    nreg = np.where(np.arange(K) % 2 == 0, 1, 3)
    code, m = run(series(1.0, extent=6.0, n_regions=nreg))
    assert code[0] == OSCILLON
    assert m["n_regions"][0] == 1


@pytest.mark.parametrize("what", ["status", "nan", "negative"])
def test_bad_members_are_invalid_and_leave_the_others_alone(what):
    good = series(1.0, extent=6.0)
    bad = series(1.0, extent=6.0)
    status = [0, 0]
    if what == "status":
        status = [0, 1]
        bad[K // 2:] = np.nan
    elif what == "nan":
        bad[-1, OBS["amp"]] = np.inf
    else:
        bad[3, OBS["hmin"]] = -1e-3
    code, m = run(good, bad, status=status)
    assert list(code) == [OSCILLON, INVALID]
    assert np.isnan(m["amp_mean"][1]) and np.isfinite(m["amp_mean"][0])


def test_hmin_over_the_whole_run_makes_invalid():
    obs = series(1.0, extent=6.0)[None]
    code, _ = classify(obs, [0], [L], Thresholds(), hmin_all=[-0.1])
    assert code[0] == INVALID


@pytest.mark.parametrize("field,value,before,after", [
    ("flat_amp", 2.0, OSCILLON, FLAT),
    ("extent_fraction", 0.1, OSCILLON, EXTENDED),
    ("period2_ratio", 0.001, OSCILLON, EXTENDED),
    ("steady_tol", 1e-9, OSCILLON, EXTENDED),
    ("d1_min", 0.5, OSCILLON, EXTENDED),
    ("localized_amp", 1.5, OSCILLON, EXTENDED),
])
def test_each_threshold_moves_its_boundary(field, value, before, after):
    amp = 1.0 + 0.01 * np.sin(np.arange(K))
    s = series(amp, extent=6.0, d1=0.3, d2=0.002)
    assert run(s)[0][0] == before
    thr = dataclasses.replace(Thresholds(), **{field: value})
    assert run(s, thr=thr)[0][0] == after


def test_radial_domain_uses_the_radius():
    s = series(1.0, extent=6.0)[None]
    assert classify(s, [0], [40.0], Thresholds())[0][0] == OSCILLON
    assert classify(s, [0], [10.0], Thresholds())[0][0] == EXTENDED


def test_a_weak_extended_wave_is_not_localized():
    """A sinusoid of peak-to-peak 0.13 has |h - 1| > 0.05 on 43 % of its cells: the extent says
    'localized', but below 2 sqrt(2) excite_threshold the amplitude is too weak to tell."""
    x = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    a = 0.13
    frac = np.mean(np.abs(0.5 * a * np.sin(x)) > 0.05)
    assert frac < 0.5
    s = series(a, extent=frac * L, n_regions=3, d1=0.05, d2=0.001)
    assert run(s)[0][0] == EXTENDED
    assert run(s, thr=Thresholds(localized_amp=0.1))[0][0] == SEVERAL
    assert abs(Thresholds().localized_amp_value - 0.1414) < 1e-4
    # a strong localized state is still an oscillon
    assert run(series(1.0, extent=6.0))[0][0] == OSCILLON


def test_a_radial_oscillon_with_its_compensating_ring_is_one_oscillon():
    # a mass-conserving radial state: central lobe and a ring of the other sign, 2 regions
    obs = np.stack([series(1.0, extent=5.0, n_regions=n) for n in (2, 3, 2)])
    code, _ = classify(obs, np.zeros(3, dtype=int), np.full(3, L), Thresholds(), radial=[True, True, False])
    assert list(code) == [OSCILLON, SEVERAL, SEVERAL]
