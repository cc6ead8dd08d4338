"""Adaptive refinement of a map (scene table ``[refine]``): new members where verdicts change.

A refined scene starts from its ``[parameters.grid]`` (round 0) and then, in rounds, places
new parameter points only in the cells of the grid whose points disagree, until every
disagreeing cell is as small as the tolerance asks. All members, of every round, land in the
same HDF5 file (``members/round`` says which round added a member; docs/hdf5.md).

    [refine]
    parameters = ["gamma", "omega"]          # grid axes to refine (default: every numeric grid
                                             # axis with >= 2 values)
    tolerance = { gamma = 0.01, omega = 0.02 }  # or one number for every axis, in the
                                             # parameter's units: the largest cell edge that
                                             # may still contain a verdict change
    rounds = 10                              # at most this many rounds after round 0
    region = "any"                           # or a list of verdicts, e.g. ["oscillon",
                                             # "several"]: refine only the boundary of that
                                             # existence region
    max_members = 100000                     # stop before a round would exceed this total

**The lattice.** Refined axis a has grid values g_0 < ... < g_{n-1} (or decreasing) and
needs R_a = ceil(log2(max gap / tolerance_a)) halvings (at most ``rounds``). A point is an
integer coordinate k_a in [0, (n - 1) 2^R_a]: k_a = i 2^R_a is grid value g_i, and between
grid values the value is interpolated linearly (geometrically for a ``log = true`` range) at
u = k_a / 2^R_a. Non-refined varying coordinates (other grid axes, table rows, random
samples) form the point's *context*; cells never mix contexts.

**The label of a point** is the majority verdict of its members (seed repeats; a tie goes to
the lower verdict code), or with ``region`` whether the majority is in the region.

**A round.** The leaves are cells [lo, lo + s] of the lattice; round 0's are the grid's
cells (level 0, s_a = 2^R_a). A leaf is *mixed* when the known points in its closed box
(corners, and points on its faces added by a finer neighbour) do not all have the same label.
Round r splits every mixed leaf of level l < R = max R_a into halves along every axis with
R_a > l and adds the sub-cells' corners that are not known yet. The new points of round r
are therefore a function of the labels of rounds < r only: a resumed run replays the rounds
from the file's verdicts and gets the same points. The refinement ends when no mixed leaf can
be split (resolved: every verdict change lies in a cell whose edges are at most the
tolerance), or after ``rounds`` rounds, or when ``max_members`` would be exceeded.

A uniform grid with the same resolution everywhere has prod_a ((n_a - 1) 2^R_a + 1) points
per context (:meth:`Lattice.uniform_points`); the file's ``refine`` attribute records both
counts.

What refinement cannot see: a verdict island that lies inside one round-0 cell without
touching its corners, or a boundary that enters and leaves a cell through the same edge
between two points. The round-0 grid sets the smallest feature that is found at all.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from vibsand.errors import InputError
from vibsand.io.store import ScanFile
from vibsand.scan.schema import REFINE_MAX_LEVELS as MAX_LEVELS
from vibsand.scan.schema import RefineTable, validate
from vibsand.scan.space import STRUCTURAL, Members
from vibsand.scan.verdict import VERDICTS

__all__ = ["RefineSpec", "Lattice", "Refiner", "point_labels", "plan_round", "replay", "crossings", "mixed_leaves",
           "new_members", "MAX_LEVELS"]


@dataclass(frozen=True)
class RefineSpec:
    parameters: tuple   # refined grid axes, in grid order
    tolerance: tuple    # per refined axis, in the parameter's units
    rounds: int         # at most this many rounds after round 0
    region: tuple | None  # verdict names of the region, None: any verdict change
    max_members: int
    log: tuple = ()     # per refined axis: interpolate geometrically (a log = true grid range)

    @classmethod
    def from_dict(cls, d, space, raw_grid: dict, where: str = "refine") -> RefineSpec:
        """The refinement of a ``[refine]`` table (validated here) over `space`'s grid."""
        return cls.from_table(validate(RefineTable, d, where), space, raw_grid, where)

    @classmethod
    def from_table(cls, t, space, raw_grid: dict, where: str = "refine") -> RefineSpec:
        """The refinement of a validated ``[refine]`` table (vibsand.scan.schema.RefineTable) over `space`'s grid."""
        grid = dict(space.grid)
        if not grid:
            raise InputError(where, "(no grid)", "refinement needs a [parameters.grid] to start from")
        numeric = [n for n, v in space.grid if n not in STRUCTURAL and len(v) >= 2]
        if t.given("parameters"):
            names = []
            for k, n in enumerate(t.parameters):
                w = f"{where}.parameters[{k}]"
                if n not in grid:
                    raise InputError(w, n, "not an axis of [parameters.grid]; grid axes: " + ", ".join(grid))
                if n in STRUCTURAL:
                    raise InputError(w, n, "a structural axis cannot be refined (no values between its values)")
                if len(grid[n]) < 2:
                    raise InputError(w, n, "the grid axis has one value: nothing to refine between")
                if n in names:
                    raise InputError(w, n, "listed twice")
                names.append(n)
        else:
            if not numeric:
                raise InputError(f"{where}.parameters", None, "missing, and no numeric grid axis has >= 2 values")
            names = numeric
        order = [n for n, _ in space.grid]
        names = sorted(names, key=order.index)
        for n in names:
            v = np.asarray(grid[n])
            dv = np.diff(v)
            if not ((dv > 0).all() or (dv < 0).all()):
                raise InputError(f"parameters.grid.{n}", list(grid[n]) if len(grid[n]) <= 8 else f"<{len(v)} values>",
                                 "a refined axis must be strictly increasing or decreasing")
        if isinstance(t.tolerance, dict):
            for k, x in t.tolerance.items():
                if k not in names:
                    raise InputError(f"{where}.tolerance.{k}", x, "unknown key; allowed: " + ", ".join(names))
            for n in names:
                if n not in t.tolerance:
                    raise InputError(f"{where}.tolerance.{n}", None, "missing (give a tolerance for every refined axis)")
            tol = tuple(t.tolerance[n] for n in names)
        else:
            tol = tuple(t.tolerance for _ in names)
        # a {start, stop, num, log = true} axis interpolates geometrically between its values
        log = tuple(bool(isinstance(raw_grid.get(n), dict) and raw_grid[n].get("log", False)) for n in names)
        return cls(parameters=tuple(names), tolerance=tol, rounds=t.rounds, region=t.region,
                   max_members=t.max_members, log=log)

    def as_dict(self) -> dict:
        """The refinement's settings as JSON-ready values."""
        return {"parameters": list(self.parameters), "tolerance": list(self.tolerance), "rounds": self.rounds,
                "region": "any" if self.region is None else list(self.region), "max_members": self.max_members}


class Lattice:
    """The integer lattice of a refined scene (see the module docstring)."""

    def __init__(self, spec: RefineSpec, space):
        self.spec = spec
        grid_names = [n for n, _ in space.grid]
        self.shape = tuple(len(v) for _, v in space.grid)
        self.axes = tuple(grid_names.index(n) for n in spec.parameters)
        self.values = tuple(np.asarray(dict(space.grid)[n], dtype=np.float64) for n in spec.parameters)
        self.log = tuple(spec.log) if spec.log else (False,) * len(spec.parameters)
        self.rest = space.n_table * space.n_random
        levels = []
        for v, tol in zip(self.values, spec.tolerance):
            gap = float(np.max(np.abs(np.diff(v))))
            need = 0 if gap <= tol else int(math.ceil(math.log2(gap / tol) - 1e-12))
            levels.append(min(need, MAX_LEVELS, spec.rounds))
        self.levels = tuple(levels)       # R_a
        self.R = max(self.levels) if self.levels else 0
        self.d = len(self.axes)

    # -- coordinates -------------------------------------------------------------------
    def scale(self, a: int) -> int:
        """2^R_a: the lattice steps between two values of axis a's base grid."""
        return 1 << self.levels[a]

    def extent(self, a: int) -> int:
        """The largest coordinate of axis a: (n_a - 1) 2^R_a."""
        return (self.values[a].size - 1) * self.scale(a)

    def step(self, a: int, level: int) -> int:
        """Cell edge along axis a of a leaf of this level, in lattice units."""
        return 1 << (self.levels[a] - min(level, self.levels[a]))

    def value(self, a: int, k) -> np.ndarray:
        """Parameter values of coordinates k along refined axis a."""
        v = self.values[a]
        k = np.asarray(k, dtype=np.int64)
        s = self.scale(a)
        i = np.minimum(k // s, v.size - 2)
        t = (k - i * s) / s
        lo, hi = v[i], v[i + 1]
        if self.log[a]:
            return lo * (hi / lo) ** t
        return lo + t * (hi - lo)

    def spacing(self, a: int, level: int) -> float:
        """The largest gap in parameter units between neighbours at this level along axis a."""
        gap = float(np.max(np.abs(np.diff(self.values[a]))))
        return gap * self.step(a, level) / self.scale(a)

    def base_coords(self, point) -> tuple:
        """(context (P,), coords (P, d)) of round-0 point ids (vibsand.scan.space point order)."""
        point = np.asarray(point, dtype=np.int64)
        g, rest = np.divmod(point, self.rest)
        idx = list(np.unravel_index(g, self.shape)) if self.shape else []
        coords = np.stack([idx[ax] * self.scale(a) for a, ax in enumerate(self.axes)], axis=1) \
            if self.d else np.zeros((point.size, 0), dtype=np.int64)
        for ax in self.axes:
            idx[ax] = np.zeros_like(idx[ax])
        ctx = np.ravel_multi_index(idx, self.shape) * self.rest + rest if self.shape else rest
        return np.asarray(ctx, dtype=np.int64), coords.astype(np.int64)

    def uniform_points(self) -> int:
        """Points per context of a uniform grid at the finest resolution."""
        return int(np.prod([self.extent(a) + 1 for a in range(self.d)]))

    def base_cells(self) -> np.ndarray:
        """(C, d) lower corners of the round-0 cells of one context."""
        rngs = [np.arange(0, self.extent(a), self.scale(a)) for a in range(self.d)]
        mesh = np.meshgrid(*rngs, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1).astype(np.int64)


def point_labels(verdict, point_of_member, region=None):
    """(points (P,), labels (P,)) from member verdicts: majority per point (see the docstring)."""
    v = np.asarray(verdict, dtype=np.int64)
    p = np.asarray(point_of_member, dtype=np.int64)
    pts, inv = np.unique(p, return_inverse=True)
    if region is not None:
        inside = np.isin(v, [VERDICTS.index(n) for n in region]).astype(np.int64)
        ins = np.bincount(inv, weights=inside, minlength=pts.size)
        tot = np.bincount(inv, minlength=pts.size)
        return pts, (2 * ins > tot).astype(np.int64)  # a tie counts as outside
    nv = len(VERDICTS) + 1
    counts = np.zeros((pts.size, nv), dtype=np.int64)
    np.add.at(counts, (inv, np.clip(v, -1, nv - 2) + 1), 1)
    return pts, counts.argmax(axis=1) - 1


def _mixed(lo, hi, K, lab) -> np.ndarray:
    """For leaves [lo, hi] (L, d): do the points K (P, d) inside carry different labels?"""
    L = lo.shape[0]
    out = np.zeros(L, dtype=bool)
    if L == 0 or K.shape[0] == 0:
        return out
    lab = lab.astype(np.float64)
    chunk = max(1, int(4_000_000 // max(1, K.shape[0] * max(1, K.shape[1]))))
    for a in range(0, L, chunk):
        l, h = lo[a:a + chunk, None, :], hi[a:a + chunk, None, :]
        inside = ((K[None] >= l) & (K[None] <= h)).all(axis=2)
        mn = np.where(inside, lab[None], np.inf).min(axis=1)
        mx = np.where(inside, lab[None], -np.inf).max(axis=1)
        out[a:a + chunk] = np.isfinite(mn) & (mn != mx)
    return out


def _split(lat: Lattice, lo, level):
    """Children (lower corners, level + 1) of leaves `lo` at `level`, and all their corners."""
    halve = [lat.levels[a] > level for a in range(lat.d)]
    s_new = np.array([lat.step(a, level + 1) for a in range(lat.d)], dtype=np.int64)
    offs = [np.array([0, s_new[a]]) if halve[a] else np.array([0]) for a in range(lat.d)]
    om = np.stack([m.ravel() for m in np.meshgrid(*offs, indexing="ij")], axis=1)
    children = (lo[:, None, :] + om[None]).reshape(-1, lat.d)
    cor = [np.arange(3) * s_new[a] if halve[a] else np.array([0, s_new[a]]) for a in range(lat.d)]
    cm = np.stack([m.ravel() for m in np.meshgrid(*cor, indexing="ij")], axis=1)
    corners = (lo[:, None, :] + cm[None]).reshape(-1, lat.d)
    return children, corners


class _Leaves:
    """The leaf cells of every context: {context: {level: (C, d) lower corners}}."""

    def __init__(self, lat: Lattice, contexts):
        base = lat.base_cells()
        self.lat = lat
        self.cells = {int(c): {0: base.copy()} for c in np.unique(contexts)}


def replay(lat: Lattice, ctx, K, rnd, lab, upto: int):
    """The leaves after the rounds 1..upto-1 and the new points of round `upto`.

    ctx (P,), K (P, d), rnd (P,), lab (P,) describe every known point (its context, lattice
    coordinates, the round that added it and its label). Only points of rounds < r are used
    to plan round r. Returns (new_ctx (Q,), new_K (Q, d), leaves, mixed_left) where
    mixed_left counts mixed leaves that can still be split after planning round `upto`
    (0 and Q == 0: resolved).
    """
    ctx = np.asarray(ctx, dtype=np.int64)
    K = np.asarray(K, dtype=np.int64).reshape(ctx.size, lat.d)
    rnd = np.asarray(rnd, dtype=np.int64)
    lab = np.asarray(lab)
    leaves = _Leaves(lat, ctx[rnd == 0])
    new_c, new_k = [], []
    for r in range(1, upto + 1):
        known = rnd < r
        new_c, new_k = [], []
        for c, bylev in leaves.cells.items():
            sel = known & (ctx == c)
            Kc, lc = K[sel], lab[sel]
            have = {tuple(x) for x in Kc.tolist()}
            nxt = {}
            found = []
            for level, lo in sorted(bylev.items()):
                if lo.shape[0] == 0:
                    continue
                s = np.array([lat.step(a, level) for a in range(lat.d)], dtype=np.int64)
                mixed = _mixed(lo, lo + s, Kc, lc) if level < lat.R else np.zeros(lo.shape[0], dtype=bool)
                keep = lo[~mixed]
                nxt.setdefault(level, []).append(keep)
                if mixed.any():
                    children, corners = _split(lat, lo[mixed], level)
                    nxt.setdefault(level + 1, []).append(children)
                    found.append(corners)
            leaves.cells[c] = {lv: np.concatenate(v, axis=0) for lv, v in nxt.items()}
            if found:
                cand = np.unique(np.concatenate(found, axis=0), axis=0)
                fresh = np.array([tuple(x) not in have for x in cand.tolist()], dtype=bool)
                if fresh.any():
                    new_k.append(cand[fresh])
                    new_c.append(np.full(int(fresh.sum()), c, dtype=np.int64))
    if new_k:
        nc = np.concatenate(new_c)
        nk = np.concatenate(new_k, axis=0)
        order = np.lexsort(tuple(nk[:, a] for a in range(lat.d - 1, -1, -1)) + (nc,))
        nc, nk = nc[order], nk[order]
    else:
        nc, nk = np.zeros(0, dtype=np.int64), np.zeros((0, lat.d), dtype=np.int64)
    return nc, nk, leaves


def plan_round(lat: Lattice, ctx, K, rnd, lab, r: int):
    """The new points (context, coords) of round r, from the points of rounds < r."""
    nc, nk, _ = replay(lat, ctx, K, rnd, lab, r)
    return nc, nk


def mixed_leaves(lat: Lattice, leaves: _Leaves, ctx, K, lab) -> dict:
    """{level: count} of mixed leaves, judged with every known point."""
    ctx = np.asarray(ctx, dtype=np.int64)
    K = np.asarray(K, dtype=np.int64).reshape(ctx.size, lat.d)
    out = {}
    for c, bylev in leaves.cells.items():
        sel = ctx == c
        for level, lo in bylev.items():
            if lo.shape[0] == 0:
                continue
            s = np.array([lat.step(a, level) for a in range(lat.d)], dtype=np.int64)
            n = int(_mixed(lo, lo + s, K[sel], np.asarray(lab)[sel]).sum())
            if n:
                out[level] = out.get(level, 0) + n
    return out


def crossings(lat: Lattice, ctx, K, lab, axis: int):
    """Boundary estimates along refined axis `axis`: one row per label change between two
    neighbouring known points of a lattice line (other coordinates and context fixed).

    Returns {"context", "coords" (n, d) lattice coordinates of the line (the axis column is
    the lower point's), "value" (n,) the midpoint in parameter units, "half_gap" (n,) half the
    distance of the two points in parameter units, "labels" (n, 2)}.
    """
    ctx = np.asarray(ctx, dtype=np.int64)
    K = np.asarray(K, dtype=np.int64).reshape(ctx.size, lat.d)
    lab = np.asarray(lab)
    others = [a for a in range(lat.d) if a != axis]
    keys = np.column_stack([ctx] + [K[:, a] for a in others]) if others else ctx[:, None]
    order = np.lexsort((K[:, axis],) + tuple(keys[:, j] for j in range(keys.shape[1] - 1, -1, -1)))
    Ks, ks, ls = K[order], keys[order], lab[order]
    same_line = (ks[1:] == ks[:-1]).all(axis=1)
    change = same_line & (ls[1:] != ls[:-1])
    j = np.flatnonzero(change)
    a_lo = lat.value(axis, Ks[j, axis])
    a_hi = lat.value(axis, Ks[j + 1, axis])
    return {"context": ks[j, 0], "coords": Ks[j], "value": 0.5 * (a_lo + a_hi), "half_gap": 0.5 * np.abs(a_hi - a_lo),
            "labels": np.stack([ls[j], ls[j + 1]], axis=1)}


def summary_json(lat: Lattice, n_contexts: int, repeats: int, rounds: list, resolved: bool,
                 finished: bool = False) -> str:
    """The file's ``refine`` attribute: the spec, the lattice and the member counts."""
    spec = lat.spec.as_dict()
    spec.update({
        "levels": list(lat.levels),
        "final_spacing": [lat.spacing(a, lat.levels[a]) for a in range(lat.d)],
        "members_per_round": list(rounds),
        "members": int(sum(rounds)),
        "uniform_members": int(lat.uniform_points() * n_contexts * repeats),
        "resolved": bool(resolved),
        "finished": bool(finished),
    })
    return json.dumps(spec)


# --------------------------------------------------------------------------- members
def new_members(scene, lat: Lattice, nc, nk, first_point: int, first_member: int):
    """The Members of new points (contexts nc, coords nk): each a copy of its context's
    round-0 row with the refined axes set, ``seeds.repeats`` members per point."""
    mem = scene.members
    r = scene.seeds.repeats
    q = int(np.asarray(nc).size)
    tmpl = np.repeat(np.asarray(nc, dtype=np.int64) * r, r)  # the context's round-0 member (repeat 0)
    params = {k: v[tmpl].copy() for k, v in mem.params.items()}
    for a, name in enumerate(lat.spec.parameters):
        params[name] = np.repeat(lat.value(a, np.asarray(nk)[:, a]), r)
    structural = {k: mem.structural[k][tmpl].copy() for k in STRUCTURAL}
    repeat = np.tile(np.arange(r, dtype=np.int64), q)
    point = np.repeat(first_point + np.arange(q, dtype=np.int64), r)
    if scene.seeds.mode == "member":
        seeds = scene.seeds.base + first_member + np.arange(q * r, dtype=np.int64)
    else:
        seeds = scene.seeds.base + repeat
    if seeds.size and int(seeds.max()) >= 2**31:
        raise InputError("seeds.base", scene.seeds.base, "refinement would give seeds above 2^31 - 1")
    return Members(params=params, seeds=seeds, point=point, repeat=repeat, structural=structural,
                   varying=list(mem.varying))


def concat_members(a, b):
    """The members of `a` followed by those of `b`."""
    return Members(params={k: np.concatenate([a.params[k], b.params[k]]) for k in a.params},
                   seeds=np.concatenate([a.seeds, b.seeds]), point=np.concatenate([a.point, b.point]),
                   repeat=np.concatenate([a.repeat, b.repeat]),
                   structural={k: np.concatenate([a.structural[k], b.structural[k]]) for k in STRUCTURAL},
                   varying=list(a.varying))


class Refiner:
    """The refinement state of one output file: replays the file's rounds, plans the next.

    ``scene`` is the scene with ``members`` extended by every round in the file, so the
    runner (and any backend) computes refined members like any others.
    """

    def __init__(self, scene, store):
        import dataclasses

        self.base = scene
        self.spec = scene.refine
        self.lat = Lattice(scene.refine, scene.space)
        n_pts = scene.space.n_points
        self.ctx, self.K = self.lat.base_coords(np.arange(n_pts))
        self.rnd = np.zeros(n_pts, dtype=np.int64)
        self.members = scene.members
        self.per_round = [scene.members.size]
        keys = scene.members.group_keys()
        self.group_of = {}
        for k in keys:
            self.group_of.setdefault(k, len(self.group_of))
        self.resolved = False
        self.finished = False
        f = ScanFile(store.f)
        self.round = f.refine_round
        n_file = f.n_members
        verdict = f.verdicts()
        r_done = 0
        for r in range(1, self.round + 1):
            nc, nk, _ = replay(self.lat, self.ctx, self.K, self.rnd, self.labels(verdict), r)
            self._extend(nc, nk, r)
            r_done = r
        if self.members.size != n_file or r_done != self.round:
            raise InputError("output", str(store.path), "its refinement rounds do not replay from its verdicts "
                             "(another vibsand version?); pass --overwrite or choose another -o")
        for name in self.spec.parameters:
            if not np.array_equal(self.members.params[name], f.param(name)):
                raise InputError("output", str(store.path), f"refined {name} values differ from the replay of its "
                                 "rounds; pass --overwrite or choose another -o")
        self.scene = dataclasses.replace(scene, members=self.members)

    def labels(self, verdict) -> np.ndarray:
        """Label per point (point id order) from the member verdicts."""
        v = np.asarray(verdict)[: self.members.size]
        pts, lab = point_labels(v, self.members.point, self.spec.region)
        assert pts.size == self.ctx.size and (pts == np.arange(pts.size)).all()
        return lab

    def _extend(self, nc, nk, r):
        new = new_members(self.base, self.lat, nc, nk, first_point=self.ctx.size, first_member=self.members.size)
        self.ctx = np.concatenate([self.ctx, nc])
        self.K = np.concatenate([self.K, nk], axis=0)
        self.rnd = np.concatenate([self.rnd, np.full(nc.size, r, dtype=np.int64)])
        self.members = concat_members(self.members, new)
        while len(self.per_round) <= r:
            self.per_round.append(0)
        self.per_round[r] += new.size
        for k in new.group_keys():
            self.group_of.setdefault(k, len(self.group_of))
        return new

    def next_round(self, store) -> bool:
        """Plan and append the next round with new members (True), or finish (False)."""
        import dataclasses

        lab = self.labels(ScanFile(store.f).verdicts())
        while True:
            r = self.round + 1
            if r > self.spec.rounds:
                self.resolved = not self._splittable(r - 1, lab)
                break
            nc, nk, leaves = replay(self.lat, self.ctx, self.K, self.rnd, lab, r)
            if nk.shape[0] == 0:
                left = mixed_leaves(self.lat, leaves, self.ctx, self.K, lab)
                if not any(level < self.lat.R for level in left):
                    self.resolved = True
                    break
                self.round = r  # leaves split, but every new corner was known already
                store.set_refine(r, self.summary())
                continue
            if self.members.size + nc.size * self.base.seeds.repeats > self.spec.max_members:
                self.resolved = False
                break
            m0 = self.members.size
            new = self._extend(nc, nk, r)
            groups = np.array([self.group_of[k] for k in new.group_keys()], dtype=np.int32)
            self.round = r
            store.append_members(new, r, groups, self.summary(), m0)
            self.scene = dataclasses.replace(self.base, members=self.members)
            return True
        self.finished = True
        store.set_refine(self.round, self.summary())
        return False

    def _splittable(self, r, lab) -> bool:
        _, _, leaves = replay(self.lat, self.ctx, self.K, self.rnd, lab, r) if r > 0 else (None, None, _Leaves(
            self.lat, self.ctx[self.rnd == 0]))
        left = mixed_leaves(self.lat, leaves, self.ctx, self.K, lab)
        return any(level < self.lat.R for level in left)

    def summary(self) -> str:
        """The refinement so far as JSON text: members per round, the final spacing, resolved or not."""
        n_ctx = int(np.unique(self.ctx[self.rnd == 0]).size)
        return summary_json(self.lat, n_ctx, self.base.seeds.repeats, self.per_round, self.resolved, self.finished)

    def lines(self) -> list:
        """The lines `vibsand run` prints about the refinement."""
        d = json.loads(self.summary())
        sp = ", ".join(f"{n} {s:.4g}" for n, s in zip(d["parameters"], d["final_spacing"]))
        state = "resolved" if d["resolved"] else "NOT resolved (rounds or max_members reached)"
        return [f"refinement: {d['members']} members in {len(d['members_per_round'])} rounds "
                f"({' + '.join(str(x) for x in d['members_per_round'])}); a uniform grid of the same resolution "
                f"({sp}) needs {d['uniform_members']}; boundary {state}"]
