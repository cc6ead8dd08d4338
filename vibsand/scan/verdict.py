"""A verdict per member, from its stored stroboscopic observables over the last K periods.

The observables are the kernel's (``vibsand.kernels.observe.OBS_NAMES``), one sample per drive
period at the strobe phase. Over the last K samples of a member (K = ``verdict.last``):

    amp_max      max of amp = max h - min h
    extent_frac  max of extent / domain size (planar: L; radial: R, extent being the radius of
                 the disk with the excited area)
    n_regions    min of n_regions (the most compact phase of the motion: a crater phase
                 can split one oscillon's excitation into a rim and a trough)
    p2_ratio     median(d2) / median(d1), d1 = rms(h(t) - h(t-T)), d2 = rms(h(t) - h(t-2T))
    d1_median    median(d1)
    steadiness   max_k |amp_k - amp_{k-2}| / mean(amp): the change of the amplitude over two
                 periods (same phase of a period-2 motion), relative

and the classes, tested in this order (``VERDICTS``; codes are the tuple index):

    invalid   status != 0 (non-finite, negative h, time step collapsed; the kernel froze the
              member), or any non-finite sample among the last K, or hmin < 0 anywhere
    flat      amp_max < flat_amp
    oscillon  localized (extent_frac < extent_fraction and amp_max >= localized_amp),
              period-2 (d1_median > d1_min and p2_ratio < period2_ratio), steady
              (steadiness < steady_tol) and n_regions <= one_regions (1 planar, 2 radial)
    several   localized, period-2, steady and n_regions > one_regions (several oscillons; their
              total extent is below the fraction, so each is localized)
    extended  everything else (an extended pattern, or a localized state that is not steady
              or not period-2; the metrics above tell which)

The thresholds are the scene's ``[verdict]`` table; their defaults are `Thresholds`' fields.
``excite_threshold`` is used inside the kernel: a cell is excited where |h - mean h| exceeds
it, which defines extent, centre and n_regions. The default flat_amp = 2 excite_threshold
guarantees that a non-flat member has at least one excited cell.

Why ``localized_amp``: the extent counts cells beyond a fixed threshold, so a weak *extended*
wave looks localized. A sinusoid of peak-to-peak amplitude a has the fraction
1 - (2/pi) arcsin(2 e / a) of its cells beyond e = excite_threshold, which is below one half
for a < 2 sqrt(2) e. Near the onset of waves such weak extended patterns (amp 0.1-0.16 at
the defaults) were classified "oscillon" or "several"; below localized_amp (default
2 sqrt(2) excite_threshold = 0.141) the extent cannot tell localized from extended, and the
member is "extended".
"""
from __future__ import annotations

import numpy as np

from vibsand.kernels.observe import OBS
from vibsand.scan.schema import LAST_MIN, Thresholds
from vibsand.vocabulary import METRIC_NAMES, VERDICTS

__all__ = ["VERDICTS", "LAST_MIN", "INVALID", "FLAT", "OSCILLON", "SEVERAL", "EXTENDED", "Thresholds", "classify",
           "METRIC_NAMES"]

INVALID, FLAT, OSCILLON, SEVERAL, EXTENDED = range(5)



#: regions that one oscillon may count in its most compact phase (see the module docstring)
ONE_REGIONS = {"planar": 1, "radial": 2}


def classify(obs, status, domain, thr: Thresholds, *, hmin_all=None, radial=False):
    """Verdict codes (M,) int8 and metrics {name: (M,) float64}.

    obs       (M, K, NOBS) the last K samples of each member (columns OBS_NAMES)
    status    (M,) solver status (0 = ok)
    domain    (M,) domain size: L (planar) or R (radial), in h0
    hmin_all  optional (M,) minimum of hmin over the whole run
    radial    (M,) bool or one bool: radial members (one oscillon may count ONE_REGIONS["radial"])
    """

    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 3:
        raise ValueError("obs must be (M, K, NOBS)")
    m, k = obs.shape[:2]
    status = np.asarray(status).reshape(m)
    domain = np.broadcast_to(np.asarray(domain, dtype=np.float64), (m,))
    amp = obs[:, :, OBS["amp"]]
    d1 = obs[:, :, OBS["d1"]]
    d2 = obs[:, :, OBS["d2"]]
    ext = obs[:, :, OBS["extent"]]
    nreg = obs[:, :, OBS["n_regions"]]
    hmin = obs[:, :, OBS["hmin"]]
    finite = np.isfinite(obs).all(axis=(1, 2)) if k else np.zeros(m, dtype=bool)
    invalid = (status != 0) | ~finite | (k == 0)
    with np.errstate(all="ignore"):
        invalid |= np.nanmin(np.where(np.isfinite(hmin), hmin, np.inf), axis=1, initial=np.inf) < 0
        if hmin_all is not None:
            invalid |= np.asarray(hmin_all, dtype=np.float64).reshape(m) < 0
        safe = lambda a: np.where(finite[:, None], a, 0.0)  # noqa: E731
        a, e, r, x1, x2 = safe(amp), safe(ext), safe(nreg), safe(d1), safe(d2)
        amp_mean = a.mean(axis=1) if k else np.zeros(m)
        amp_max = a.max(axis=1) if k else np.zeros(m)
        extent_frac = (e.max(axis=1) if k else np.zeros(m)) / domain
        n_regions = r.min(axis=1) if k else np.zeros(m)
        d1_med = np.median(x1, axis=1) if k else np.zeros(m)
        d2_med = np.median(x2, axis=1) if k else np.zeros(m)
        p2_ratio = np.where(d1_med > 0, d2_med / np.where(d1_med > 0, d1_med, 1.0), np.inf)
        if k >= 3:
            jump = np.abs(a[:, 2:] - a[:, :-2]).max(axis=1)
        else:
            jump = np.full(m, np.inf)
        steadiness = np.where(amp_mean > 0, jump / np.where(amp_mean > 0, amp_mean, 1.0), np.inf)
    flat = amp_max < thr.flat_amp
    localized = (extent_frac < thr.extent_fraction) & (amp_max >= thr.localized_amp_value)
    period2 = (d1_med > thr.d1_min) & (p2_ratio < thr.period2_ratio)
    steady = steadiness < thr.steady_tol
    osc_like = localized & period2 & steady
    code = np.full(m, EXTENDED, dtype=np.int8)
    one = np.where(np.broadcast_to(np.asarray(radial, dtype=bool), (m,)), ONE_REGIONS["radial"],
                   ONE_REGIONS["planar"])
    code[osc_like & (n_regions > one)] = SEVERAL
    code[osc_like & (n_regions >= 1) & (n_regions <= one)] = OSCILLON
    code[flat] = FLAT
    code[invalid] = INVALID
    nan = np.nan
    metrics = {
        "amp_mean": np.where(invalid, nan, amp_mean),
        "amp_max": np.where(invalid, nan, amp_max),
        "extent_frac": np.where(invalid, nan, extent_frac),
        "n_regions": np.where(invalid, nan, n_regions),
        "p2_ratio": np.where(invalid, nan, p2_ratio),
        "d1_median": np.where(invalid, nan, d1_med),
        "steadiness": np.where(invalid, nan, steadiness),
    }
    return code, metrics
