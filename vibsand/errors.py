"""User-facing input errors.

Every check of user input raises :class:`InputError`, naming the field, the value
and the allowed range. The command line turns it into one line on stderr and exit
code 2, with no traceback.
"""
from __future__ import annotations

import math

__all__ = ["InputError", "check_finite", "check_range", "check_bounds", "check_choice", "error_line"]


class InputError(ValueError):
    """Bad user input: `field` = `value` is outside `allowed`."""

    def __init__(self, field: str, value, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: {allowed}")


def check_finite(field: str, value) -> float:
    """`value` as a finite float, or InputError naming `field`."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be a real number") from None
    if not math.isfinite(x):
        raise InputError(field, value, "must be a finite number")
    return x


def check_range(field: str, value, lo=None, hi=None, *, lo_open=False, hi_open=False) -> float:
    """Return float(value) if lo <(=) value <(=) hi, else raise InputError."""
    return check_bounds(field, value, check_finite(field, value), lo, hi, lo_open=lo_open, hi_open=hi_open)


def check_bounds(field: str, value, x: float, lo=None, hi=None, *, lo_open=False, hi_open=False) -> float:
    """Return x (the finite float of `value`) if lo <(=) x <(=) hi, else raise InputError.

    The one place a range is compared and worded; callers convert `value` their own way
    (a scene parser refuses booleans and strings that float() would take).
    """
    bad = False
    if lo is not None:
        bad |= x <= lo if lo_open else x < lo
    if hi is not None:
        bad |= x >= hi if hi_open else x > hi
    if bad:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise InputError(field, value, f"allowed range is {left}{lo_s}, {hi_s}{right}")
    return x


def check_choice(field: str, value, choices) -> str:
    """`value` if it is one of `choices`, else InputError naming `field` and the choices."""
    if value not in choices:
        raise InputError(field, value, "must be one of " + ", ".join(map(str, choices)))
    return value


def error_line(stderr: str) -> tuple[bool, str]:
    """(clean, line) of a failed `vibsand` command's stderr, Warp's own start-up lines ("Warp ...") aside: clean
    when what is left is one ``vibsand: error: ...`` line and no traceback; line is its first line ("" if none)."""
    lines = [x for x in stderr.splitlines() if x.strip() and not x.startswith("Warp ")]
    clean = len(lines) == 1 and lines[0].startswith("vibsand: error: ") and "Traceback" not in stderr
    return clean, (lines[0] if lines else "")
