"""The impact: an exact delta kick (docs/model.md, "The drive").

gamma(t) contains v0 * delta(t - t_j) at each landing t_j. Integrating eq1b across the
shock (h is continuous) gives the exact jump

    v -> v - v0 * S(h_x)

with S the (optionally saturated) slope factor and v0 = f/omega the relative impact
speed in units of sqrt(g h0). The kernels stop a time step exactly at t_j and apply it.
"""
from typing import Any

import warp as wp


@wp.func
def kicked_velocity(v: Any, v0: Any, slope_factor: Any):
    """v - v0 S(h_x)."""
    return v - v0 * slope_factor
