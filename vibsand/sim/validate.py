"""Direct checks of the solver against the linear Floquet theory (docs/model.md, "Linear theory").

``simulate_floquet`` measures the one-period monodromy of a single linear mode with the
production kernels: delta kicks only (drive = "delta", a kick v0 at t = j T), constant
coefficients (no effect switched on), float64 and a tiny amplitude. Two members run side by
side in one launch, one started from the pure height mode and one from the pure velocity
mode; projecting both onto the mode after one period gives the 2x2 monodromy matrix, whose
eigenvalues are the simulated Floquet multipliers s (eq13).

* planar: h = 1 + eps cos(q x), v = eps sin(q x) on a periodic domain of one wavelength;
* radial: h = 1 + eps J0(q r), v = eps J1(q r) on a disk whose wall sits at the k-th zero of
  J1 (so v = 0 and h_r = 0 there); projections use the r-weighted inner product.
"""
from __future__ import annotations

import numpy as np

from vibsand.errors import check_choice, check_range
from vibsand.sim.params import ParamTable
from vibsand.sim.solver import Effects, Ensemble

__all__ = ["simulate_floquet", "monodromy", "DEFAULT_CELLS"]

#: cells per wavelength (planar) and over the disk (radial) at the default resolution
DEFAULT_CELLS = {"planar": 128, "radial": 256}


def _mode(geometry: str, q: float, n: int, zero_index: int):
    from scipy import special

    if geometry == "planar":
        length = 2.0 * np.pi / q
        x = (np.arange(n) + 0.5) * length / n
        xf = (np.arange(n) + 1.0) * length / n
        return length, np.cos(q * x), np.sin(q * xf), np.full(n, length / n), np.full(n, length / n)
    radius = float(special.jn_zeros(1, zero_index)[-1]) / q
    dr = radius / n
    r = (np.arange(n) + 0.5) * dr
    rf = (np.arange(n) + 1.0) * dr
    phi_h = special.j0(q * r)
    phi_v = special.j1(q * rf)
    phi_v[-1] = 0.0
    return radius, phi_h, phi_v, r * dr, rf * dr


def monodromy(*, q, v0, B, D1, D2, omega, geometry="planar", n_cells=None, safety=0.8,
              device="cpu", eps=1e-7, zero_index=2, time_order=2, precision="float64"):
    """The simulated 2x2 one-period monodromy matrix of the (H, V) mode amplitudes."""
    check_choice("geometry", geometry, ("planar", "radial"))
    q = check_range("q", q, 0.0, None, lo_open=True)
    n = int(n_cells or DEFAULT_CELLS[geometry])
    length, phi_h, phi_v, wh, wv = _mode(geometry, q, n, zero_index)
    ones = np.ones(2)
    params = ParamTable(dict(omega=omega * ones, D1=D1 * ones, D2=D2 * ones, B0=B * ones, v0=v0 * ones, length=length * ones))
    effects = Effects(geometry=geometry, boundary="wall" if geometry == "radial" else "periodic")
    h0 = np.stack([1.0 + eps * phi_h, np.ones(n)])
    vv = np.stack([np.zeros(n), eps * phi_v])
    ens = Ensemble(params, effects=effects, n_cells=n, drive="delta", precision=precision, device=device,
                   safety=safety, ic="given", initial=(h0, vv), time_order=time_order)
    ens.advance(1)
    h, v = ens.state()
    a_h = ((h - 1.0) * wh) @ phi_h / np.sum(wh * phi_h * phi_h)
    a_v = (v * wv) @ phi_v / np.sum(wv * phi_v * phi_v)
    return np.array([[a_h[0], a_h[1]], [a_v[0], a_v[1]]]) / eps


def simulate_floquet(*, q, v0, B, D1, D2, omega, geometry="planar", device="cpu", n_cells=None,
                     safety=0.8, time_order=2, precision="float64") -> dict:
    """Simulated Floquet multipliers of one mode; `s_simulated` is the dominant one."""
    mat = monodromy(q=q, v0=v0, B=B, D1=D1, D2=D2, omega=omega, geometry=geometry, n_cells=n_cells,
                    safety=safety, device=device, time_order=time_order, precision=precision,
                    eps=1e-7 if precision == "float64" else 1e-3)
    s = np.linalg.eigvals(mat)
    s = s[np.argsort(-np.abs(s))]
    return {"s_simulated": complex(s[0]), "s_simulated_all": [complex(x) for x in s],
            "n_cells": int(n_cells or DEFAULT_CELLS[geometry]), "geometry": geometry, "safety": safety}
