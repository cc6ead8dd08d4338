"""Self-advection of the horizontal velocity (docs/model.md, the momentum equation's v v_x).

    -v v_x  ~  -v_j (v_{j+1} - v_{j-1}) / (2 dx)
               + nu_j (v_{j+1} - 2 v_j + v_{j-1}) / dx^2      (effect ``advection`` on)
    0                                                         (effect off)

    nu_j = max(0, |v_j| dx / 2 - D2_j)     (hybrid differencing)

Central and second order wherever the cell Peclet number |v| dx / D2 is below 2; where it
is not (D2 ~ h vanishes in an emptied cell, or v is large), the added numerical viscosity
turns the term into first-order upwinding, which keeps the nonlinear advection stable.
nu_j -> 0 under refinement at fixed D2 > 0, so the formal order stays 2. v lives on cell
faces. The mass flux (v h)_x of eq1a is not an effect: it is always present.
"""
from typing import Any

import warp as wp


@wp.func
def hybrid_viscosity(v: Any, dx: Any, d2: Any):
    """nu = max(0, |v| dx / 2 - D2): the upwinding share of the hybrid scheme."""
    return wp.max(type(v)(0.5) * wp.abs(v) * dx - d2, type(v)(0.0))


@wp.func
def velocity_advection(v_left: Any, v: Any, v_right: Any, inv_dx: Any, nu: Any):
    """-v (v_right - v_left) / (2 dx) + nu (v_right - 2 v + v_left) / dx^2, given 1 / dx (the
    caller has it: no division per face)."""
    return (-v * (v_right - v_left) * type(v)(0.5) + nu * (v_right - type(v)(2.0) * v + v_left) * inv_dx) * inv_dx
