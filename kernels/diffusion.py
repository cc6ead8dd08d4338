"""Height-dependent diffusion (docs/model.md, "The effects").

    D_i(h) = D_i0 * h^p_i        (effect ``height_diffusion`` on; the paper's oscillon: p = 1)
    D_i(h) = D_i0 * h            (p_1 = p_2 = 1 for every member: the kernels are built
                                  with ``linear_height_law`` and no pow() at all)
    D_i    = D_i0                (effect off: constant coefficients, the linear theory's case)

D1 enters the mass flux -D1 h_x, D2 the viscous stress D2 * div(v). Units: h0^2/tau with
tau = sqrt(h0/g).
"""
from typing import Any

import warp as wp


@wp.func
def linear_height_law(d0: Any, h: Any):
    """D0 * h: the law at p = 1, which ``height_law`` also returns there, bit for bit."""
    return d0 * h


@wp.func
def height_law(d0: Any, h: Any, p: Any):
    """D0 * h^p for h >= 0 (h = 0 gives 0 for p > 0). p == 1 avoids pow() at run time, but a
    vectorised CPU loop computes both sides of the branch, so a batch whose members all have
    p = 1 is built with ``linear_height_law`` instead (the ``unit_exponents`` kernel flag)."""
    if p == type(p)(1.0):
        return linear_height_law(d0, h)
    return d0 * wp.pow(wp.max(h, type(h)(0.0)), p)
