"""The value types of the scene schema: each a check (:mod:`vibsand.scan.values`) and its JSON Schema.

A key of a table of :mod:`vibsand.scan.schema` is annotated with one of these (``Int(lo, hi)``,
``Float(...)``, ``Choice(...)``, ``Bool``, ``Str``, ``Name``, ``Device``, ``TimeOrder``, ``Param(name)``,
``Structural(name)``, ``GridAxis(name)``, ``Column(name)``, ``RandomRange(name)``): pydantic runs the
check, whose InputErrors name the field :data:`HERE` (``validate`` puts the dotted path in), and the
JSON Schema is what ``vibsand run --schema`` prints for it. ``_opt`` and ``_dflt`` declare a key
without and with a default value.
"""
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import Field, PlainValidator, WithJsonSchema

from vibsand.errors import InputError
from vibsand.scan.values import (
    _CHOICES,
    CELLS,
    _int_choice,
    _show,
    check_keys,
    check_name,
    check_param,
    check_structural,
    get_bool,
    get_choice,
    get_float,
    get_int,
    get_str,
)
from vibsand.sim.params import SPECS
from vibsand.sim.tableau import TIME_ORDERS
from vibsand.vocabulary import DEVICE_PATTERN, EFFECT_NAMES, STRUCTURAL, check_device_spelling

__all__ = ["HERE", "MAX_AXIS", "Int", "Float", "Choice", "Bool", "Str", "Name", "Device", "TimeOrder", "Param",
           "Structural", "GridAxis", "Column", "Range", "RandomRange"]

MAX_AXIS = 1_000_000

#: stands for the dotted path of the value being checked; validate() puts the path in
HERE = "\x00"


# --------------------------------------------------------------------------- the value types
def _type(check, schema: dict):
    """A field type: `check(value)` validates (InputErrors at HERE), `schema` is its JSON Schema."""
    return Annotated[Any, PlainValidator(check), WithJsonSchema(schema)]


def _num_schema(kind: str, lo=None, hi=None, lo_open=False, hi_open=False, **extra) -> dict:
    s = {"type": kind}
    if lo is not None:
        s["exclusiveMinimum" if lo_open else "minimum"] = lo
    if hi is not None:
        s["exclusiveMaximum" if hi_open else "maximum"] = hi
    return {**s, **extra}


def Int(lo: int | None = None, hi: int | None = None):
    """A schema type: an integer within [lo, hi], with its JSON Schema."""
    return _type(lambda x: get_int(HERE, x, lo, hi), _num_schema("integer", lo, hi))


def Float(lo=None, hi=None, *, lo_open=False, hi_open=False):
    """A schema type: a number within the bounds, with its JSON Schema."""
    return _type(lambda x: get_float(HERE, x, lo, hi, lo_open=lo_open, hi_open=hi_open),
                 _num_schema("number", lo, hi, lo_open, hi_open))


def Choice(choices):
    """A schema type: one of `choices`, with its JSON Schema."""
    return _type(lambda x: get_choice(HERE, x, choices), {"enum": list(choices)})


Bool = _type(lambda x: get_bool(HERE, x), {"type": "boolean"})
Str = _type(lambda x: get_str(HERE, x), {"type": "string"})
#: check_name's rules as a regular expression (no lookaround: editors' regex engines differ)
NAME_PATTERN = r"^[^./\\\s\x00-\x1f\x7f]([^/\\\x00-\x1f\x7f]*[^/\\\s\x00-\x1f\x7f])?$"
Name = _type(lambda x: check_name(HERE, get_str(HERE, x)),
             {"type": "string", "minLength": 1, "maxLength": 200, "pattern": NAME_PATTERN})
Device = _type(lambda x: check_device_spelling(HERE, get_str(HERE, x)), {"type": "string", "pattern": DEVICE_PATTERN})
TimeOrder = _type(lambda x: _int_choice(HERE, x, TIME_ORDERS), {"enum": list(TIME_ORDERS)})


def _param_schema(name: str) -> dict:
    s = SPECS[name]
    return _num_schema("number", s.lo, s.hi, s.lo_open, s.hi_open, description=f"{s.doc} [{s.unit}]")


def Param(name: str):
    """A value of parameter `name`: its SPECS range."""
    return _type(lambda x: check_param(HERE, name, x), _param_schema(name))


_EFFECTS_SCHEMA = {"anyOf": [{"enum": ["all", "none"]},
                             {"type": "array", "items": {"enum": list(EFFECT_NAMES)}, "uniqueItems": True}]}


def _structural_schema(name: str) -> dict:
    if name == "cells":
        return _num_schema("integer", *CELLS)
    if name == "effects":
        return _EFFECTS_SCHEMA
    return {"enum": list(_CHOICES[name])}


def Structural(name: str):
    """A schema type: a value of the structural setting `name` (cells, effects, ...)."""
    return _type(lambda x: check_structural(HERE, name, x), _structural_schema(name))


def _values(where: str, name: str, x, what: str) -> tuple:
    """A non-empty list of values of `name` (a parameter or a structural setting)."""
    if not isinstance(x, list) or not x:
        raise InputError(where, _show(x), f"must be a non-empty list ({what})")
    if len(x) > MAX_AXIS:
        raise InputError(where, f"<{len(x)} values>", f"at most {MAX_AXIS} values")
    check = check_structural if name in STRUCTURAL else check_param
    return tuple(check(f"{where}[{k}]", name, v) for k, v in enumerate(x))


def _value_schema(name: str) -> dict:
    return _structural_schema(name) if name in STRUCTURAL else _param_schema(name)


def _list_schema(name: str, **extra) -> dict:
    return {"type": "array", "items": _value_schema(name), "minItems": 1, **extra}


def _grid_axis(where: str, name: str, spec) -> tuple:
    """The values of a grid axis: a list, or {start, stop, num, log = false} (numpy linspace / geomspace)."""
    if isinstance(spec, dict):
        if name in STRUCTURAL:
            raise InputError(where, _show(spec), f"'{name}' takes a list of values")
        check_keys(where, spec, ("start", "stop", "num", "log"))
        for k in ("start", "stop", "num"):
            if k not in spec:
                raise InputError(f"{where}.{k}", None, "missing (a range is {start, stop, num, log = false})")
        log = get_bool(f"{where}.log", spec.get("log", False))
        a = check_param(f"{where}.start", name, spec["start"])
        b = check_param(f"{where}.stop", name, spec["stop"])
        num = get_int(f"{where}.num", spec["num"], 1, MAX_AXIS)
        if log:
            if a <= 0:
                raise InputError(f"{where}.start", spec["start"], "must be > 0 for log = true")
            if b <= 0:
                raise InputError(f"{where}.stop", spec["stop"], "must be > 0 for log = true")
            vals = np.geomspace(a, b, num)
        else:
            vals = np.linspace(a, b, num)
        vals[0], vals[-1] = a, b  # exact end points
        return tuple(float(v) for v in vals)
    if not isinstance(spec, list):
        raise InputError(where, _show(spec), "must be a list of values or {start, stop, num, log}")
    if not spec:
        raise InputError(where, spec, "must have at least one value")
    return _values(where, name, spec, "the axis' values")


def GridAxis(name: str):
    """A schema type: a grid axis of `name`: a list of values, or {start, stop, num[, log]}."""
    schema = _list_schema(name)
    if name not in STRUCTURAL:
        p = _param_schema(name)
        rng = {"type": "object", "additionalProperties": False, "required": ["start", "stop", "num"],
               "description": "num values from start to stop, evenly spaced (in log x with log = true)",
               "properties": {"start": p, "stop": p, "num": _num_schema("integer", 1, MAX_AXIS),
                              "log": {"type": "boolean", "default": False}}}
        schema = {"anyOf": [schema, rng], "description": p["description"]}
    return _type(lambda x: _grid_axis(HERE, name, x), schema)


def Column(name: str):
    """A schema type: a table column of `name`, one value per row."""
    return _type(lambda x: _values(HERE, name, x, "one value per row"), _list_schema(name))


@dataclass(frozen=True)
class Range:
    """A random axis as written: [lo, hi] or {lo, hi, log}; lo_at, hi_at: where lo and hi were."""
    lo: float
    hi: float
    log: bool | None
    lo_raw: Any
    hi_raw: Any
    lo_at: str
    hi_at: str


def _range(where: str, name: str, spec) -> Range:
    log = None
    if isinstance(spec, dict):
        check_keys(where, spec, ("lo", "hi", "log"))
        for k in ("lo", "hi"):
            if k not in spec:
                raise InputError(f"{where}.{k}", None, "missing (a range is [lo, hi] or {lo, hi, log})")
        lo_x, hi_x, lo_at, hi_at = spec["lo"], spec["hi"], ".lo", ".hi"
        if "log" in spec:
            log = get_bool(f"{where}.log", spec["log"])
    elif isinstance(spec, list) and len(spec) == 2:
        (lo_x, hi_x), lo_at, hi_at = spec, "[0]", "[1]"
    else:
        raise InputError(where, _show(spec), "must be a range [lo, hi] or {lo, hi, log}")
    lo = check_param(where + lo_at, name, lo_x)
    hi = check_param(where + hi_at, name, hi_x)
    return Range(lo, hi, log, lo_x, hi_x, lo_at, hi_at)


def RandomRange(name: str):
    """A schema type: the range [lo, hi] (and log) a random axis of `name` is sampled in."""
    p = _param_schema(name)
    schema = {"anyOf": [{"type": "array", "items": p, "minItems": 2, "maxItems": 2},
                        {"type": "object", "additionalProperties": False, "required": ["lo", "hi"],
                         "properties": {"lo": p, "hi": p, "log": {"type": "boolean"}}}],
              "description": p["description"] + "; sampled between lo and hi"}
    return _type(lambda x: _range(HERE, name, x), schema)


def _opt(description: str | None = None, default=None, **kw):
    """An optional key that has no default value to show (TOML has no null)."""
    return Field(default, description=description, json_schema_extra=lambda s: s.pop("default", None), **kw)


def _dflt(default, description: str | None = None, **kw):
    return Field(default, description=description, **kw)
