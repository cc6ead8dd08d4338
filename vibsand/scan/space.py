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

The tables are declared in :mod:`vibsand.scan.schema` (every value checked against
``vibsand.sim.params.SPECS``, the dotted field named in the error: ``parameters.grid.gamma[2]``);
this module turns a validated table into members.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vibsand.errors import InputError
from vibsand.scan.schema import MAX_MEMBERS, MAX_SEED, STRUCTURAL, ParametersTable, SeedSpec, SeedsTable, validate
from vibsand.sim.params import SPECS

__all__ = ["STRUCTURAL", "Space", "Members", "parse_space", "space_from", "parse_seeds", "seeds_from", "SeedSpec",
           "MAX_MEMBERS", "latin_hypercube", "build_members"]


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
        """The number of grid points (1 without a grid)."""
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    @property
    def n_table(self) -> int:
        """The number of table rows (1 without a table)."""
        return len(self.table[0][1]) if self.table else 1

    @property
    def n_random(self) -> int:
        """The number of random samples (1 without [parameters.random])."""
        return self.samples if self.random else 1

    @property
    def n_points(self) -> int:
        """The number of parameter points: grid x table x random."""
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


def parse_space(d, where: str = "parameters") -> tuple[dict, Space]:
    """Split a ``[parameters]`` table into (base values {name: float}, Space)."""
    return space_from(validate(ParametersTable, d, where), where)


def space_from(t: ParametersTable, where: str = "parameters") -> tuple[dict, Space]:
    """(base values {name: float}, Space) of a validated ``[parameters]`` table."""
    grid = [(n, getattr(t.grid, n)) for n in t.grid.keys] if t.grid is not None else []
    table = [(n, getattr(t.table, n)) for n in t.table.keys] if t.table is not None else []
    method, samples, seed, axes = None, 0, 0, []
    if t.random is not None:
        r = t.random
        method, samples, seed = r.method, r.samples, r.seed
        axes = [RandomAxis(n, getattr(r, n).lo, getattr(r, n).hi, r.log(n)) for n in r.axes]
    space = Space(grid=tuple(grid), table=tuple(table), method=method, samples=samples, seed=seed,
                  random=tuple(axes))
    if space.n_points > MAX_MEMBERS:
        raise InputError(where, f"{space.n_points} points", f"at most {MAX_MEMBERS} members per scene")
    return t.base, space


def parse_seeds(d, where: str = "seeds") -> SeedSpec:
    """The seeds of a ``[seeds]`` table (validated here)."""
    return seeds_from(validate(SeedsTable, d, where))


def seeds_from(t: SeedsTable) -> SeedSpec:
    """The seeds of a validated ``[seeds]`` table."""
    return SeedSpec(base=t.base, repeats=t.repeats, mode=t.mode)


# --------------------------------------------------------------------------- the members
@dataclass
class Members:
    """The members of a scene: one parameter row, seed and structural setting each.

    params      {name: (M,) float64} for every name in vibsand.sim.params.SPECS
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
        """The number of members M."""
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
    if s.size and int(s.max()) >= MAX_SEED:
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
