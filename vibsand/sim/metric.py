"""The finite-volume metric in NumPy: face areas and cell volumes (docs/model.md, "Equations").

The twin of ``vibsand.kernels.geometry`` for the host side (the NumPy reference, the mass row of
shooting, remapping of states). Cells i = 0..N-1 of width dx, face j the right face of cell j:

    planar:                  a_j = 1,                   W_i = dx
    radial, alpha = 1:       a_j = r_{j+1/2},           W_i = r_i dr                    (a disk)
    radial, metric alpha:    a_j = r_{j+1/2}^alpha,     W_i = (r_{i+1/2}^(alpha+1) - r_{i-1/2}^(alpha+1)) / (alpha + 1)

alpha in [0, 1] (``vibsand.sim.params.SPECS["alpha"]``); alpha = 0 is a planar layer on [0, R] with
a mirror wall at r = 0. The disk's own formulas are used at alpha = 1 exactly, as the kernels
built without ``alpha_metric`` do; the general ones are those of the ``alpha_metric`` kernels.
"""
from __future__ import annotations

import numpy as np

from vibsand.errors import InputError

__all__ = ["face_areas", "cell_volumes", "stability_factor", "extent_radius", "check_alpha", "check_param"]

_PLANAR = "alpha is the metric exponent of a radial layer (geometry = 'radial'); a planar layer has none"


def check_alpha(alpha, geometry: str, field: str = "alpha") -> None:
    """InputError naming `field` where a planar layer (geometry != "radial") is given alpha != 1;
    `alpha` a scalar or a column of members (the first offending member is named)."""
    a = np.atleast_1d(np.asarray(alpha, dtype=np.float64))
    bad = np.flatnonzero(a != 1.0)
    if geometry != "radial" and bad.size:
        k = int(bad[0])
        raise InputError(field, float(a[k]), _PLANAR + ": leave it at 1" + (f" (member {k})" if a.size > 1 else ""))


def check_param(name: str, geometry: str, field: str) -> None:
    """InputError naming `field` where a planar state would be continued (or its fold followed) in alpha."""
    if name == "alpha" and geometry != "radial":
        raise InputError(field, name, _PLANAR + ": only radial states continue in it")


def face_areas(n: int, dx: float, *, radial: bool, alpha: float = 1.0) -> np.ndarray:
    """a_j (n,) for faces j = 0..n-1 (face n-1 is the outer wall)."""
    j = np.arange(n, dtype=np.float64)
    if not radial:
        return np.ones(n)
    if alpha == 1.0:
        return (j + 1.0) * dx
    return (j + 1.0) ** alpha * dx**alpha


def cell_volumes(n: int, dx: float, *, radial: bool, alpha: float = 1.0) -> np.ndarray:
    """W_i (n,): the weight of cell i in the mass sum_i W_i h_i."""
    i = np.arange(n, dtype=np.float64)
    if not radial:
        return np.full(n, dx)
    if alpha == 1.0:
        return (i + 0.5) * dx * dx
    a1 = alpha + 1.0
    return ((i + 1.0) ** a1 - i**a1) / a1 * dx**a1


def stability_factor(*, radial: bool, alpha: float = 1.0) -> float:
    """c_geo of the time-step limit 2 c_geo max(D1, D2)/dx^2: 1 planar, 4/3 the disk, (3 + alpha)/3
    with a metric exponent (the discrete diffusion and grad-div operators' spectral radii stay
    below 4/dx^2 for every alpha in [0, 1]; the disk's 4/3 is kept as the margin it always had)."""
    if not radial:
        return 1.0
    return (3.0 + alpha) / 3.0


def extent_radius(volume: float, *, radial: bool, alpha: float = 1.0) -> float:
    """The radius R whose disk (of metric alpha) holds `volume`: W(R) = R^(alpha+1) / (alpha + 1)."""
    if not radial:
        return float(volume)
    if alpha == 1.0:
        return float(np.sqrt(2.0 * volume))
    a1 = alpha + 1.0
    return float((a1 * volume) ** (1.0 / a1))
