"""The checks of one scene value: a parsed TOML value -> the Python value, or an InputError naming its field.

``check_keys`` (a table's keys), ``get_int``, ``get_float``, ``get_bool``, ``get_str``, ``get_choice``,
``check_param`` (a model parameter within its :data:`vibsand.sim.params.SPECS` range),
``check_structural`` (cells, effects, geometry, ...) and ``check_name`` (a scene name) each take the dotted
field `where` they check and raise :class:`vibsand.errors.InputError` with the project's wording ("allowed
range is [0, 8]"). The schema's value types (:mod:`vibsand.scan.fieldtypes`) are built on them, and the
code that builds the scene objects calls them directly.
"""
import math

import numpy as np

from vibsand.errors import InputError, check_bounds
from vibsand.sim.params import SPECS
from vibsand.vocabulary import BOUNDARIES, DRIVES, EFFECT_NAMES, GEOMETRIES, PRECISIONS, SCENE_IC_KINDS

__all__ = ["check_keys", "get_int", "get_float", "get_bool", "get_choice", "get_str", "check_param",
           "check_structural", "check_name", "CELLS"]

CELLS = (8, 1 << 20)


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _show(x):
    """A short rendering of a bad value for an error message."""
    if isinstance(x, (dict, list)):
        s = repr(x)
        return s if len(s) <= 60 else s[:57] + "..."
    return x


def check_keys(where: str, d, allowed, unknown: str = "unknown key; allowed: ") -> dict:
    """`d` must be a table whose keys are all in `allowed`."""
    if not isinstance(d, dict):
        raise InputError(where or "scene", _show(d), "must be a table")
    for k in d:
        if k not in allowed:
            raise InputError(f"{where}.{k}" if where else str(k), _show(d[k]), unknown + ", ".join(allowed))
    return d


def get_int(where: str, x, lo: int | None = None, hi: int | None = None) -> int:
    """`x` as an int within [lo, hi] (an integral float is accepted), or InputError naming `where`."""
    if isinstance(x, bool) or not isinstance(x, int):
        if isinstance(x, float) and math.isfinite(x) and x == int(x):
            x = int(x)
        else:
            raise InputError(where, _show(x), "must be an integer")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise InputError(where, x, f"allowed range is [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]")
    return int(x)


def _to_float(where: str, x) -> float:
    if not _is_num(x):
        raise InputError(where, _show(x), "must be a real number")
    try:
        xf = float(x)
    except OverflowError:
        raise InputError(where, _show(x), "must be a finite number") from None
    if not math.isfinite(xf):
        raise InputError(where, x, "must be a finite number")
    return xf


def get_float(where: str, x, lo=None, hi=None, *, lo_open=False, hi_open=False) -> float:
    """`x` as a float within the bounds, or InputError naming `where`."""
    return check_bounds(where, x, _to_float(where, x), lo, hi, lo_open=lo_open, hi_open=hi_open)


def get_bool(where: str, x) -> bool:
    """`x` if it is a bool, or InputError naming `where`."""
    if not isinstance(x, bool):
        raise InputError(where, _show(x), "must be true or false")
    return x


def get_str(where: str, x) -> str:
    """`x` if it is a str, or InputError naming `where`."""
    if not isinstance(x, str):
        raise InputError(where, _show(x), "must be a string")
    return x


def get_choice(where: str, x, choices) -> str:
    """`x` if it is one of `choices`, or InputError naming `where` and the choices."""
    if not isinstance(x, str) or x not in choices:
        raise InputError(where, _show(x), "must be one of " + ", ".join(f'"{c}"' for c in choices))
    return x


def _int_choice(where: str, x, choices) -> int:
    if get_int(where, x) not in choices:
        raise InputError(where, x, "must be one of " + ", ".join(map(str, choices)))
    return int(x)


def check_param(where: str, name: str, x) -> float:
    """A value of parameter `name` (vibsand.sim.params.SPECS), with the dotted field `where`."""
    xf = _to_float(where, x)
    try:
        SPECS[name].check(np.array([xf]))
    except InputError as e:
        raise InputError(where, x, e.allowed) from None
    return xf


def _effects_value(where: str, x) -> tuple:
    if isinstance(x, str):
        if x == "all":
            return EFFECT_NAMES
        if x == "none":
            return ()
        raise InputError(where, x, 'must be "all", "none" or a list of effect names: ' + ", ".join(EFFECT_NAMES))
    if not isinstance(x, list):
        raise InputError(where, _show(x), 'must be "all", "none" or a list of effect names')
    seen = []
    for k, n in enumerate(x):
        if not isinstance(n, str) or n not in EFFECT_NAMES:
            raise InputError(f"{where}[{k}]", _show(n), "unknown effect; known: " + ", ".join(EFFECT_NAMES))
        if n in seen:
            raise InputError(f"{where}[{k}]", n, "effect listed twice")
        seen.append(n)
    return tuple(n for n in EFFECT_NAMES if n in seen)  # canonical order


_CHOICES = {"geometry": GEOMETRIES, "boundary": BOUNDARIES, "drive": DRIVES, "precision": PRECISIONS,
            "ic_kind": SCENE_IC_KINDS}


def check_structural(where: str, name: str, x):
    """Validate one structural value (a scene [model]/[numerics]/[initial] setting)."""
    if name == "cells":
        return get_int(where, x, *CELLS)
    if name == "effects":
        return _effects_value(where, x)
    return get_choice(where, x, _CHOICES[name])


def check_name(where: str, name: str) -> str:
    """A scene name: the default output is <name>.h5 in the working directory."""
    if not name or len(name) > 200:
        raise InputError(where, name, "must be a non-empty string of at most 200 characters")
    if ("/" in name or "\\" in name or name.startswith(".") or name != name.strip()
            or any(ord(c) < 32 or ord(c) == 127 for c in name)):
        raise InputError(where, name, "must be usable as a file name: no / or \\, no control characters, "
                         "no leading '.' and no leading or trailing spaces")
    return name
