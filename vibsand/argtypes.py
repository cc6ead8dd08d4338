"""argparse types shared by the scripts: comma lists, sizes, ranges and device names.

Each function but :func:`require_device` returns an argparse ``type=`` callable. A bad value
raises ``argparse.ArgumentTypeError`` with the allowed range, so argparse prints its usage and
one error line naming the flag and exits with code 2 before the script computes or writes
anything; no traceback.

>>> sizes()("64x256,1024x512")
[(64, 256), (1024, 512)]
>>> ints_in(0, 1024)("0,128")
[0, 128]
"""
from __future__ import annotations

import argparse
import math

__all__ = ["sizes", "sizes_or_none", "names_of", "ints_in", "int_at_least", "number_in", "interval", "scan",
           "device", "require_device"]

_Bad = argparse.ArgumentTypeError


def _items(text: str) -> list:
    return [x.strip() for x in text.split(",") if x.strip()]


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise _Bad(f"{text!r} is not an integer") from None


def _float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise _Bad(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise _Bad(f"{text!r} is not a finite number")
    return x


def _range_text(lo, hi) -> str:
    return f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"


def _check(v, lo, hi):
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise _Bad(f"{v:g} is outside {_range_text(lo, hi)}")
    return v


def sizes(min_members: int = 1, min_cells: int = 8):
    """'MxN,MxN,...' -> [(M, N), ...] (members x cells), each at least min_members x min_cells."""
    def parse(text):
        out = []
        for item in _items(text):
            try:
                m, n = (int(x) for x in item.lower().split("x"))
            except ValueError:
                raise _Bad(f"{item!r} is not MxN (members x cells, e.g. 16384x512)") from None
            if m < min_members or n < min_cells:
                raise _Bad(f"{item!r}: members must be >= {min_members} and cells >= {min_cells}")
            out.append((m, n))
        if not out:
            raise _Bad("needs at least one MxN")
        return out
    return parse


def sizes_or_none(min_members: int = 1, min_cells: int = 8):
    """As :func:`sizes`, but '' or 'none' -> []."""
    inner = sizes(min_members, min_cells)
    return lambda text: [] if text.strip() in ("", "none") else inner(text)


def names_of(*allowed: str, empty: bool = True):
    """A comma list of distinct names from `allowed` -> list (an empty list only where `empty`)."""
    def parse(text):
        names = _items(text)
        bad = [x for x in names if x not in allowed]
        if bad:
            raise _Bad(f"{bad[0]!r} is not one of {', '.join(allowed)}")
        if not names and not empty:
            raise _Bad(f"needs at least one of {', '.join(allowed)}")
        twice = [x for i, x in enumerate(names) if x in names[:i]]
        if twice:
            raise _Bad(f"{twice[0]!r} is named twice")
        return names
    return parse


def ints_in(lo=None, hi=None, *, empty: bool = True):
    """A comma list of integers in [lo, hi] -> list (an empty list only where `empty`)."""
    def parse(text):
        out = [_check(_int(x), lo, hi) for x in _items(text)]
        if not out and not empty:
            raise _Bad("needs at least one integer")
        return out
    return parse


def int_at_least(lo: int, *, multiple_of: int = 1):
    """An integer >= lo (and a multiple of `multiple_of`)."""
    def parse(text):
        v = _int(text.strip())
        if v < lo:
            raise _Bad(f"must be at least {lo}, got {v}")
        if v % multiple_of:
            raise _Bad(f"must be a multiple of {multiple_of}, got {v}")
        return v
    return parse


def number_in(lo=None, hi=None, *, lo_open: bool = False):
    """A finite real number in [lo, hi] (in (lo, hi] where lo_open)."""
    def parse(text):
        v = _float(text.strip())
        if lo_open and lo is not None and v <= lo:
            raise _Bad(f"{v:g} must be greater than {lo:g}")
        return _check(v, lo, hi)
    return parse


def interval(lo=None, hi=None):
    """'a,b' with lo <= a < b <= hi -> (a, b)."""
    def parse(text):
        vals = [_float(x) for x in _items(text)]
        if len(vals) != 2:
            raise _Bad(f"{text!r} is not two numbers 'a,b'")
        a, b = (_check(v, lo, hi) for v in vals)
        if not a < b:
            raise _Bad(f"{text!r}: needs a < b")
        return a, b
    return parse


def scan(lo=None, hi=None, *, max_points: int = 100_000):
    """'start,stop,step' with lo <= start <= stop <= hi and step > 0 -> (start, stop, step)."""
    def parse(text):
        vals = [_float(x) for x in _items(text)]
        if len(vals) != 3:
            raise _Bad(f"{text!r} is not three numbers 'start,stop,step'")
        a, b, s = vals
        _check(a, lo, hi)
        _check(b, lo, hi)
        if not a <= b:
            raise _Bad(f"{text!r}: needs start <= stop")
        if not s > 0:
            raise _Bad(f"{text!r}: needs step > 0")
        if (b - a) / s + 1 > max_points:
            raise _Bad(f"{text!r}: more than {max_points} points")
        return a, b, s
    return parse


def device():
    """'cpu', 'cuda' or 'cuda:N' -> the name.

    Only the spelling is checked here (the scripts import Warp later); 'cuda' stays 'cuda' so
    that Warp picks its default CUDA device.
    """
    def parse(text):
        d = text.strip()
        if d in ("cpu", "cuda") or (d.startswith("cuda:") and d[5:].isdigit()):
            return d
        raise _Bad(f"{d!r}: must be cpu, cuda or cuda:N")
    return parse


def require_device(parser: argparse.ArgumentParser, name: str, flag: str = "--device") -> str:
    """`name` as Warp calls it ('cuda' -> 'cuda:0') if this machine has it; else parser.error.

    Call it right after parse_args: a CUDA device on a machine without one is exit 2 with one
    error line naming the flag and the devices there are, not Warp's traceback mid-run.
    """
    from .errors import InputError
    from .runner import check_device

    try:
        return check_device(name, flag)
    except InputError as e:
        parser.error(f"argument {flag}: {e.value!r}: {e.allowed}")
