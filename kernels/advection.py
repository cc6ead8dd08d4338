"""Self-advection of the horizontal velocity (MODEL.md, eq1b's v v_x).

    -v v_x  ~  -v_j (v_{j+1} - v_{j-1}) / (2 dx)         (effect ``advection`` on)
    0                                                    (effect off)

Central, second order, on the staggered face grid (v lives on cell faces). The mass flux
(v h)_x of eq1a is not an effect: it is always present (the continuity equation).
"""
from typing import Any

import warp as wp


@wp.func
def velocity_advection(v_left: Any, v: Any, v_right: Any, inv_2dx: Any):
    """-v (v_right - v_left) / (2 dx)."""
    return -v * (v_right - v_left) * inv_2dx
