"""Planar and radial (axisymmetric) finite-volume geometry (docs/model.md, "Equations").

Cells i = 0..N-1 of width dx, centres x_i = (i + 1/2) dx; faces j = 0..N-1, face j being
the right face of cell j at x = (j + 1) dx. h lives at cell centres, v at faces.

    planar:  face area a_j = 1,            cell volume W_i = dx
    radial:  face area a_j = r_{j+1/2},    cell volume W_i = r_i dr = (r_{i+1/2}^2 - r_{i-1/2}^2)/2
    metric exponent alpha (radial layers, per member; ``alpha_metric`` kernels):
             face area a_j = r_{j+1/2}^alpha,
             cell volume W_i = (r_{i+1/2}^(alpha+1) - r_{i-1/2}^(alpha+1)) / (alpha + 1)
    (alpha = 1: the disk above; alpha = 0: a planar layer on [0, R] with a mirror wall at r = 0)

so that sum_i W_i h_i (the mass; int h r dr in the radial case) changes only through the
boundary faces, which carry no flux. The radial axis r = 0 is the (absent) face -1 with
a = 0 and v = 0: regularity (v = 0, h_r = 0) is built in (for every alpha: the kernels never read
face -1's area, only its v = 0). The divergence used by the
viscous term is div_i = (a_i v_i - a_{i-1} v_{i-1}) / W_i, i.e. (1/r)(r v)_r.
"""
from typing import Any

import warp as wp


@wp.func
def radial_face_area(j: int, dr: Any):
    """r_{j+1/2} = (j + 1) dr."""
    return type(dr)(j + 1) * dr


@wp.func
def radial_cell_volume(i: int, dr: Any):
    """r_i dr with r_i = (i + 1/2) dr."""
    return (type(dr)(i) + type(dr)(0.5)) * dr * dr


@wp.func
def metric_face_area(j: int, dxa: Any, alpha: wp.float64):
    """r_{j+1/2}^alpha = (j + 1)^alpha dr^alpha, with dxa = dr^alpha (``Coefficients``)."""
    return type(dxa)(wp.pow(wp.float64(j + 1), alpha)) * dxa


@wp.func
def metric_cell_volume(i: int, dxa1: Any, alpha: wp.float64):
    """((i + 1)^(alpha+1) - i^(alpha+1)) dr^(alpha+1) / (alpha + 1), with dxa1 = dr^(alpha+1); the
    difference of powers is taken in float64 whatever the state's precision."""
    a1 = alpha + wp.float64(1.0)
    return type(dxa1)((wp.pow(wp.float64(i + 1), a1) - wp.pow(wp.float64(i), a1)) / a1) * dxa1
