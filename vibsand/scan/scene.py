"""Scenes: a TOML file that says what to simulate, validated completely before any compute.

The schema (every key optional unless marked; docs/scenes.md has the full reference)::

    name = "my-scan"          # default: the file stem
    description = "..."
    periods = 200             # run length in drive periods (required unless [ramp] sets it)

    [model]
    geometry = "planar"       # "planar" | "radial"
    boundary = "periodic"     # "periodic" | "wall" (default: periodic planar, wall radial)
    cells = 128               # N cells per layer, 8 .. 2^20
    effects = "all"           # "all", "none" or a list of vibsand.sim.solver.EFFECT_NAMES
    drive = "ball"            # "ball" (inelastic-ball attractor) | "delta" (kick v0 per period)
    ball_seed = 0             # seed of the ball attractor search (chaotic drives)

    [parameters]              # base values of vibsand.sim.params.SPECS names (others: defaults)
    gamma = 2.5
    [parameters.grid] / [parameters.table] / [parameters.random]   # see vibsand.scan.space

    [seeds]                   # base = 0, repeats = 1, mode = "member" | "repeat"

    [initial]
    kind = "oscillon"         # "flat" | "oscillon" | "state"
    file = "run.h5"           # kind = "state": a vibsand output (relative to the scene's folder)
                              # or a built-in state name (vibsand.io.states), and either
    member = 0                # ... the member whose final state starts every member, or
    select = "oscillon"       # ... the first member with this verdict
    ic_amp = 1.0              # base values of ic_amp, ic_width, ic_depth, ic_center, noise
                              # (ordinary parameter columns: they may vary in the space instead)

    [record]
    strobe_phase = 0.0        # phase of the stroboscopic samples, fraction of a period [0, 1)
    snapshots = false         # store full h, v snapshots
    snapshot_every = 1        # ... every this many periods
    final_state = true        # store the final h, v

    [numerics]
    precision = "float32"     # "float32" | "float64"
    safety = 0.8              # time-step safety factor (0, 1]; default chosen in docs/accuracy.md
    device = "cpu"            # "cpu", "cuda" or "cuda:N" (the command line may override)
    periods_per_launch = 25   # drive periods per kernel launch
    batch_size = 256          # members per batch (a batch is written and marked done at once)
    threads = 0               # ensembles advancing concurrently (0: one per CPU core on cpu, 1 on cuda)
    kernel = "auto"           # "auto" | "loop" | "tiled"
    time_order = 2            # time scheme, one of vibsand.sim.tableau.TIME_ORDERS

    [verdict]                 # thresholds, see vibsand.scan.verdict.Thresholds
    [ramp]                    # Gamma ramp, see vibsand.scan.ramp.RampSpec
    [refine]                  # adaptive refinement of a grid map, see vibsand.scan.refine.RefineSpec

The tables, keys, types, defaults and ranges are declared once, in :mod:`vibsand.scan.schema`
(pydantic models that also give the JSON Schema ``vibsand/scene.schema.json``); this module
builds the scene objects from the validated tables and checks what ties tables together.
Errors are :class:`vibsand.errors.InputError` naming the dotted field
(``parameters.grid.gamma[2]``), the value and what is allowed.
"""
from __future__ import annotations

import dataclasses
import datetime
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.outpath import read_input
from vibsand.io.states import NEAREST, load_state, load_states
from vibsand.kernels.observe import NOBS
from vibsand.scan.ramp import RampSpec
from vibsand.scan.refine import RefineSpec
from vibsand.scan.schema import InitialTable, Numerics, Record, SceneTable, validate
from vibsand.scan.space import STRUCTURAL, Members, SeedSpec, Space, build_members, seeds_from, space_from
from vibsand.scan.values import check_name
from vibsand.scan.verdict import Thresholds
from vibsand.sim.metric import check_alpha
from vibsand.sim.params import IC_PARAMS, SPECS, ParamTable

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["Scene", "Record", "Numerics", "SceneTable", "load_scene", "parse_scene", "scene_from_dict", "builtin_names",
           "builtin_path", "resolve_source"]

SCENE_DIR = Path(__file__).resolve().parents[1] / "scenes"
#: the scene's JSON Schema, for editors (vibsand.scan.schema.schema_text(); `vibsand run --schema` prints it)
SCHEMA_FILE = Path(__file__).resolve().parents[1] / "scene.schema.json"
#: [initial] keys of kind = "state"
STATE_KEYS = InitialTable.STATE_KEYS
#: smallest omega of a scene member: below it the drive period 2 pi/omega, the kicks f/omega and the run's
#: times overflow float64 (SPECS allows any omega > 0; such a member ran "ok" with non-finite samples)
OMEGA_MIN = 1e-100


@dataclass(frozen=True)
class Scene:
    text: str
    name: str
    description: str
    origin: str
    periods: int
    model: dict
    base: dict
    space: Space
    seeds: SeedSpec
    record: Record
    numerics: Numerics
    verdict: Thresholds
    ramp: RampSpec | None
    members: Members
    refine: RefineSpec | None = None
    #: kind = "state": the stored state every such member starts from (vibsand.io.states.StoredState)
    state: object = None

    @property
    def size(self) -> int:
        """The number of members."""
        return self.members.size

    @property
    def n_snapshots(self) -> int:
        """The snapshots each member records (0 without [record] snapshots)."""
        return self.periods // self.record.snapshot_every if self.record.snapshots else 0

    @property
    def max_cells(self) -> int:
        """The largest cell count among the members."""
        return int(max(self.members.structural["cells"]))

    def output_bytes(self) -> int:
        """Rough size of the output before compression (observables, snapshots, final state)."""

        m, n = self.size, self.max_cells
        item = 8 if "float64" in set(self.members.structural["precision"]) else 4
        b = m * self.periods * NOBS * 8
        b += 2 * m * self.n_snapshots * n * item
        if self.record.final_state:
            b += 2 * m * n * item
        return int(b)


# --------------------------------------------------------------------------- sources
def builtin_names() -> list:
    """The names of the built-in scenes (vibsand/scenes/*.toml), sorted."""
    return sorted(p.stem for p in SCENE_DIR.glob("*.toml"))


def builtin_path(name: str) -> Path:
    """The TOML file of the built-in scene `name`."""
    return SCENE_DIR / f"{name}.toml"


def resolve_source(source: str | None) -> tuple[str, str, str]:
    """(text, origin, default name) of a built-in scene name or a path; None: ``default``."""
    if source is None:
        source = "default"
    p = Path(source)
    if source in builtin_names() and not (p.suffix == ".toml" and p.exists()):
        bp = builtin_path(source)
        return bp.read_text(encoding="utf-8"), f"builtin:{source}", source
    if not p.exists():
        raise InputError("scene", source, "no such file and no built-in scene of that name; built-in: "
                         + ", ".join(builtin_names()))
    if p.is_dir():
        raise InputError("scene", source, "is a directory, not a scene file")
    raw = read_input(p, "scene")   # a regular file of at most SCENE_MAX_BYTES: a FIFO, /dev/zero refused
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("scene", source, "is not UTF-8 text (a scene is a TOML file)") from None
    return text, str(p), p.stem


def load_scene(source: str | None = None) -> Scene:
    """A validated Scene from a built-in name or a TOML path (None: the default scene)."""
    text, origin, name = resolve_source(source)
    return parse_scene(text, name=name, origin=origin)


#: how deep tables and arrays may nest in a scene (the schema needs 4: [parameters.grid] = {x = [..]})
MAX_DEPTH = 16


def _depth(d) -> int:
    """The nesting depth of a parsed TOML value (a table or array counts one level), without recursion."""
    deepest, stack = 0, [(d, 1)]
    while stack:
        v, k = stack.pop()
        if isinstance(v, dict):
            vals = v.values()
        elif isinstance(v, list):
            vals = v
        else:
            continue
        deepest = max(deepest, k)
        if k <= MAX_DEPTH:
            stack.extend((x, k + 1) for x in vals)
    return deepest


def parse_scene(text: str, *, name: str = "scene", origin: str = "<text>") -> Scene:
    """A validated Scene from TOML text (`origin` names it in errors and resolves relative paths)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError("scene", origin, f"is not valid TOML: {e}") from None
    except RecursionError:
        raise InputError("scene", origin, f"nests tables or arrays too deeply (at most {MAX_DEPTH} levels)") from None
    if _depth(d) > MAX_DEPTH:
        raise InputError("scene", origin, f"nests tables or arrays more than {MAX_DEPTH} levels deep (at most "
                         f"{MAX_DEPTH} are read)")
    return scene_from_dict(d, text=text, name=name, origin=origin)


def scene_text(d: dict) -> str:
    """The TOML text of a scene table (what :func:`scene_from_dict` takes), for writing a generated scene to a
    file: ``tomllib.loads(scene_text(d)) == d`` for tables of str, int, float, bool, datetime, lists and tables.
    None values are left out (TOML has no null); tables become ``[a.b]`` sections, tables in lists inline ones."""
    return _toml_table(d, ())


def _toml_key(k) -> str:
    k = str(k)
    return k if k and all(c.isalnum() and c.isascii() or c in "_-" for c in k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)                       # ASCII with \\u escapes: a valid TOML basic string
    if isinstance(v, datetime.datetime):
        return v.isoformat()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _toml_table(d: dict, path: tuple) -> str:
    out = ["[" + ".".join(_toml_key(p) for p in path) + "]"] if path else []
    out += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d.items() if v is not None and not isinstance(v, dict)]
    out += [_toml_table(v, path + (k,)) for k, v in d.items() if isinstance(v, dict)]
    return "\n".join(out) + ("\n" if not path else "")


# --------------------------------------------------------------------------- validation
def _fields(cls, table) -> dict:
    return {f.name: getattr(table, f.name) for f in dataclasses.fields(cls)}


def scene_from_dict(d, *, text: str = "", name: str = "scene", origin: str = "<dict>") -> Scene:
    """Validate a parsed scene table; return a :class:`Scene` or raise InputError."""
    t = validate(SceneTable, d)          # every key, type and range (vibsand.scan.schema)
    name = t.name if t.given("name") else check_name("name", name)
    mdl = t.model
    model = {k: getattr(mdl, k) for k in ("geometry", "boundary", "cells", "effects", "drive", "ball_seed")}
    numerics = Numerics(**_fields(Numerics, t.numerics))

    # [initial] and [parameters]
    ini = t.initial
    ic_base = {k: getattr(ini, k) for k in IC_PARAMS if ini.given(k)}
    base, space = space_from(t.parameters, "parameters")
    for k in ic_base:
        if k in base or k in space.names:
            raise InputError(f"initial.{k}", d["initial"][k], "given twice: also in [parameters]; give it once")
    base.update(ic_base)
    seeds = seeds_from(t.seeds)

    # [ramp] and the run length
    ramp = RampSpec.from_table(t.ramp, "ramp") if t.ramp is not None else None
    if ramp is not None:
        if "gamma" in space.names:
            raise InputError("parameters.gamma", "(varying)", "a [ramp] scene sets Gamma itself; do not vary it")
        if "gamma" in base:
            raise InputError("parameters.gamma", base["gamma"], "a [ramp] scene sets Gamma itself (from ramp.gamma_min)")
        base["gamma"] = ramp.gamma_min
        if t.given("periods") and t.periods != ramp.periods:
            raise InputError("periods", t.periods, f"the ramp runs {ramp.n_levels} levels x {ramp.dwell} periods = "
                             f"{ramp.periods}; leave periods out or make it equal")
        periods = ramp.periods
    else:
        if not t.given("periods"):
            raise InputError("periods", None, "missing: the run length in drive periods")
        periods = t.periods

    record = Record(**_fields(Record, t.record))
    if record.snapshots and record.snapshot_every > periods:
        raise InputError("record.snapshot_every", record.snapshot_every, f"exceeds the run length ({periods} periods): no snapshot would be taken")

    # [verdict]
    verdict = Thresholds.from_table(t.verdict)
    if t.verdict.given("last"):
        if verdict.last > periods:
            raise InputError("verdict.last", verdict.last, f"exceeds the run length ({periods} periods)")
    else:
        verdict = dataclasses.replace(verdict, last=max(1, min(verdict.last, periods)))

    # the members, with every per-member cross check
    defaults = {
        "cells": model["cells"], "effects": model["effects"], "geometry": model["geometry"],
        "boundary": model["boundary"], "drive": model["drive"], "precision": numerics.precision,
        "ic_kind": ini.kind,
    }
    members = build_members(base, space, seeds, defaults)
    _cross_check(members, space, ramp)
    state = _initial_state(ini, members, space, origin)

    # [refine]
    refine = None
    if t.refine is not None:
        if ramp is not None:
            raise InputError("refine", "(with [ramp])", "a ramp scene has no verdict map to refine; drop one of them")
        raw_grid = d.get("parameters", {}).get("grid", {})
        refine = RefineSpec.from_table(t.refine, space, raw_grid, "refine")
    return Scene(text=text, name=name, description=t.description, origin=origin, periods=periods, model=model,
                 base=base, space=space, seeds=seeds, record=record, numerics=numerics, verdict=verdict,
                 ramp=ramp, members=members, refine=refine, state=state)


def _scene_dir(origin: str):
    """The folder a scene's relative paths start from: its file's (built-in: the scene folder)."""
    if origin.startswith("builtin:"):
        return SCENE_DIR
    if origin.startswith("<"):
        return None
    return Path(origin).parent


def _initial_state(ini: InitialTable, members: Members, space: Space, origin: str):
    """The stored state of kind = "state" members (None if there are none), loaded and cross-checked."""
    uses = [i for i, k in enumerate(members.structural["ic_kind"]) if k == "state"]
    if not uses:
        for k in STATE_KEYS:
            if ini.given(k):
                raise InputError(f"initial.{k}", getattr(ini, k), 'only with kind = "state" (an initial condition '
                                 "from a stored state)")
        return None
    if not ini.given("file"):
        raise InputError("initial.file", None, 'missing: kind = "state" needs a vibsand output or a built-in '
                         "state name to start from")
    file = ini.file
    if ini.given("member") and ini.given("select"):
        raise InputError("initial.select", ini.select, "give either initial.member or initial.select, not both")
    member, select = ini.member, ini.select
    if select == NEAREST:
        state = load_states(file, base_dir=_scene_dir(origin))
    else:
        state = load_state(file, member=member, select=select, base_dir=_scene_dir(origin))
    geo = members.structural["geometry"]
    for i in uses:
        if geo[i] != state.geometry:
            raise InputError(_where(members, space, "geometry", i), geo[i], f"member {i} starts from the "
                             f"{state.geometry} state {file} (member {state.member}): use geometry = "
                             f'"{state.geometry}"')
    return state


def _where(members: Members, space: Space, name: str, i: int) -> str:
    """The field a per-member structural value came from."""
    if name in dict(space.grid):
        return f"parameters.grid.{name}"
    if name in dict(space.table):
        return f"parameters.table.{name}"
    return {"cells": "model.cells", "effects": "model.effects", "geometry": "model.geometry",
            "boundary": "model.boundary", "drive": "model.drive", "precision": "numerics.precision",
            "ic_kind": "initial.kind"}[name]


def _param_field(space: Space, name: str) -> str:
    """The scene's dotted field that sets parameter `name`: a grid or table axis, a random range, or the base value."""
    where = next((f"parameters.{kind}.{name}" for kind, axes in (("grid", space.grid), ("table", space.table))
                  if name in dict(axes)), None)
    return where or (f"parameters.random.{name}" if any(a.name == name for a in space.random) else f"parameters.{name}")


def _cross_check(members: Members, space: Space, ramp) -> None:
    st = members.structural
    geo, bnd = st["geometry"], st["boundary"]
    for i in range(members.size):
        if bnd[i] is None:
            bnd[i] = "wall" if geo[i] == "radial" else "periodic"
    # check each distinct combination once (cheap for big grids)
    combos = {}
    for i, key in enumerate(zip(*[st[n] for n in STRUCTURAL])):
        combos.setdefault(key, i)
    for key, i in combos.items():
        s = dict(zip(STRUCTURAL, key))
        if s["geometry"] == "radial" and s["boundary"] == "periodic":
            raise InputError(_where(members, space, "boundary", i), "periodic",
                             f"member {i} is radial: a radial layer has an axis and an outer wall, use \"wall\"")
        if s["drive"] == "delta" and "contact" in s["effects"]:
            raise InputError(_where(members, space, "effects", i), "contact",
                             f"member {i} has drive = \"delta\", which has no contact phase; drop \"contact\" or use drive = \"ball\"")
        if ramp is not None and s["drive"] == "delta":
            raise InputError(_where(members, space, "drive", i), "delta",
                             "a Gamma ramp needs drive = \"ball\" (the delta drive kicks with v0 and ignores Gamma)")
    planar = np.array([g != "radial" for g in geo])
    # radial members' alpha set to 1 here, so that the member named is the scene's own index
    check_alpha(np.where(planar, members.params["alpha"], 1.0), "planar", _param_field(space, "alpha"))
    om = members.params["omega"]
    if (om < OMEGA_MIN).any():
        i = int(np.flatnonzero(om < OMEGA_MIN)[0])
        where = _param_field(space, "omega")
        raise InputError(where, float(om[i]), f"allowed range is [{OMEGA_MIN:g}, 100] in a scene (member {i}): "
                         "a smaller omega overflows the drive period 2 pi/omega")
    # the whole parameter table through the solver's own validation
    try:
        ParamTable({k: members.params[k] for k in SPECS})
    except InputError as e:  # pragma: no cover - every value was checked above
        raise InputError("parameters." + e.field, e.value, e.allowed) from None
