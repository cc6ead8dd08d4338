"""Fluidization: velocity-dependent viscosity (docs/model.md, "The effects").

    D2(v) = D2_0 * (1 + eta * exp(-(v / v_f)^2))        (effect ``fluidization`` on)
    D2    = D2_0                                        (effect off)

A layer near rest (|v| << v_f) is 1 + eta times more viscous than a fluidized one.
"""
from typing import Any

import warp as wp


@wp.func
def fluidized_viscosity(d2: Any, eta: Any, inv_vf: Any, v: Any):
    """D2 (1 + eta exp(-(v/v_f)^2)), given 1/v_f (the kernels divide once per member)."""
    s = v * inv_vf
    return d2 * (type(d2)(1.0) + eta * wp.exp(-s * s))
