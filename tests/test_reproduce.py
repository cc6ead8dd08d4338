"""`vibsand reproduce --quick`: every figure is written and its printed key numbers are right.

One quick run (module fixture, well under a minute on a warm kernel cache) is checked against
the theory computed directly, the experiment, the ramp's own results and the verdict
classifier's thresholds. The oscillon checks assert that the verdict and the printed numbers
agree with each other, whatever the verdict is; they do not assume an oscillon forms.
"""
from __future__ import annotations

import json
import math
import re
import time

import numpy as np
import pytest

from vibsand.cli import main as cli
from vibsand.scan.reproduce import (
    EXPERIMENT_ONSET,
    FITS,
    HYSTERESIS,
    experiment_gamma_c,
    hysteresis_scene,
    umbanhowar_swinney_wavelength,
)
from vibsand.scan.verdict import Thresholds
from vibsand.theory import linear

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"

FIGURES = ("fig1.png", "fig2.png", "fig3.png", "fig4.png", "fig5.png", "fig6.png", "fig_radial.png")
QUICK_LIMIT_S = 180.0


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("reproduce")
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["reproduce", "--quick", "--out", str(out)])
    secs = time.perf_counter() - t0
    assert rc == 0
    data = json.loads((out / "reproduce.json").read_text())
    return {"out": out, "text": buf.getvalue(), "data": data, "seconds": secs}


def test_every_figure_is_a_png_and_the_run_is_quick(quick):
    for name in FIGURES:
        p = quick["out"] / name
        assert p.exists(), name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert quick["data"]["quick"] is True
    assert quick["seconds"] < QUICK_LIMIT_S
    assert f"({'quick'} mode)" in quick["text"]


def test_fig2_gamma_c_matches_linear_theory_and_the_experiment(quick):
    fits = quick["data"]["fig2"]["fits"]
    assert len(fits) == 3
    text = quick["text"]
    for got, (_label, B, d1, d2) in zip(fits, FITS):
        for w, key in ((1.0, "gamma_c_omega1"), (4.0, "gamma_c_omega4")):
            ref = linear.critical(B=B, D1=d1 / w, D2=d2 / w, omega=w).Gamma_c
            assert got[key] == pytest.approx(ref, rel=1e-12)
            assert abs(got[key] - EXPERIMENT_ONSET[w]) < 0.25
            assert f"{ref:.4f}" in text
        assert got["max_dev_experiment"] < 0.25
    # docs/gallery.md's table: fit 1 gives 2.615 at omega = 1 and 2.323 at omega = 4
    assert fits[0]["gamma_c_omega1"] == pytest.approx(2.61535586633, abs=1e-9)
    assert fits[0]["gamma_c_omega4"] == pytest.approx(2.32279745159, abs=1e-9)
    assert experiment_gamma_c(1.0) == pytest.approx(2.7) and experiment_gamma_c(4.0) == pytest.approx(2.3)


def test_fig3_dispersion_and_the_umbanhowar_swinney_line(quick):
    d = quick["data"]["fig3"]
    for got, (_label, B, d1, d2) in zip(d["fits"], FITS):
        q1 = float(linear.dispersion(1.0, B=B, d1=d1, d2=d2))
        assert got["q_c_omega1"] == pytest.approx(q1, rel=1e-12)
        assert got["q_c_omega1"] == pytest.approx(linear.critical(B=B, D1=d1, D2=d2, omega=1.0).q_c, rel=1e-12)
    lam = umbanhowar_swinney_wavelength(2 * math.pi)  # f* = 1
    assert lam == pytest.approx(2.1)
    assert d["fits"][0]["us_wavelength_omega1"] == pytest.approx(1 + 1.1 * (1 / (2 * math.pi)) ** -1.32)
    # fit 1 (delta = 0.057), the paper's best fit, is within 10 % of the measured wavelength at omega = 1 and 4
    f1 = d["fits"][0]
    assert abs(f1["wavelength_omega1"] / f1["us_wavelength_omega1"] - 1) < 0.1
    assert abs(f1["wavelength_omega4"] / f1["us_wavelength_omega4"] - 1) < 0.1
    assert f"fit {d['closest_fit']}" in quick["text"]


def test_fig4_loop_onset_above_decay(quick):
    d = quick["data"]["fig4"]
    onset = np.array([np.nan if x is None else x for x in d["onset"]])
    decay = np.array([np.nan if x is None else x for x in d["decay"]])
    assert d["seeds"] == onset.size >= 2
    assert np.isfinite(onset).all() and np.isfinite(decay).all()
    assert (onset > decay).all()                      # a loop: the waves persist below their onset
    assert d["width_mean"] == pytest.approx(float(np.mean(onset - decay)))
    assert d["width_mean"] > 0.1
    # the flat layer cannot lose stability far below its linear onset, and the waves die
    # out above the onset of fully fluidized waves
    lin_flat = linear.critical(B=HYSTERESIS["B0"], D1=HYSTERESIS["D1"], D2=HYSTERESIS["D2"] * 1.5,
                               omega=HYSTERESIS["omega"]).Gamma_c
    lin_fluid = linear.critical(B=HYSTERESIS["B0"], D1=HYSTERESIS["D1"], D2=HYSTERESIS["D2"],
                                omega=HYSTERESIS["omega"]).Gamma_c
    assert d["linear_onset_flat"] == pytest.approx(lin_flat) and d["linear_onset_fluidized"] == pytest.approx(lin_fluid)
    assert d["onset_mean"] > lin_flat - 0.1
    assert d["decay_mean"] > lin_fluid - 0.1
    text = quick["text"]
    assert f"onset (up)   Gamma = {d['onset_mean']:.3f}" in text
    assert f"loop width onset - decay = {d['width_mean']:.3f}" in text


def test_fig4_scene_has_the_papers_parameters():
    s = hysteresis_scene(quick=True)
    p = s.members.params
    for k, v in HYSTERESIS.items():
        assert np.all(p[k] == v), k
    assert s.ramp is not None and s.ramp.down
    eff = set(s.members.structural["effects"][0])
    assert "fluidization" in eff and "contact" in eff and "repose" not in eff and "height_diffusion" not in eff


def _consistent(r, thr):
    """The verdict follows from the printed metrics by the classifier's own rules."""
    m = r["metrics"]
    v = r["verdict"]
    if v == "invalid":
        return r["status"] != 0 or any(m[k] is None for k in ("amp_max",))
    if v == "flat":
        return m["amp_max"] < thr["flat_amp"]
    localized = m["extent_frac"] is not None and m["extent_frac"] < thr["extent_fraction"]
    if "localized_amp" in thr:  # a localized state must be strong enough for the extent to mean it
        la = thr["localized_amp"] if thr["localized_amp"] is not None else 2 * math.sqrt(2) * thr["excite_threshold"]
        localized = localized and m["amp_max"] >= la
    period2 = m["p2_ratio"] is not None and m["p2_ratio"] < thr["period2_ratio"] and m["d1_median"] > thr["d1_min"]
    steady = m["steadiness"] is not None and m["steadiness"] < thr["steady_tol"]
    if v == "oscillon":
        return m["amp_max"] >= thr["flat_amp"] and localized and period2 and steady and m["n_regions"] == 1
    if v == "several":
        return localized and period2 and steady and m["n_regions"] >= 2
    return m["amp_max"] >= thr["flat_amp"] and not (localized and period2 and steady)


@pytest.mark.parametrize("geometry", ["planar", "radial"])
def test_oscillon_verdict_and_printed_numbers_agree(quick, geometry):
    r = quick["data"]["oscillon"][geometry]
    thr = r["thresholds"]
    assert thr == Thresholds().as_dict()          # the classifier's defaults, nothing tuned
    assert _consistent(r, thr)
    assert r["oscillon_formed"] == (r["verdict"] == "oscillon")
    text = quick["text"]
    block = text.split(f"  {geometry}: {geometry},", 1)[1].split("\n  ->", 1)[0]
    assert f"verdict (last {r['window']} periods): {r['verdict'].upper()}" in block
    if r["verdict"] == "oscillon":
        assert "an oscillon (localized, period-2, steady)" in block
    else:
        assert "no oscillon formed" in block
    p2 = r["metrics"]["p2_ratio"]
    if p2 is not None:
        assert f"median d2/d1 = {p2:.4g}" in block
    assert f"end {r['amp_end']:.3e}" in block
    # the layer conserves mass whatever it does
    assert r["mass_drift"] < 1e-10


@pytest.mark.parametrize("geometry", ["planar", "radial"])
def test_a_flat_outcome_decays_at_the_linear_rate(quick, geometry):
    """If the layer relaxes, it does so like the flat layer's least stable mode (s > 0, monotone)."""
    r = quick["data"]["oscillon"][geometry]
    if r["verdict"] != "flat":
        pytest.skip(f"verdict {r['verdict']}: not a relaxation")
    lin = r["linear"]
    assert 0 < lin["s_dominant"] < 1 and lin["s_dominant_imag"] == 0
    assert r["decay_factor"] == pytest.approx(lin["s_dominant"], rel=0.03)
    # monotone decay with multiplier s gives d2/d1 = (1 + s) / s, far from period-2 (< 0.2)
    s = r["decay_factor"]
    assert r["metrics"]["p2_ratio"] == pytest.approx((1 + s) / s, rel=0.05)


def test_resolved_space_time_diagram_follows_the_solver(quick):
    r = quick["data"]["oscillon"]["planar"]
    assert r["resolved_vs_solver"] < 1e-5
    assert re.search(r"end \d\.\de-\d\d from the solver's own snapshot", quick["text"])
