"""The drive: a completely inelastic ball on a sinusoidally vibrated plate.

Conventions (docs/model.md, "The drive"): phase phi = omega t in radians, plate y_p = Gamma sin(phi)
in units of g / omega_bar^2, velocities in g / omega_bar. The ball takes off when Gamma sin(phi)
rises through 1 (plate accelerating downwards faster than g), flies the parabola

    y_b = y_p(phi0) + Gamma cos(phi0) (phi - phi0) - (phi - phi0)^2 / 2,

lands at the first phi1 > phi0 with y_b = y_p and hits the plate with the relative speed

    f = Gamma (cos(phi1) - cos(phi0)) + (phi1 - phi0)        (the layer's kick is v0 = f / omega).

It then sticks to the plate; if Gamma sin(phi1) > 1 it leaves again at once, otherwise it rests
until the next phase where Gamma sin(phi) rises through 1. For Gamma <= 1 it never leaves.

The model lies in two modules, by concept; every name is importable from here too:

* ``vibsand.theory.flight``: one flight, its landing solved to rounding (:func:`flight`,
  :func:`landing_residual`, :func:`next_takeoff`), and the period-1 branch (:func:`impact_speed`, the
  named Gammas GAMMA_LOCK, GAMMA_PD, GAMMA_LOCK2 of :func:`bifurcation_points`, the range's end GAMMA_MAX);
* ``vibsand.theory.attractor``: the motion after the transient at each Gamma (:func:`attractor`, an
  :class:`Attractor`: its cycle of flights, or a seeded sample where it is chaotic).
"""
from __future__ import annotations

from vibsand.theory.attractor import (
    Attractor,
    _u01,  # noqa: F401 - the seeded draws, read by tests/test_ball.py
    attractor,
)
from vibsand.theory.flight import (
    GAMMA_LOCK,
    GAMMA_LOCK2,
    GAMMA_MAX,
    GAMMA_PD,
    TWO_PI,  # noqa: F401 - 2 pi, as this module has always named it
    bifurcation_points,
    flight,
    impact_speed,
    landing_residual,
    next_takeoff,
)

__all__ = [
    "Attractor",
    "attractor",
    "impact_speed",
    "flight",
    "landing_residual",
    "next_takeoff",
    "bifurcation_points",
    "GAMMA_MAX",
    "GAMMA_LOCK",
    "GAMMA_PD",
    "GAMMA_LOCK2",
]
