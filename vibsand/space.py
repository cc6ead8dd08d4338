"""Parameter spaces of a scene: which members a scan has, each with its parameter row and seed.

A scene's ``[parameters]`` table holds base values (scalars); its sub-tables say how the
members vary (scene docs: docs/scenes.md). The members are the Cartesian product, in this
order (the first factor varies slowest, seed repeats fastest):

    grid points  x  table rows  x  random samples  x  seed repeats

* ``[parameters.grid]``  axes of a Cartesian grid, each a list of values or
  ``{start, stop, num, log = false}`` (numpy linspace / geomspace); the first axis in the file
  varies slowest. Structural axes (``cells``, ``effects``, ``geometry``, ``boundary``,
  ``drive``, ``precision``, ``ic_kind``) are allowed here: members that differ in them are run
  in separate ensembles.
* ``[parameters.table]``  explicit columns of equal length, one row per point (structural
  columns allowed too).
* ``[parameters.random]`` ``method = "uniform" | "loguniform" | "lhs"``, ``samples = n``,
  ``seed = s`` and one range per sampled parameter, ``[lo, hi]`` or ``{lo, hi, log}``.
  ``uniform`` draws every coordinate independently; ``loguniform`` is ``uniform`` in log x
  for every axis; ``lhs`` (Latin hypercube) puts exactly one sample in each of the n equal
  strata of every axis (of log x where ``log = true``), each stratum at a uniform random
  position, strata paired by independent random permutations. numpy's PCG64 generator
  seeded with ``seed`` makes the sample set deterministic.
* ``[seeds]`` ``repeats = r`` copies of every point, ``base = b``; ``mode = "member"`` gives
  member i the noise seed b + i, ``mode = "repeat"`` gives repeat j the seed b + j at every
  point (common random numbers across the parameter points).

Every value is checked against ``vibsand.params.SPECS`` with the dotted field named in the
error (``parameters.grid.gamma[2]``), before any member is built.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, check_bounds
from .params import SPECS
from .vocabulary import EFFECT_NAMES

__all__ = [
    "STRUCTURAL", "EFFECT_NAMES", "Space", "Members", "parse_space", "parse_seeds", "SeedSpec",
    "check_keys", "get_int", "get_float", "get_bool", "get_choice", "get_str", "check_param",
    "check_structural", "MAX_MEMBERS", "latin_hypercube",
]

#: per-member settings that select a different kernel or ensemble: members differing in one are
#: grouped into separate ensembles by the runner
STRUCTURAL = ("cells", "effects", "geometry", "boundary", "drive", "precision", "ic_kind")
MAX_MEMBERS = 2_000_000
MAX_AXIS = 1_000_000
_MAX_SEED = 2**31


# --------------------------------------------------------------------------- typed getters
def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _show(x):
    """A short rendering of a bad value for an error message."""
    if isinstance(x, (dict, list)):
        s = repr(x)
        return s if len(s) <= 60 else s[:57] + "..."
    return x


def check_keys(where: str, d, allowed) -> dict:
    """`d` must be a table whose keys are all in `allowed`."""
    if not isinstance(d, dict):
        raise InputError(where or "scene", _show(d), "must be a table")
    for k in d:
        if k not in allowed:
            name = f"{where}.{k}" if where else str(k)
            raise InputError(name, _show(d[k]), "unknown key; allowed: " + ", ".join(allowed))
    return d


def get_int(where: str, x, lo: int | None = None, hi: int | None = None) -> int:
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
    return check_bounds(where, x, _to_float(where, x), lo, hi, lo_open=lo_open, hi_open=hi_open)


def get_bool(where: str, x) -> bool:
    if not isinstance(x, bool):
        raise InputError(where, _show(x), "must be true or false")
    return x


def get_str(where: str, x) -> str:
    if not isinstance(x, str):
        raise InputError(where, _show(x), "must be a string")
    return x


def get_choice(where: str, x, choices) -> str:
    if not isinstance(x, str) or x not in choices:
        raise InputError(where, _show(x), "must be one of " + ", ".join(f'"{c}"' for c in choices))
    return x


def check_param(where: str, name: str, x) -> float:
    """A value of parameter `name` (vibsand.params.SPECS), with the dotted field `where`."""
    spec = SPECS[name]
    xf = _to_float(where, x)
    a = np.array([xf])
    try:
        spec.check(a)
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


def check_structural(where: str, name: str, x):
    """Validate one structural value (a scene [model]/[numerics]/[initial] setting)."""
    if name == "cells":
        return get_int(where, x, 8, 1 << 20)
    if name == "effects":
        return _effects_value(where, x)
    if name == "geometry":
        return get_choice(where, x, ("planar", "radial"))
    if name == "boundary":
        return get_choice(where, x, ("periodic", "wall"))
    if name == "drive":
        return get_choice(where, x, ("ball", "delta"))
    if name == "precision":
        return get_choice(where, x, ("float32", "float64"))
    if name == "ic_kind":
        return get_choice(where, x, ("flat", "oscillon", "state"))
    raise KeyError(name)  # pragma: no cover


# --------------------------------------------------------------------------- the space
@dataclass(frozen=True)
class RandomAxis:
    name: str
    lo: float
    hi: float
    log: bool


@dataclass(frozen=True)
class Space:
    """A validated parameter space (see the module docstring)."""

    grid: tuple = ()          # ((name, values tuple), ...) in file order
    table: tuple = ()         # ((name, values tuple), ...), all the same length
    method: str | None = None  # random: uniform | loguniform | lhs
    samples: int = 0
    seed: int = 0
    random: tuple = ()        # (RandomAxis, ...)

    @property
    def names(self) -> list:
        """Names of the axes that vary, in file order."""
        return [n for n, _ in self.grid] + [n for n, _ in self.table] + [a.name for a in self.random]

    @property
    def n_grid(self) -> int:
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    @property
    def n_table(self) -> int:
        return len(self.table[0][1]) if self.table else 1

    @property
    def n_random(self) -> int:
        return self.samples if self.random else 1

    @property
    def n_points(self) -> int:
        return self.n_grid * self.n_table * self.n_random

    def unit_samples(self) -> np.ndarray:
        """(samples, d) points in the unit cube, deterministic given `seed`."""
        d = len(self.random)
        if d == 0:
            return np.zeros((1, 0))
        rng = np.random.default_rng(self.seed)
        n = self.samples
        if self.method in ("uniform", "loguniform"):
            return rng.random((n, d))
        return latin_hypercube(rng, n, d)

    def random_values(self) -> dict:
        """{name: (samples,) values} of the random part."""
        u = self.unit_samples()
        out = {}
        for j, ax in enumerate(self.random):
            if ax.log:
                lo, hi = math.log(ax.lo), math.log(ax.hi)
                x = np.exp(lo + u[:, j] * (hi - lo))
            else:
                x = ax.lo + u[:, j] * (ax.hi - ax.lo)
            out[ax.name] = np.clip(x, ax.lo, ax.hi)
        return out

    def points(self) -> dict:
        """{name: (n_points,) array} of every varying axis (structural ones as object arrays)."""
        ng, nt, nr = self.n_grid, self.n_table, self.n_random
        n = ng * nt * nr
        out = {}
        if self.grid:
            shape = [len(v) for _, v in self.grid]
            idx = np.unravel_index(np.arange(ng), shape)
            for (name, vals), ix in zip(self.grid, idx):
                col = _as_column(name, vals)[ix]
                out[name] = np.repeat(col, nt * nr)
        if self.table:
            for name, vals in self.table:
                col = _as_column(name, vals)
                out[name] = np.tile(np.repeat(col, nr), ng)
        if self.random:
            for name, vals in self.random_values().items():
                out[name] = np.tile(vals, ng * nt)
        for k in out:
            assert out[k].shape == (n,)
        return out


def _as_column(name: str, vals) -> np.ndarray:
    if name in STRUCTURAL:
        a = np.empty(len(vals), dtype=object)
        a[:] = list(vals)
        return a
    return np.asarray(vals, dtype=np.float64)


def _grid_axis(where: str, name: str, spec) -> tuple:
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
    if len(spec) > MAX_AXIS:
        raise InputError(where, f"<{len(spec)} values>", f"at most {MAX_AXIS} values")
    if name in STRUCTURAL:
        return tuple(check_structural(f"{where}[{k}]", name, x) for k, x in enumerate(spec))
    return tuple(check_param(f"{where}[{k}]", name, x) for k, x in enumerate(spec))


def _check_name(where: str, name: str, allow_structural: bool):
    if name in SPECS:
        return
    if name in STRUCTURAL:
        if allow_structural:
            return
        raise InputError(where, name, "a structural setting cannot be sampled at random; use a grid or a table")
    known = list(SPECS) + (list(STRUCTURAL) if allow_structural else [])
    raise InputError(where, name, "unknown parameter; known: " + ", ".join(known))


def parse_space(d: dict, where: str = "parameters") -> tuple[dict, Space]:
    """Split a ``[parameters]`` table into (base values {name: float}, Space)."""
    check_keys(where, d, tuple(SPECS) + ("grid", "table", "random"))
    base = {}
    for name, x in d.items():
        if name in ("grid", "table", "random"):
            continue
        base[name] = check_param(f"{where}.{name}", name, x)
    used = {}

    def claim(name, w):
        if name in base:
            raise InputError(w, name, f"given both as a base value ({where}.{name}) and as a varying axis; give it once")
        if name in used:
            raise InputError(w, name, f"varies already in {used[name]}; give every axis once")
        used[name] = w

    grid = []
    if "grid" in d:
        g = d["grid"]
        if not isinstance(g, dict):
            raise InputError(f"{where}.grid", _show(g), "must be a table of axes")
        for name, spec in g.items():
            w = f"{where}.grid.{name}"
            _check_name(w, name, True)
            claim(name, f"{where}.grid")
            grid.append((name, _grid_axis(w, name, spec)))
    table = []
    if "table" in d:
        t = d["table"]
        if not isinstance(t, dict):
            raise InputError(f"{where}.table", _show(t), "must be a table of equal-length columns")
        n_rows = None
        for name, col in t.items():
            w = f"{where}.table.{name}"
            _check_name(w, name, True)
            claim(name, f"{where}.table")
            if not isinstance(col, list) or not col:
                raise InputError(w, _show(col), "must be a non-empty list (one value per row)")
            if len(col) > MAX_AXIS:
                raise InputError(w, f"<{len(col)} values>", f"at most {MAX_AXIS} rows")
            if n_rows is None:
                n_rows = len(col)
            elif len(col) != n_rows:
                raise InputError(w, f"<{len(col)} values>", f"every table column needs the same number of rows ({n_rows})")
            if name in STRUCTURAL:
                vals = tuple(check_structural(f"{w}[{k}]", name, x) for k, x in enumerate(col))
            else:
                vals = tuple(check_param(f"{w}[{k}]", name, x) for k, x in enumerate(col))
            table.append((name, vals))
    method, samples, seed, axes = None, 0, 0, []
    if "random" in d:
        r = d["random"]
        w0 = f"{where}.random"
        if not isinstance(r, dict):
            raise InputError(w0, _show(r), "must be a table")
        for k in r:
            if k in ("method", "samples", "seed"):
                continue
            _check_name(f"{w0}.{k}", k, False)
        if "method" not in r:
            raise InputError(f"{w0}.method", None, 'missing: "uniform", "loguniform" or "lhs"')
        method = get_choice(f"{w0}.method", r["method"], ("uniform", "loguniform", "lhs"))
        if "samples" not in r:
            raise InputError(f"{w0}.samples", None, "missing: the number of samples")
        samples = get_int(f"{w0}.samples", r["samples"], 1, MAX_MEMBERS)
        seed = get_int(f"{w0}.seed", r.get("seed", 0), 0, 2**63 - 1)
        for name, spec in r.items():
            if name in ("method", "samples", "seed"):
                continue
            w = f"{w0}.{name}"
            claim(name, w0)
            log = method == "loguniform"
            if isinstance(spec, dict):
                check_keys(w, spec, ("lo", "hi", "log"))
                for k in ("lo", "hi"):
                    if k not in spec:
                        raise InputError(f"{w}.{k}", None, "missing (a range is [lo, hi] or {lo, hi, log})")
                lo_x, hi_x = spec["lo"], spec["hi"]
                wl, wh = f"{w}.lo", f"{w}.hi"
                if "log" in spec:
                    log = get_bool(f"{w}.log", spec["log"])
                    if method == "loguniform" and not log:
                        raise InputError(f"{w}.log", False, 'method "loguniform" samples every axis in log x')
            elif isinstance(spec, list) and len(spec) == 2:
                lo_x, hi_x = spec
                wl, wh = f"{w}[0]", f"{w}[1]"
            else:
                raise InputError(w, _show(spec), "must be a range [lo, hi] or {lo, hi, log}")
            lo = check_param(wl, name, lo_x)
            hi = check_param(wh, name, hi_x)
            if not lo < hi:
                raise InputError(wh, hi_x, f"must be greater than lo = {lo_x!r}")
            if log and lo <= 0:
                raise InputError(wl, lo_x, "must be > 0 for log sampling")
            axes.append(RandomAxis(name, lo, hi, log))
        if not axes:
            raise InputError(w0, _show(r), "names no parameter to sample")
    space = Space(grid=tuple(grid), table=tuple(table), method=method, samples=samples, seed=seed,
                  random=tuple(axes))
    if space.n_points > MAX_MEMBERS:
        raise InputError(where, f"{space.n_points} points", f"at most {MAX_MEMBERS} members per scene")
    return base, space


@dataclass(frozen=True)
class SeedSpec:
    base: int = 0
    repeats: int = 1
    mode: str = "member"


def parse_seeds(d, where: str = "seeds") -> SeedSpec:
    check_keys(where, d, ("base", "repeats", "mode"))
    return SeedSpec(
        base=get_int(f"{where}.base", d.get("base", 0), 0, _MAX_SEED - 1),
        repeats=get_int(f"{where}.repeats", d.get("repeats", 1), 1, MAX_MEMBERS),
        mode=get_choice(f"{where}.mode", d.get("mode", "member"), ("member", "repeat")),
    )


# --------------------------------------------------------------------------- the members
@dataclass
class Members:
    """The members of a scene: one parameter row, seed and structural setting each.

    params      {name: (M,) float64} for every name in vibsand.params.SPECS
    seeds       (M,) int64 noise seeds
    point       (M,) int64 parameter point (members that differ only in the seed share it)
    repeat      (M,) int64 seed repeat index
    structural  {name: (M,) object array} for every name in STRUCTURAL
    varying     names of the axes that vary, in scene order
    """

    params: dict
    seeds: np.ndarray
    point: np.ndarray
    repeat: np.ndarray
    structural: dict
    varying: list = field(default_factory=list)

    @property
    def size(self) -> int:
        return int(self.seeds.size)

    def group_keys(self) -> list:
        """One hashable key per member; members with equal keys share one ensemble."""
        cols = [self.structural[n] for n in STRUCTURAL]
        return list(zip(*cols))


def build_members(base: dict, space: Space, seeds: SeedSpec, structural: dict) -> Members:
    """Expand a space into members. `base` {name: float}; `structural` {name: default value}."""
    n_pts = space.n_points
    r = seeds.repeats
    m = n_pts * r
    if m > MAX_MEMBERS:
        raise InputError("seeds.repeats", r, f"{n_pts} points x {r} repeats exceeds {MAX_MEMBERS} members")
    pts = space.points() if space.names else {}
    params = {}
    for name, spec in SPECS.items():
        if name in pts:
            params[name] = np.repeat(pts[name].astype(np.float64), r)
        else:
            params[name] = np.full(m, base.get(name, spec.default), dtype=np.float64)
    st = {}
    for name in STRUCTURAL:
        if name in pts:
            st[name] = np.repeat(pts[name], r)
        else:
            a = np.empty(m, dtype=object)
            a[:] = [structural[name]] * m
            st[name] = a
    point = np.repeat(np.arange(n_pts, dtype=np.int64), r)
    repeat = np.tile(np.arange(r, dtype=np.int64), n_pts)
    if seeds.mode == "member":
        s = seeds.base + np.arange(m, dtype=np.int64)
    else:
        s = seeds.base + repeat
    if s.size and int(s.max()) >= _MAX_SEED:
        raise InputError("seeds.base", seeds.base, f"seeds base + {int(s.max()) - seeds.base} exceed 2^31 - 1")
    return Members(params=params, seeds=s, point=point, repeat=repeat, structural=st, varying=space.names)


def latin_hypercube(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    """(n, d) points in [0, 1)^d, one in each stratum [k/n, (k+1)/n) of every axis, at a uniform
    random position in it; the axes' strata paired by independent permutations. Draws, per
    axis in turn, one permutation then n uniforms from `rng` (``method = "lhs"`` uses it)."""
    u = np.empty((n, d))
    for j in range(d):
        perm = rng.permutation(n)
        u[:, j] = (perm + rng.random(n)) / n
    return u
