"""Angle-of-repose friction (docs/model.md, "The effects").

    B(h_x) = B0 * (1 + B1 * exp(-(h_x / kappa)^2))      (effect ``repose`` on)
    B      = B0                                         (effect off)

Friction is enhanced where the surface is flatter than the characteristic slope kappa.
B has units 1/tau; it damps v through the term -B v of eq1b.
"""
from typing import Any

import warp as wp


@wp.func
def repose_friction(b0: Any, b1: Any, inv_kappa: Any, hx: Any):
    """B0 (1 + B1 exp(-(h_x/kappa)^2)), given 1/kappa (the kernels divide once per member)."""
    s = hx * inv_kappa
    return b0 * (type(b0)(1.0) + b1 * wp.exp(-s * s))
