"""The paper's setups (Eggers & Riecke, Figs. 1-6; docs/model.md) and the experiments they are drawn against.

The parameters of each figure (:data:`FITS`, :data:`HYSTERESIS`, :data:`OSCILLON`, :data:`OSCILLON_IC`,
the full mode's initial-condition :data:`SEARCH`), the experimental references (Bizon et al.'s onset,
Umbanhowar & Swinney's wavelengths) and the two helpers every figure of :mod:`vibsand.scan.reproduce` uses.
"""
from __future__ import annotations

import math

import numpy as np

from vibsand.viz.backend import pyplot

__all__ = ["FITS", "EXPERIMENT_ONSET", "HYSTERESIS", "HYSTERESIS_EFFECTS", "OSCILLON", "OSCILLON_IC", "SEARCH",
           "umbanhowar_swinney_wavelength", "experiment_gamma_c"]

TWO_PI = 2.0 * math.pi

#: the paper's three fits to Bizon et al. (h0 = 2.98 mm): (label, B, D1 * omega, D2 * omega)
FITS = (
    ("fit 1: B = 0.08, D1 = 2.1/w, D2 = 0.12/w", 0.08, 2.1, 0.12),
    ("fit 2: B = 0.14, D1 = 0.93/w, D2 = 0.94/w", 0.14, 0.93, 0.94),
    ("fit 3: B = 0.3, D1 = 0.1/w, D2 = 1.9/w", 0.3, 0.1, 1.9),
)
#: the experimental onset the fits were made to (Bizon et al., h0 = 2.98 mm): omega -> Gamma_c
EXPERIMENT_ONSET = {1.0: 2.7, 4.0: 2.3}
#: Fig. 4: fluidization only
HYSTERESIS = dict(omega=1.62105, D1=0.37, D2=0.37, B0=0.45, eta=0.5, v_f=0.2)
HYSTERESIS_EFFECTS = ["fluidization", "saturation", "contact", "advection"]
#: Fig. 5/6: every effect on (D_i = D_i0 h, repose friction, fluidization, contact)
OSCILLON = dict(gamma=2.5, omega=1.6, D1=0.376, D2=0.08, B0=0.1, B1=19.0, kappa=0.2, eta=6.0, v_f=0.4,
                p1=1.0, p2=1.0)
#: the initial condition of the built-in paper-fig5 scene: inward velocity (peak ic_amp) over a
#: Gaussian of width ic_width, the layer thinned by ic_depth at the centre (the paper gives no numbers)
OSCILLON_IC = dict(ic_amp=1.0, ic_width=2.0, ic_depth=0.3, ic_center=0.5, noise=0.0)
PLANAR_LENGTH, PLANAR_CELLS = 40.0, 256
RADIAL_RADIUS, RADIAL_CELLS = 20.0, 128   # the same grid spacing as the planar layer
#: the full mode's initial-condition search (planar and radial, every combination)
SEARCH = dict(ic_amp=(1.0, 2.0, 4.0, 8.0), ic_width=(1.0, 2.0, 4.0), ic_depth=(0.0, 0.3, 0.6))


def umbanhowar_swinney_wavelength(omega):
    """lambda / h0 = 1 + 1.1 (f*)^-1.32 with f* = omega / (2 pi) (Umbanhowar & Swinney's fit)."""
    fs = np.asarray(omega, dtype=np.float64) / TWO_PI
    return 1.0 + 1.1 * fs ** -1.32


def experiment_gamma_c(omega):
    """The experimental onset as a line through (1, 2.7) and (4, 2.3) (reference only)."""
    (w0, g0), (w1, g1) = sorted(EXPERIMENT_ONSET.items())
    return g0 + (g1 - g0) * (np.asarray(omega, dtype=np.float64) - w0) / (w1 - w0)


def _plt():
    return pyplot()


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
