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

from vibsand.cli.libs import runner
from vibsand.errors import InputError, check_bounds, check_finite
from vibsand.vocabulary import normalize_device

__all__ = ["sizes", "names_of", "ints_in", "int_at_least", "number_in", "interval", "scan", "device",
           "require_device"]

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
        return check_finite("value", text)
    except InputError as e:
        raise _Bad(f"{text!r}: {e.allowed}") from None


def _check(v, lo=None, hi=None, *, lo_open=False):
    """v if it lies in the range; worded as every range check in vibsand (errors.check_bounds)."""
    try:
        return check_bounds("value", v, float(v), lo, hi, lo_open=lo_open)
    except InputError as e:
        raise _Bad(f"{v:g}: {e.allowed}") from None


def sizes(min_members: int = 1, min_cells: int = 8, *, empty: bool = False):
    """'MxN,MxN,...' -> [(M, N), ...] (members x cells), each at least min_members x min_cells.

    Where `empty`, '' or 'none' -> [].
    """
    def parse(text):
        if empty and text.strip() in ("", "none"):
            return []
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


def ints_in(lo=None, hi=None, *, empty: bool = True, increasing: bool = False):
    """A comma list of integers in [lo, hi] -> list (an empty list only where `empty`; strictly
    increasing where `increasing`)."""
    def parse(text):
        out = [int(_check(_int(x), lo, hi)) for x in _items(text)]
        if not out and not empty:
            raise _Bad("needs at least one integer")
        if increasing and any(b <= a for a, b in zip(out, out[1:])):
            raise _Bad(f"{text!r} is not increasing")
        return out
    return parse


def int_at_least(lo: int, *, multiple_of: int = 1):
    """An integer >= lo (and a multiple of `multiple_of`)."""
    def parse(text):
        v = int(_check(_int(text.strip()), lo))
        if v % multiple_of:
            raise _Bad(f"{v}: must be a multiple of {multiple_of}")
        return v
    return parse


def number_in(lo=None, hi=None, *, lo_open: bool = False):
    """A finite real number in [lo, hi] (in (lo, hi] where lo_open)."""
    return lambda text: _check(_float(text.strip()), lo, hi, lo_open=lo_open)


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
    """'cpu', 'cuda' or 'cuda:N' -> the name Warp uses ('cuda' -> 'cuda:0').

    Only the spelling, by vocabulary.normalize_device (the rule the Dask backend applies too);
    whether this machine has the device is :func:`require_device`'s question, asked after parsing.
    """

    def parse(text):
        try:
            return normalize_device(text.strip())
        except InputError as e:
            raise _Bad(f"{text!r}: {e.allowed}") from None
    return parse


def require_device(parser: argparse.ArgumentParser, name: str, flag: str = "--device") -> str:
    """`name` as Warp calls it ('cuda' -> 'cuda:0') if this machine has it; else parser.error.

    Call it right after parse_args: a CUDA device on a machine without one is exit 2 with one
    error line naming the flag and the devices there are, not Warp's traceback mid-run.
    """
    try:
        return runner.check_device(name, flag)
    except InputError as e:
        parser.error(f"argument {flag}: {e.value!r}: {e.allowed}")


def run_script(main, argv=None) -> int:
    """A script's ``main(argv)``, ending as the command line does: bad input found after the flags (an
    InputError: an output that exists, a state file without the member asked, ...) is one line
    ``SCRIPT: error: ...`` on stderr and exit 2, an I/O error (OSError) one line and exit 1; no traceback."""
    import os
    import sys

    prog = os.path.basename(sys.argv[0]) or "script"
    try:
        return int(main(argv) or 0)
    except InputError as e:
        print(f"{prog}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"{prog}: error: {' '.join((where + (e.strerror or str(e))).split())}", file=sys.stderr)
        return 1
