"""Height-dependent diffusion (MODEL.md, coefficient laws; paper e:dhat2 with epsilon = 0).

    D_i(h) = D_i0 * h^p_i        (effect ``height_diffusion`` on; the paper's oscillon: p = 1)
    D_i    = D_i0                (effect off: constant coefficients, the linear theory's case)

D1 enters the mass flux -D1 h_x, D2 the viscous stress D2 * div(v). Units: h0^2/tau with
tau = sqrt(h0/g).
"""
from typing import Any

import warp as wp


@wp.func
def height_law(d0: Any, h: Any, p: Any):
    """D0 * h^p for h >= 0 (h = 0 gives 0 for p > 0). p == 1 avoids pow()."""
    if p == type(p)(1.0):
        return d0 * h
    return d0 * wp.pow(wp.max(h, type(h)(0.0)), p)
