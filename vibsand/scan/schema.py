"""The scene schema, declared once: every table, key, type, default and allowed range of a scene.

Each table of a scene TOML (docs/scenes.md) is a pydantic model below, each key a field whose
type is one of the value types of this module (``Int(lo, hi)``, ``Float(...)``, ``Choice(...)``,
``Param(name)``, ...). A value type carries both its check, which raises
:class:`vibsand.errors.InputError` with the project's wording ("allowed range is [0, 8]"), and
its JSON Schema. :func:`validate` runs a model on a parsed table and turns the first failure into
one InputError naming the dotted field (``parameters.grid.gamma[2]``), the value and what is
allowed; :func:`scene_json_schema` is the JSON Schema of a whole scene, shipped as
``vibsand/scene.schema.json`` for editors and printed by ``vibsand run --schema``.

The names come from where they are defined: effect, IC-kind, geometry, boundary, drive,
precision and device spellings from :mod:`vibsand.vocabulary`, time orders from
:mod:`vibsand.sim.tableau`, parameter names and ranges from :data:`vibsand.sim.params.SPECS`, verdict
names and thresholds from :mod:`vibsand.scan.verdict`. What depends on several keys at once (a
parameter given twice, the members of a space, a ramp's levels, a refinement's axes) is checked
by the code that builds the scene objects (:mod:`vibsand.scan.space`, :mod:`vibsand.scan.scene`,
:mod:`vibsand.scan.ramp`, :mod:`vibsand.scan.refine`), still as InputErrors naming their field.
"""
import json
import math
from dataclasses import dataclass, fields
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    PrivateAttr,
    ValidationError,
    WithJsonSchema,
    create_model,
    model_validator,
)

from vibsand.errors import InputError, check_bounds
from vibsand.sim.params import IC_PARAMS, SPECS
from vibsand.sim.tableau import TABLEAUS, TIME_ORDERS
from vibsand.vocabulary import (
    BOUNDARIES,
    DEVICE_PATTERN,
    DRIVES,
    EFFECT_NAMES,
    GEOMETRIES,
    KERNEL_CHOICES,
    PRECISIONS,
    SCENE_IC_KINDS,
    STRUCTURAL,
    VERDICTS,
    check_device_spelling,
)

__all__ = [
    "STRUCTURAL", "MAX_MEMBERS", "MAX_AXIS", "MAX_SEED", "MAX_PERIODS", "Record", "Numerics", "SeedSpec",
    "SceneTable", "ParametersTable", "RampTable", "RefineTable", "VerdictTable", "SeedsTable", "validate",
    "scene_json_schema", "schema_text", "Thresholds", "LAST_MIN", "check_keys", "get_int", "get_float", "get_bool", "get_choice", "get_str",
    "check_param", "check_structural", "check_name",
]

MAX_MEMBERS = 2_000_000
MAX_AXIS = 1_000_000
MAX_SEED = 2**31
MAX_PERIODS = 10**8
CELLS = (8, 1 << 20)
KERNELS = KERNEL_CHOICES
#: the fewest strobe samples a verdict is drawn from (verdict.last)
LAST_MIN = 4
#: the most levels of a Gamma ramp (vibsand.scan.ramp)
RAMP_MAX_LEVELS = 100_000
#: the most halvings of one grid gap in a refinement (2^30 lattice steps; vibsand.scan.refine)
REFINE_MAX_LEVELS = 30
REFINE_ROUNDS = 10
REFINE_MAX_MEMBERS = 100_000

#: stands for the dotted path of the value being checked; validate() puts the path in
HERE = "\x00"


# --------------------------------------------------------------------------- the scene objects
@dataclass(frozen=True)
class Record:
    strobe_phase: float = 0.0
    snapshots: bool = False
    snapshot_every: int = 1
    final_state: bool = True


@dataclass(frozen=True)
class Numerics:
    precision: str = "float32"
    safety: float = 0.8
    device: str = "cpu"
    periods_per_launch: int = 25
    batch_size: int = 256
    threads: int = 0
    kernel: str = "auto"
    time_order: int = 2


@dataclass(frozen=True)
class SeedSpec:
    base: int = 0
    repeats: int = 1
    mode: str = "member"


@dataclass(frozen=True)
class Thresholds:
    """Verdict thresholds (scene table ``[verdict]``); see vibsand.scan.verdict's module docstring."""

    last: int = 50                 # K: periods at the end of the run the verdict looks at (capped at the run length)
    flat_amp: float = 0.1          # amp = max h - min h below this over the last K periods: flat
    excite_threshold: float = 0.05  # |h - mean h| above this: the cell is excited (kernel-side)
    extent_fraction: float = 0.5   # localized: excited extent below this fraction of the domain
    period2_ratio: float = 0.2     # period-2: median d2 / median d1 below this
    d1_min: float = 1e-3           # ... and median d1 above this (else the motion is static)
    steady_tol: float = 0.1        # steady: |amp_k - amp_{k-2}| / mean amp below this
    localized_amp: float | None = None  # localized needs amp_max >= this (None: 2 sqrt(2) excite_threshold)

    @property
    def localized_amp_value(self) -> float:
        """The least amp_max of an "oscillon" or "several" verdict (default 2 sqrt(2) x excite_threshold: below it
        the extent cannot tell a localized state from a weak extended wave)."""
        if self.localized_amp is not None:
            return float(self.localized_amp)
        return 2.0 * np.sqrt(2.0) * self.excite_threshold

    @classmethod
    def from_dict(cls, d, where: str = "verdict") -> "Thresholds":
        """The thresholds of a ``[verdict]`` table (validated here)."""
        return cls.from_table(validate(VerdictTable, d, where))

    @classmethod
    def from_table(cls, t) -> "Thresholds":
        """The thresholds of a validated ``[verdict]`` table (VerdictTable declares their ranges)."""
        return cls(**{k: getattr(t, k) for k in t.keys})

    def as_dict(self) -> dict:
        """Every threshold as used (localized_amp resolved to its value)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["localized_amp"] = self.localized_amp_value
        return d


# --------------------------------------------------------------------------- the value checks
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


# --------------------------------------------------------------------------- the tables
class Table(BaseModel):
    """A TOML table: unknown keys are errors; `given(key)` tells a key written from a default."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    unknown: ClassVar[str] = "unknown key; allowed: "
    _keys: tuple = PrivateAttr(default=())

    @model_validator(mode="wrap")
    @classmethod
    def _table(cls, data, handler):
        if isinstance(data, Table):
            return data
        cls._check_keys(data)
        m = handler(data)
        m._keys = tuple(data)
        m.check()
        return m

    @classmethod
    def _check_keys(cls, data) -> None:
        check_keys(HERE, data, tuple(cls.model_fields), cls.unknown)

    def check(self) -> None:
        """Rules between keys of the table, once every key is valid (InputErrors at HERE...)."""

    def given(self, key: str) -> bool:
        """Whether `key` was written in the table (not only defaulted)."""
        return key in self.model_fields_set

    @property
    def keys(self) -> tuple:
        """The keys as written, in file order."""
        return self._keys


class _AxesTable(Table):
    unknown: ClassVar[str] = "unknown parameter; known: "


def _axes(model: str, doc: str, typ, names) -> type:
    fields = {n: (typ(n), _opt(None)) for n in names}
    return create_model(model, __base__=_AxesTable, __doc__=doc, **fields)


GridTable = _axes("GridTable", "Axes of a Cartesian grid, each a list of values or {start, stop, num, log = false}; "
              "the first axis in the file varies slowest.", GridAxis, (*SPECS, *STRUCTURAL))
_Columns = _axes("ColumnsTable", "Explicit columns of equal length, one row per point.", Column, (*SPECS, *STRUCTURAL))


class ColumnsTable(_Columns):
    __doc__ = _Columns.__doc__

    def check(self):
        """Every column has the same number of rows (InputError otherwise)."""
        n_rows = None
        for name in self.keys:
            col = getattr(self, name)
            if n_rows is None:
                n_rows = len(col)
            elif len(col) != n_rows:
                raise InputError(f"{HERE}.{name}", f"<{len(col)} values>",
                                 f"every table column needs the same number of rows ({n_rows})")


RANDOM_METHODS = ("uniform", "loguniform", "lhs")
_Random = create_model(
    "Random", __base__=_AxesTable,
    method=(Choice(RANDOM_METHODS), Field(description='the sampling method: "uniform", "loguniform" or "lhs"')),
    samples=(Int(1, MAX_MEMBERS), Field(description="the number of samples")),
    seed=(Int(0, 2**63 - 1), _dflt(0, "seed of numpy's PCG64 generator that draws the samples")),
    **{n: (RandomRange(n), _opt(None)) for n in SPECS})


class RandomTable(_Random):
    """Random samples: method, samples, seed and one range [lo, hi] or {lo, hi, log} per sampled parameter."""

    SETTINGS: ClassVar[tuple] = ("method", "samples", "seed")

    @classmethod
    def _check_keys(cls, data) -> None:
        for k in data if isinstance(data, dict) else ():
            if k in STRUCTURAL:
                raise InputError(f"{HERE}.{k}", k, "a structural setting cannot be sampled at random; "
                                 "use a grid or a table")
        super()._check_keys(data)

    @property
    def axes(self) -> list:
        """The sampled parameters (the keys that are not settings)."""
        return [k for k in self.keys if k not in self.SETTINGS]

    def log(self, name: str) -> bool:
        """Whether the axis `name` is sampled in log x."""
        r = getattr(self, name)
        return self.method == "loguniform" if r.log is None else r.log

    def check(self):
        """Every axis has lo < hi, a log axis lo > 0, and at least one axis is named (InputError otherwise)."""
        for name in self.axes:
            r, w = getattr(self, name), f"{HERE}.{name}"
            if self.method == "loguniform" and r.log is False:
                raise InputError(f"{w}.log", False, 'method "loguniform" samples every axis in log x')
            if not r.lo < r.hi:
                raise InputError(w + r.hi_at, r.hi_raw, f"must be greater than lo = {r.lo_raw!r}")
            if self.log(name) and r.lo <= 0:
                raise InputError(w + r.lo_at, r.lo_raw, "must be > 0 for log sampling")
        if not self.axes:
            raise InputError(HERE, _show({k: getattr(self, k) for k in self.keys}), "names no parameter to sample")


_Parameters = create_model(
    "Parameters", __base__=Table,
    **{n: (Param(n), _dflt(SPECS[n].default)) for n in SPECS},
    grid=(GridTable, _opt("axes of a Cartesian grid (the first axis varies slowest)")),
    table=(ColumnsTable, _opt("explicit columns of equal length, one row per point")),
    random=(RandomTable, _opt("random samples (uniform, loguniform or Latin hypercube)")))


class ParametersTable(_Parameters):
    """Base values of the parameters; the sub-tables grid, table and random say how members vary."""

    VARYING: ClassVar[tuple] = ("grid", "table", "random")

    @property
    def base(self) -> dict:
        """{name: value} of the base values written, in file order."""
        return {n: getattr(self, n) for n in self.keys if n not in self.VARYING}

    def check(self):
        """No parameter given twice across the base values, grid, table and random parts."""
        base, used = self.base, {}
        for part in self.VARYING:
            t = getattr(self, part)
            for name in [] if t is None else (t.axes if part == "random" else t.keys):
                if name in base:
                    raise InputError(f"{HERE}.{part}", name, f"given both as a base value ({HERE}.{name}) and as "
                                     "a varying axis; give it once")
                if name in used:
                    raise InputError(f"{HERE}.{part}", name, f"varies already in {HERE}.{used[name]}; give every "
                                     "axis once")
                used[name] = part


class ModelTable(Table):
    """The model: geometry, boundary, cells, effects and drive."""

    geometry: Structural("geometry") = _dflt("planar", "planar layer or axisymmetric disk", validate_default=True)
    boundary: Structural("boundary") = _opt("default: periodic for a planar layer, wall for a radial one")
    cells: Structural("cells") = _dflt(128, "cells per layer", validate_default=True)
    effects: Structural("effects") = _dflt("all", '"all", "none" or a list of the optional effects',
                                           validate_default=True)
    drive: Structural("drive") = _dflt("ball", '"ball": inelastic-ball attractor at each member\'s Gamma; '
                                       '"delta": a kick v0 once per period (no contact)', validate_default=True)
    ball_seed: Int(0, 2**31 - 1) = _dflt(0, "seed of the ball attractor search")


class NumericsTable(Table):
    """How the members are integrated and batched."""

    precision: Structural("precision") = _dflt(Numerics.precision, validate_default=True)
    safety: Float(0.0, 1.0, lo_open=True) = _dflt(Numerics.safety, "dt = safety x the stability limit")
    device: Device = _dflt(Numerics.device, '"cpu", "cuda" or "cuda:N" (the command line may override)')
    periods_per_launch: Int(1, 100_000) = _dflt(Numerics.periods_per_launch, "drive periods per kernel launch")
    batch_size: Int(1, 100_000) = _dflt(Numerics.batch_size, "members per batch (results do not depend on it)")
    threads: Int(0, 1024) = _dflt(Numerics.threads, "ensembles advancing at once (0: one per CPU core on cpu, "
                                  "1 on cuda)")
    kernel: Choice(KERNELS) = _dflt(Numerics.kernel, "the kernel form (auto: chunked on CUDA where its "
                                                   "cells per lane fit, else tiled where its tiles fit, else loop)")
    time_order: TimeOrder = _dflt(Numerics.time_order, "the time scheme: " + ", ".join(
        f"{k} {t.name}" for k, t in TABLEAUS.items()))


_Initial = create_model(
    "Initial", __base__=Table,
    kind=(Structural("ic_kind"), _dflt("flat", '"flat", "oscillon" or "state" (a stored state)', validate_default=True)),
    file=(Str, _opt('kind = "state": a vibsand output (relative to the scene\'s folder) or a built-in state name')),
    member=(Int(0), _opt('kind = "state": the member whose final state starts every member')),
    select=(Choice(VERDICTS + ("nearest",)), _opt('kind = "state": the first member with this verdict, or "nearest": '
                                                  "each member starts from the file's state nearest its own "
                                                  "parameters (a branch or fold file: its stable points)")),
    **{n: (Param(n), _dflt(SPECS[n].default)) for n in IC_PARAMS})


class InitialTable(_Initial):
    """The initial condition of every member; ic_* and noise are base values of those parameters."""

    STATE_KEYS: ClassVar[tuple] = ("file", "member", "select")


class SeedsTable(Table):
    """The noise seeds: member i gets base + i (mode "member"), or repeat j gets base + j at every point."""

    base: Int(0, MAX_SEED - 1) = _dflt(SeedSpec.base)
    repeats: Int(1, MAX_MEMBERS) = _dflt(SeedSpec.repeats, "copies of every parameter point")
    mode: Choice(("member", "repeat")) = _dflt(SeedSpec.mode)


class RecordTable(Table):
    """What is stored besides the once-per-period observables."""

    strobe_phase: Float(0.0, 1.0, hi_open=True) = _dflt(Record.strobe_phase, "phase of the samples, fraction "
                                                        "of a period")
    snapshots: Bool = _dflt(Record.snapshots, "store full h, v snapshots")
    snapshot_every: Int(1, MAX_PERIODS) = _dflt(Record.snapshot_every, "... every this many periods")
    final_state: Bool = _dflt(Record.final_state, "store the final h, v")


class VerdictTable(Table):
    """Thresholds of the verdict of each member (vibsand.scan.verdict)."""

    last: Int(LAST_MIN, 10**7) = _dflt(Thresholds.last, "periods at the end of the run the verdict looks at")
    flat_amp: Float(0.0, lo_open=True) = _dflt(Thresholds.flat_amp)
    excite_threshold: Float(0.0, lo_open=True) = _dflt(Thresholds.excite_threshold)
    extent_fraction: Float(0.0, 1.0, lo_open=True) = _dflt(Thresholds.extent_fraction)
    period2_ratio: Float(0.0, 1.0, lo_open=True) = _dflt(Thresholds.period2_ratio)
    d1_min: Float(0.0) = _dflt(Thresholds.d1_min)
    steady_tol: Float(0.0, lo_open=True) = _dflt(Thresholds.steady_tol)
    localized_amp: Float(0.0) = _opt("default: 2 sqrt(2) excite_threshold")


class RampTable(Table):
    """A Gamma ramp up (and down) in levels, each held a dwell of periods (vibsand.scan.ramp)."""

    mode: Choice(("steps", "continuous")) = _dflt("steps")
    gamma_min: Float(0.0, 8.0) = Field(description="the first level")
    gamma_max: Float(0.0, 8.0) = Field(description="the top level")
    step: Float(0.0, lo_open=True) = _opt('mode = "steps": Gamma spacing of the levels (or levels)')
    levels: Int(2, RAMP_MAX_LEVELS) = _opt('mode = "steps": the number of levels (or step)')
    dwell: Int(1, 10**7) = _opt('mode = "steps": periods held at each level')
    rate: Float(0.0, lo_open=True) = _opt('mode = "continuous": dGamma per drive period')
    update_every: Int(1, 10**6) = _dflt(5, 'mode = "continuous": periods between level updates')
    down: Bool = _dflt(True, "come back down after the top level")
    reinject_noise: Bool = _dflt(True, "add the seeded initial noise again at every level after the first")


def _tolerance(where: str, t):
    if isinstance(t, dict):
        return {k: get_float(f"{where}.{k}", x, 0.0, None, lo_open=True) for k, x in t.items()}
    return get_float(where, t, 0.0, None, lo_open=True)


def _names(where: str, p) -> tuple:
    if not isinstance(p, list) or not p:
        raise InputError(where, _show(p), "must be a non-empty list of grid axis names")
    return tuple(get_str(f"{where}[{k}]", n) for k, n in enumerate(p))


def _region(where: str, r):
    if isinstance(r, str):
        if r != "any":
            raise InputError(where, r, 'must be "any" or a list of verdicts: ' + ", ".join(VERDICTS))
        return None
    if isinstance(r, list) and r:
        for k, x in enumerate(r):
            if x not in VERDICTS:
                raise InputError(f"{where}[{k}]", _show(x), "unknown verdict; known: " + ", ".join(VERDICTS))
        region = tuple(v for v in VERDICTS if v in r)
        if len(region) == len(VERDICTS):
            raise InputError(where, r, "names every verdict: the region would have no boundary")
        return region
    raise InputError(where, _show(r), 'must be "any" or a non-empty list of verdicts')


_POSITIVE = _num_schema("number", 0.0, lo_open=True)


class RefineTable(Table):
    """Adaptive refinement of a grid map around the boundaries between verdicts (vibsand.scan.refine)."""

    parameters: _type(lambda x: _names(HERE, x), {"type": "array", "items": {"type": "string"}, "minItems": 1}) \
        = _opt("the grid axes to refine (default: every numeric axis with >= 2 values)")
    tolerance: _type(lambda x: _tolerance(HERE, x),
                     {"anyOf": [_POSITIVE, {"type": "object", "additionalProperties": _POSITIVE}]}) \
        = Field(description="the boundary resolution, a number or {axis = number}")
    rounds: Int(1, 4 * REFINE_MAX_LEVELS) = _dflt(REFINE_ROUNDS, "at most this many rounds after the first map")
    region: _type(lambda x: _region(HERE, x),
                  {"anyOf": [{"const": "any"}, {"type": "array", "items": {"enum": list(VERDICTS)}, "minItems": 1}]}) \
        = _dflt("any", '"any" verdict change, or the verdicts of the region whose boundary is refined',
                validate_default=True)
    max_members: Int(1, MAX_MEMBERS) = _dflt(REFINE_MAX_MEMBERS, "the most members the refined scene may have")


class SceneTable(Table):
    """A vibsand scene: what to simulate (docs/scenes.md)."""

    name: Name = _opt("default: the file stem; the default output is <name>.h5")
    description: Str = _dflt("")
    model: ModelTable = Field(default_factory=ModelTable)
    numerics: NumericsTable = Field(default_factory=NumericsTable)
    initial: InitialTable = Field(default_factory=InitialTable)
    parameters: ParametersTable = Field(default_factory=ParametersTable)
    seeds: SeedsTable = Field(default_factory=SeedsTable)
    ramp: RampTable = _opt("a Gamma ramp (sets gamma and the run length)")
    periods: Int(1, MAX_PERIODS) = _opt("run length in drive periods (required unless [ramp] sets it)")
    record: RecordTable = Field(default_factory=RecordTable)
    verdict: VerdictTable = Field(default_factory=VerdictTable)
    refine: RefineTable = _opt("adaptive refinement of the [parameters.grid] map")


# --------------------------------------------------------------------------- validation
def _path(where: str, loc) -> str:
    s = where
    for p in loc:
        s = f"{s}[{p}]" if isinstance(p, int) else (f"{s}.{p}" if s else str(p))
    return s


def _field(model, loc):
    """The pydantic FieldInfo at `loc` below `model` (None if there is none)."""
    info = None
    for p in loc:
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or p not in model.model_fields:
            return None
        info = model.model_fields[p]
        model = info.annotation
    return info


def validate(model, data, where: str = ""):
    """`model` validated from the parsed table `data` at the dotted field `where`; the first failure
    becomes an InputError naming its field, the value and what is allowed."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        path = _path(where, err["loc"])
        cause = err.get("ctx", {}).get("error")
        if isinstance(cause, InputError):
            field = cause.field.replace(HERE, path)
            if not path:  # the top level: its keys have no table in front
                field = field.lstrip(".") or "scene"
            raise InputError(field, cause.value, cause.allowed.replace(HERE, path)) from None
        if err["type"] == "missing":
            info = _field(model, err["loc"])
            doc = info.description if info is not None else None
            raise InputError(path, None, "missing" + (f": {doc}" if doc else "")) from None
        raise InputError(path or "scene", _show(err.get("input")), err["msg"]) from None  # pragma: no cover


# --------------------------------------------------------------------------- the JSON Schema
SCHEMA_DRAFT = "http://json-schema.org/draft-07/schema#"


def _strip_titles(node):
    if isinstance(node, dict):
        props = node.get("properties")
        if isinstance(props, dict):
            for p in props.values():
                if isinstance(p, dict):
                    p.pop("title", None)
        for v in node.values():
            _strip_titles(v)
    elif isinstance(node, list):
        for v in node:
            _strip_titles(v)


def scene_json_schema() -> dict:
    """The JSON Schema (draft-07) of a scene TOML, for editors (taplo / Even Better TOML)."""
    s = SceneTable.model_json_schema(ref_template="#/definitions/{model}")
    s["definitions"] = s.pop("$defs")
    _strip_titles(s)
    s["title"] = "vibsand scene"
    return {"$schema": SCHEMA_DRAFT, **s}


def schema_text() -> str:
    """The JSON Schema as the file vibsand/scene.schema.json holds it."""
    return json.dumps(scene_json_schema(), indent=2) + "\n"
