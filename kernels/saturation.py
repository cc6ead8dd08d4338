"""Slope saturation of the impact drive (docs/model.md, "Equations").

The drive acts on the slope through

    S(h_x) = h_x / sqrt(1 + h_x^2)        (effect ``saturation`` on)
    S(h_x) = h_x                          (effect off: the unsaturated, blow-up-prone form)

so that the drive stays finite as h_x -> inf. The same factor multiplies the exact delta
kick v -> v - v0 S(h_x) and the contact acceleration term -gamma(t) S(h_x).
"""
from typing import Any

import warp as wp


@wp.func
def saturated_slope(hx: Any):
    """S(h_x) = h_x / sqrt(1 + h_x^2): bounded by 1 in magnitude."""
    return hx / wp.sqrt(type(hx)(1.0) + hx * hx)
