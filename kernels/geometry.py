"""Planar and radial (axisymmetric) finite-volume geometry (docs/model.md, "Equations").

Cells i = 0..N-1 of width dx, centres x_i = (i + 1/2) dx; faces j = 0..N-1, face j being
the right face of cell j at x = (j + 1) dx. h lives at cell centres, v at faces.

    planar:  face area a_j = 1,            cell volume W_i = dx
    radial:  face area a_j = r_{j+1/2},    cell volume W_i = r_i dr = (r_{i+1/2}^2 - r_{i-1/2}^2)/2

so that sum_i W_i h_i (the mass; int h r dr in the radial case) changes only through the
boundary faces, which carry no flux. The radial axis r = 0 is the (absent) face -1 with
a = 0 and v = 0: regularity (v = 0, h_r = 0) is built in. The divergence used by the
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
