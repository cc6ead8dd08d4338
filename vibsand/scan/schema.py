"""The scene schema, declared once: every table, key, type, default and allowed range of a scene.

Each table of a scene TOML (docs/scenes.md) is a pydantic model below, each key a field whose
type is one of the value types of :mod:`vibsand.scan.fieldtypes` (``Int(lo, hi)``, ``Float(...)``,
``Choice(...)``, ``Param(name)``, ...). A value type carries both its check (:mod:`vibsand.scan.values`),
which raises :class:`vibsand.errors.InputError` with the project's wording ("allowed range is [0, 8]"), and
its JSON Schema. :func:`validate` (:mod:`vibsand.scan.validation`) runs a model on a parsed table and turns
the first failure into one InputError naming the dotted field (``parameters.grid.gamma[2]``), the value and
what is allowed; :func:`scene_json_schema` is the JSON Schema of a whole scene, shipped as
``vibsand/scene.schema.json`` for editors and printed by ``vibsand run --schema``.

The names come from where they are defined: effect, IC-kind, geometry, boundary, drive,
precision and device spellings from :mod:`vibsand.vocabulary`, time orders from
:mod:`vibsand.sim.tableau`, parameter names and ranges from :data:`vibsand.sim.params.SPECS`, verdict
names and thresholds from :mod:`vibsand.scan.verdict`. What depends on several keys at once (a
parameter given twice, the members of a space, a ramp's levels, a refinement's axes) is checked
by the code that builds the scene objects (:mod:`vibsand.scan.space`, :mod:`vibsand.scan.scene`,
:mod:`vibsand.scan.ramp`, :mod:`vibsand.scan.refine`), still as InputErrors naming their field.

This module holds the scene objects, the tables and the JSON Schema; the checks of one value are imported from
:mod:`vibsand.scan.values`, where they are defined, and :func:`validate` stays importable from here.
"""
import json
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
from pydantic import Field, create_model

from vibsand.errors import InputError
from vibsand.scan.fieldtypes import (
    HERE,
    MAX_AXIS,
    Bool,
    Choice,
    Column,
    Device,
    Float,
    GridAxis,
    Int,
    Name,
    Param,
    RandomRange,
    Str,
    Structural,
    TimeOrder,
    _dflt,
    _num_schema,
    _opt,
    _type,
)
from vibsand.scan.validation import Table, validate
from vibsand.scan.values import _show, get_float, get_str
from vibsand.sim.params import IC_PARAMS, SPECS
from vibsand.sim.tableau import TABLEAUS
from vibsand.vocabulary import EFFECT_NAMES as EFFECT_NAMES  # the one definition, read here (tests/test_vocabulary.py)
from vibsand.vocabulary import KERNEL_CHOICES, STRUCTURAL, VERDICTS

__all__ = [
    "STRUCTURAL", "MAX_MEMBERS", "MAX_AXIS", "MAX_SEED", "MAX_PERIODS", "Record", "Numerics", "SeedSpec",
    "SceneTable", "ParametersTable", "RampTable", "RefineTable", "VerdictTable", "SeedsTable", "validate",
    "scene_json_schema", "schema_text", "Thresholds", "LAST_MIN",
]

MAX_MEMBERS = 2_000_000
MAX_SEED = 2**31
MAX_PERIODS = 10**8
KERNELS = KERNEL_CHOICES
#: the fewest strobe samples a verdict is drawn from (verdict.last)
LAST_MIN = 4
#: the most levels of a Gamma ramp (vibsand.scan.ramp)
RAMP_MAX_LEVELS = 100_000
#: the most halvings of one grid gap in a refinement (2^30 lattice steps; vibsand.scan.refine)
REFINE_MAX_LEVELS = 30
REFINE_ROUNDS = 10
REFINE_MAX_MEMBERS = 100_000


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


# --------------------------------------------------------------------------- the tables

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
