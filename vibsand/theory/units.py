"""Laboratory units <-> the model's dimensionless units (docs/model.md, "Units").

Length unit h0 (the filling height), time unit sqrt(h0/g), velocity unit sqrt(g h0). A drive at
frequency f (Hz) has the dimensionless angular frequency omega = 2 pi f sqrt(h0/g); a pattern of
wavelength lambda has q = 2 pi h0 / lambda and lambda / h0 = 2 pi / q.
"""
from __future__ import annotations

import math

from vibsand.errors import InputError, check_range

__all__ = ["G", "omega_from_hz", "hz_from_omega", "to_dimensionless", "from_dimensionless"]

#: standard gravity (m/s^2)
G = 9.80665


def _pos(name, x):
    return check_range(name, x, 0.0, None, lo_open=True)


def omega_from_hz(freq_hz: float, h0_mm: float) -> float:
    """omega = 2 pi f sqrt(h0 / g)."""
    return 2.0 * math.pi * _pos("freq_hz", freq_hz) * math.sqrt(_pos("h0_mm", h0_mm) * 1e-3 / G)


def hz_from_omega(omega: float, h0_mm: float) -> float:
    """f = omega / (2 pi sqrt(h0 / g))."""
    return _pos("omega", omega) / (2.0 * math.pi * math.sqrt(_pos("h0_mm", h0_mm) * 1e-3 / G))


def _scales(h0_mm: float) -> dict:
    h0 = h0_mm * 1e-3
    return {"time_unit_s": math.sqrt(h0 / G), "velocity_unit_m_s": math.sqrt(G * h0)}


def to_dimensionless(*, h0_mm: float, freq_hz: float, wavelength_mm: float | None = None) -> dict:
    """(h0 [mm], f [Hz], optional lambda [mm]) -> omega, period T, and q, lambda/h0."""
    h0_mm = _pos("h0_mm", h0_mm)
    freq_hz = _pos("freq_hz", freq_hz)
    omega = omega_from_hz(freq_hz, h0_mm)
    out = {"h0_mm": h0_mm, "freq_hz": freq_hz, "omega": omega, "f_star": omega / (2.0 * math.pi),
           "T": 2.0 * math.pi / omega, **_scales(h0_mm)}
    if wavelength_mm is not None:
        lam = _pos("wavelength_mm", wavelength_mm)
        out.update({"wavelength_mm": lam, "lambda_h0": lam / h0_mm, "q": 2.0 * math.pi * h0_mm / lam})
    return out


def from_dimensionless(*, omega: float, h0_mm: float, q: float | None = None,
                       lambda_h0: float | None = None) -> dict:
    """(omega, h0 [mm], optional q or lambda/h0) -> f [Hz] and the wavelength in mm."""
    omega = _pos("omega", omega)
    h0_mm = _pos("h0_mm", h0_mm)
    if q is not None and lambda_h0 is not None:
        raise InputError("q", q, "give either q or lambda_h0, not both")
    out = {"h0_mm": h0_mm, "omega": omega, "freq_hz": hz_from_omega(omega, h0_mm),
           "f_star": omega / (2.0 * math.pi), "T": 2.0 * math.pi / omega, **_scales(h0_mm)}
    if q is not None:
        q = _pos("q", q)
        lambda_h0 = 2.0 * math.pi / q
    elif lambda_h0 is not None:
        lambda_h0 = _pos("lambda_h0", lambda_h0)
        q = 2.0 * math.pi / lambda_h0
    if q is not None:
        out.update({"q": q, "lambda_h0": lambda_h0, "wavelength_mm": lambda_h0 * h0_mm})
    return out
