"""`vibsand units`: millimetres and hertz to and from the model's dimensionless units."""
from __future__ import annotations

import json
import math

from vibsand.errors import InputError
from vibsand.theory import units

__all__ = ["register"]

_LABELS = [
    ("h0_mm", "h0", "mm"),
    ("freq_hz", "f", "Hz"),
    ("omega", "omega = 2 pi f sqrt(h0/g)", ""),
    ("f_star", "f* = omega / (2 pi)", ""),
    ("T", "T = 2 pi / omega", "sqrt(h0/g)"),
    ("time_unit_s", "time unit sqrt(h0/g)", "s"),
    ("velocity_unit_m_s", "velocity unit sqrt(g h0)", "m/s"),
    ("wavelength_mm", "wavelength", "mm"),
    ("lambda_h0", "lambda / h0", ""),
    ("q", "q = 2 pi h0 / lambda", ""),
]


def register(subparsers) -> None:
    """Add the `units` command's parser to `subparsers`."""
    p = subparsers.add_parser(
        "units",
        help="convert h0 [mm], f [Hz], wavelength [mm] to and from omega, q, lambda/h0",
        description=(
            "Forward: --h0-mm H --freq-hz F [--wavelength-mm L] gives omega (and q, lambda/h0). "
            "Reverse: --omega W --h0-mm H [--q Q | --lambda-h0 X] gives f in Hz (and the wavelength in mm). "
            "g = 9.80665 m/s^2."
        ),
    )
    p.add_argument("--h0-mm", type=float, required=True, help="filling height h0 in mm")
    p.add_argument("--freq-hz", type=float, help="drive frequency in Hz (forward)")
    p.add_argument("--wavelength-mm", type=float, help="pattern wavelength in mm (forward)")
    p.add_argument("--omega", type=float, help="dimensionless angular frequency (reverse)")
    p.add_argument("--q", type=float, help="dimensionless wavenumber q = 2 pi h0 / lambda (reverse)")
    p.add_argument("--lambda-h0", type=float, help="wavelength in units of h0 (reverse)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_run)


#: positive inputs beyond these under- or overflow the conversions (sqrt(h0/g), 2 pi f sqrt(h0/g), ...)
_TINY, _HUGE = 1e-100, 1e100


def _run(args) -> int:
    """`vibsand units`: vibsand.theory.units' conversion, forward or reverse, printed."""
    for name in ("h0_mm", "freq_hz", "wavelength_mm", "omega", "q", "lambda_h0"):
        x = getattr(args, name)
        if x is not None and math.isfinite(x) and x > 0 and not _TINY <= x <= _HUGE:
            raise InputError(name, x, f"allowed range is [{_TINY:g}, {_HUGE:g}] (the conversion under- or overflows)")
    if args.freq_hz is not None and args.omega is not None:
        raise InputError("omega", args.omega, "give either --freq-hz (forward) or --omega (reverse), not both")
    if args.freq_hz is not None:
        if args.q is not None or args.lambda_h0 is not None:
            raise InputError("q", args.q if args.q is not None else args.lambda_h0,
                             "--q/--lambda-h0 belong to the reverse conversion (with --omega); use --wavelength-mm")
        out = units.to_dimensionless(h0_mm=args.h0_mm, freq_hz=args.freq_hz, wavelength_mm=args.wavelength_mm)
    elif args.omega is not None:
        if args.wavelength_mm is not None:
            raise InputError("wavelength_mm", args.wavelength_mm,
                             "--wavelength-mm belongs to the forward conversion (with --freq-hz); use --q or --lambda-h0")
        out = units.from_dimensionless(omega=args.omega, h0_mm=args.h0_mm, q=args.q, lambda_h0=args.lambda_h0)
    else:
        raise InputError("freq_hz", None, "give --freq-hz F (forward) or --omega W (reverse)")
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for key, label, unit in _LABELS:
        if key in out:
            print(f"{label:<28s} {out[key]:.6g}{(' ' + unit) if unit else ''}")
    return 0
