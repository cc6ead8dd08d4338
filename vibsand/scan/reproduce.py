"""Regenerate the paper's figures from the model alone: `vibsand reproduce [--out DIR] [--quick]`.

Every figure uses the paper's parameters (docs/model.md; Eggers & Riecke, Figs. 1-6) and the
project's own machinery, nothing fitted here:

    fig1.png        f(Gamma), the impact speed of the completely inelastic ball
                    (``vibsand.viz.ball.bounce_figure``, the same picture as `theory bounce --plot`)
    fig2.png        neutral curves Gamma_c(omega) of the paper's three fits (D_i = d_i / omega),
                    with the onset of Bizon et al. (2.7 at omega = 1, 2.3 at omega = 4)
    fig3.png        dispersion q_c(omega) of the three fits beside Umbanhowar & Swinney's fit
                    lambda / h0 = 1 + 1.1 (f*)^-1.32, f* = omega / (2 pi)
    fig4.png        the hysteresis loop (fluidization only), from a Gamma ramp run by
                    ``vibsand.scan.runner.run_scene`` on the built-in ``hysteresis`` scene (onset and
                    decay by ``vibsand.scan.ramp``)
    fig5.png        the paper's oscillon setup: the last two stroboscopic profiles (the two
                    phases of a period-2 motion, if there is one) and the amplitude over time
    fig6.png        its space-time diagram: stroboscopic over the first 60 periods, and resolved within
                    the first two drive periods (the NumPy reference of the same scheme,
                    ``vibsand.sim.reference.ReferenceLayer``, started from the solver's state)
    fig_radial.png  beyond the paper: the same setup in an axisymmetric layer

Each figure's key numbers are printed and written to ``reproduce.json`` in the output
directory. The oscillon figures report what the run does, judged by the project's verdict
classifier (``vibsand.scan.verdict.classify``, default thresholds) -- if no oscillon forms, the
figure titles and the text say so; nothing is tuned to make one. The full mode adds a small
search over the initial condition (inward-velocity amplitude x width x central thinning) in
both geometries and draws the best candidate if any member is classified an oscillon.

The paper's parameters and references are :mod:`vibsand.scan.paper`; the figures are drawn by
:mod:`vibsand.scan.paper_theory` (Figs. 1-3), :mod:`vibsand.scan.paper_hysteresis` (Fig. 4) and
:mod:`vibsand.scan.paper_oscillon` (Figs. 5, 6 and the radial one); this module runs them in turn.
"""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from vibsand.scan.paper import (
    EXPERIMENT_ONSET,
    FITS,
    HYSTERESIS,
    OSCILLON,
    OSCILLON_IC,
    experiment_gamma_c,
    umbanhowar_swinney_wavelength,
)
from vibsand.scan.paper_hysteresis import fig4
from vibsand.scan.paper_hysteresis import hysteresis_scene as hysteresis_scene  # tests/test_reproduce.py
from vibsand.scan.paper_oscillon import oscillon_figures
from vibsand.scan.paper_theory import fig1, fig2, fig3

__all__ = ["reproduce", "FITS", "EXPERIMENT_ONSET", "HYSTERESIS", "OSCILLON", "OSCILLON_IC",
           "umbanhowar_swinney_wavelength", "experiment_gamma_c"]


# --------------------------------------------------------------------------------- driver
def reproduce(out, *, quick: bool = False, say=print) -> dict:
    """Regenerate every figure into the directory `out`; return (and write) the key numbers."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {"quick": bool(quick)}
    times = {}
    with tempfile.TemporaryDirectory(prefix="vibsand-reproduce-") as tmp:
        for name, fn in (("fig1", fig1), ("fig2", fig2), ("fig3", fig3)):
            t = time.perf_counter()
            results[name] = fn(out, quick, say)
            times[name] = time.perf_counter() - t
        t = time.perf_counter()
        results["fig4"] = fig4(out, quick, say, Path(tmp))
        times["fig4"] = time.perf_counter() - t
        t = time.perf_counter()
        results["oscillon"] = oscillon_figures(out, quick, say)
        times["oscillon"] = time.perf_counter() - t
    results["seconds"] = {k: round(v, 2) for k, v in times.items()}
    results["seconds"]["total"] = round(time.perf_counter() - t0, 2)
    (out / "reproduce.json").write_text(json.dumps(results, indent=1, allow_nan=False, default=_json_default) + "\n")
    say(f"wrote {', '.join(sorted(p.name for p in out.glob('fig*.png')))} and reproduce.json to {out} "
        f"in {results['seconds']['total']:.1f} s ({'quick' if quick else 'full'} mode)")
    return results


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
