"""Stored states: the final state of one member of a vibsand output, as an initial condition.

``load_state(path, member=K)`` (or ``select="oscillon"``: the first member with that verdict)
reads a ``vibsand run`` output (docs/hdf5.md: ``/final``, ``/members``) and returns a
:class:`StoredState`: the member's final h and v (float64, unpadded), its time, parameters,
effect set, grid, drive, precision and verdict. A built-in state name (``builtin_state_names``,
package data under ``vibsand/builtin_states/``) stands for its shipped file, so that
``load_state("radial-oscillon")`` works without a file of one's own.

``remap(h, v, length=..., geometry=..., cells=...)`` carries a state to another grid:

* h conservatively: the cumulative mass F (planar: int h dx; radial: int h r dr, the kernels'
  own cell volumes r_i dr) is known at the old faces, interpolated at the new faces by a
  monotone cubic (PCHIP, in x planar and in s = r^2 / 2 radial, where the mass per unit s is
  h itself), and differenced: the new cells hold exactly the old mass (to round-off), h stays
  >= 0 (F is non-decreasing and PCHIP keeps it so), and a smooth profile stays smooth;
* v linearly at the new faces, from the old faces and the left end (v = 0 on the axis or at a
  wall; the periodic image of the last face otherwise); at a wall the last face stays 0.

The same grid returns the arrays unchanged, bit for bit. With ``length_to`` (a different
domain length) the state keeps its physical coordinates: it is cut at the new end, or padded
beyond the old end with the outermost cell's h and v = 0; mass is then kept on the overlap
only.

Errors are one-line :class:`vibsand.errors.InputError` naming the field (``initial.file``,
``initial.member``, ``initial.select``; the caller may name them otherwise with ``fields``).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.outpath import check_input
from vibsand.io.store import STATE_FORMATS as _STATE_FORMATS
from vibsand.io.store import ScanFile, file_format, require_complete
from vibsand.sim.metric import cell_volumes
from vibsand.sim.params import SPECS, ParamTable
from vibsand.sim.solver import Effects
from vibsand.vocabulary import VERDICTS

__all__ = ["StoredState", "StateSet", "load_state", "load_states", "remap", "builtin_state_names",
           "builtin_state_path", "STATE_DIR", "SELECTABLE", "NEAREST", "resolve", "phase_of"]

STATE_DIR = Path(__file__).resolve().parents[1] / "builtin_states"
#: verdicts ``select`` may ask for
SELECTABLE = VERDICTS
#: ``select`` for a whole file of states: each member starts from the one nearest its parameters
NEAREST = "nearest"
#: file formats with the member layout of a run's output (vibsand.io.orbit_io)
STATE_FORMATS = _STATE_FORMATS
_FIELDS = {"file": "initial.file", "member": "initial.member", "select": "initial.select"}


@dataclass(frozen=True)
class StoredState:
    """One member's final state, read from a vibsand output.

    params     {name: float} for every vibsand.sim.params.SPECS name (the member's row)
    effects    vibsand.sim.solver.Effects (effect set, geometry, boundary)
    cells      N of the member's grid; ``length`` its L (planar) or R (radial)
    h, v       (N,) float64: h at cell centres, v at faces (docs/hdf5.md), unpadded
    t          time of the state [tau]
    member     its index in the file; ``verdict`` its verdict ("not run" if none)
    source     the file it came from (``builtin:NAME`` for a built-in state)
    digest     sha256 of what an initial condition takes from it (h, v, t, params, grid,
               effects, drive, precision): a resume compares it
    """

    params: dict
    effects: object
    cells: int
    length: float
    drive: str
    precision: str
    h: np.ndarray
    v: np.ndarray
    t: float
    member: int
    verdict: str
    source: str
    digest: str = ""

    @property
    def geometry(self) -> str:
        """"planar" or "radial", the state's geometry."""
        return self.effects.geometry

    @property
    def phase(self) -> float:
        """The drive phase the state lies at, a fraction of a period in [0, 1): t omega / 2 pi modulo 1
        (a run's final state lies at its scene's ``record.strobe_phase``; a shoot, branch or fold file's at
        its orbit's strobe phase)."""
        return phase_of(self.t, self.params["omega"])

    @property
    def boundary(self) -> str:
        """"periodic" or "wall", the state's boundary."""
        return self.effects.boundary

    def table(self, m: int = 1, **columns):
        """A ParamTable of `m` rows of this state's parameters (`columns` override, e.g. gamma=[...])."""
        cols = {k: np.full(m, v) for k, v in self.params.items()}
        cols.update({k: np.broadcast_to(np.asarray(v, dtype=np.float64), (m,)).copy() for k, v in columns.items()})
        return ParamTable(cols)

    def remapped(self, cells: int, length: float | None = None):
        """(h, v) of this state on a grid of `cells` cells (and domain `length`), see :func:`remap`."""
        return remap(self.h, self.v, length=self.length, geometry=self.geometry, boundary=self.boundary,
                     cells=cells, length_to=length, alpha=self.params.get("alpha", 1.0))


@dataclass(frozen=True)
class StateSet:
    """Every state of a file of states, for ``select = "nearest"``: each member of a scene starts
    from the stored state whose parameters lie nearest its own.

    states   the stored states (StoredState), those of a branch or fold file's stable points where
             it has any (a branch's unstable part would only fall off it), else all of its members
    axes     the parameters the states differ in; ``scales`` their ranges over the states: the
             distance is measured in parameters divided by those ranges
    """

    states: tuple
    axes: tuple
    scales: tuple
    source: str

    @property
    def geometry(self) -> str:
        """The states' common geometry."""
        return self.states[0].geometry

    @property
    def member(self) -> str:
        """The member label a session records for a set: "nearest"."""
        return NEAREST

    @property
    def digest(self) -> str:
        """One SHA-256 digest over every state's own digest (a resume checks it)."""
        return hashlib.sha256("".join(s.digest for s in self.states).encode()).hexdigest()

    @property
    def v(self) -> np.ndarray:
        """The states' velocities, concatenated (for a digest or a check of all of them)."""
        return np.concatenate([s.v for s in self.states])

    def nearest(self, params: dict, m: int | None = None) -> np.ndarray:
        """The index of the nearest state for each of the M rows of `params` ({name: (M,) array} over ``axes``;
        `m` gives M where there are no axes, a file of one state or of states that differ in nothing)."""
        if not self.axes:
            return np.zeros(int(m if m is not None else len(next(iter(params.values())))), dtype=np.int64)
        P = np.array([[s.params[a] for a in self.axes] for s in self.states])           # (K, A)
        Q = np.column_stack([np.asarray(params[a], dtype=np.float64) for a in self.axes])  # (M, A)
        sc = np.asarray(self.scales)
        d = (((Q[:, None, :] - P[None, :, :]) / sc) ** 2).sum(-1)
        return np.argmin(d, axis=1)


def phase_of(t: float, omega: float) -> float:
    """The drive phase of the time t [tau] at the frequency omega, a fraction of a period in [0, 1), rounded to
    1e-9 (a stored time is (k + phase) 2 pi / omega up to round-off)."""
    return round(float(t) * float(omega) / (2.0 * np.pi) % 1.0, 9) % 1.0


def load_states(path, *, fields: dict | None = None, base_dir=None) -> StateSet:
    """Every usable member of the file of states `path` as a :class:`StateSet` (``select = "nearest"``)."""
    fl = {**_FIELDS, **(fields or {})}
    p, label = _resolve(path, fl["file"], base_dir)
    with ScanFile.open(p, field=fl["file"], formats=STATE_FORMATS) as f:
        n = f.n_members
        stable = f.stable_points()
    states = []
    for k in range(n):
        try:
            states.append(load_state(path, member=k, fields=fields, base_dir=base_dir))
        except InputError:
            continue            # a member not run, or without a usable state: not a candidate
    if stable is not None and stable[[s.member for s in states]].any():
        states = [s for s in states if stable[s.member]]
    if not states:
        raise InputError(fl["select"], NEAREST, f"{path} has no usable state")
    skip = {"noise", "ic_amp", "ic_width", "ic_seed"}
    axes, scales = [], []
    for name in SPECS:
        vals = np.array([s.params[name] for s in states])
        if name not in skip and np.ptp(vals) > 0:
            axes.append(name)
            scales.append(float(np.ptp(vals)))
    return StateSet(states=tuple(states), axes=tuple(axes), scales=tuple(scales), source=states[0].source)


# --------------------------------------------------------------------------- built-in states
def builtin_state_names() -> list:
    """The names of the built-in states (vibsand/builtin_states/*.h5), sorted."""
    return sorted(p.stem for p in STATE_DIR.glob("*.h5"))


def builtin_state_path(name: str) -> Path:
    """The path of the built-in state `name` (whether or not it exists)."""
    return STATE_DIR / f"{name}.h5"


def resolve(path, field: str = "file", base_dir=None) -> Path:
    """The file behind `path`, a vibsand file or a built-in state name (fold curves and branches too); InputError
    naming `field` where it is neither, a directory, or not a regular file."""
    return _resolve(path, field, base_dir)[0]


def _resolve(path, field: str, base_dir=None) -> tuple[Path, str]:
    """(file, source label) of a path or a built-in state name."""
    s = str(path)
    if not s:
        raise InputError(field, s, "must name a vibsand output (.h5) or a built-in state: "
                         + ", ".join(builtin_state_names()))
    p = Path(s).expanduser()
    if base_dir is not None and not p.is_absolute():
        p = Path(base_dir) / p
    if s in builtin_state_names() and not p.exists():
        return builtin_state_path(s), f"builtin:{s}"
    if not p.exists():
        raise InputError(field, s, "no such file and no built-in state of that name; built-in: "
                         + ", ".join(builtin_state_names()))
    if p.is_dir():
        raise InputError(field, s, "is a directory, not a vibsand output")
    check_input(p, field)   # a FIFO or a device: refused before HDF5 opens (and blocks on) it
    return p, str(p)


def load_state(path, *, member: int | None = None, select: str | None = None, fields: dict | None = None,
               base_dir=None) -> StoredState:
    """The final state of one member of the vibsand output `path` (or a built-in state name).

    Exactly one of `member` (an index) and `select` (a verdict name: the first member with it)
    may be given; neither means member 0. `base_dir` resolves a relative path (a scene's
    folder). `fields` renames the fields errors name ({"file", "member", "select"}).
    """
    import h5py

    fl = dict(_FIELDS, **(fields or {}))
    if member is not None and select is not None:
        raise InputError(fl["select"], select, f"give either {fl['member']} or {fl['select']}, not both")
    if select is not None and select not in SELECTABLE:
        raise InputError(fl["select"], select, "must be one of " + ", ".join(f'"{c}"' for c in SELECTABLE))
    if member is not None and (isinstance(member, bool) or not isinstance(member, (int, np.integer))):
        raise InputError(fl["member"], member, "must be an integer")
    p, source = _resolve(path, fl["file"], base_dir)
    try:
        f = h5py.File(p, "r")
    except (OSError, ValueError) as e:
        raise InputError(fl["file"], str(path), f"is not a readable HDF5 file ({e})") from None
    with f:
        if file_format(f) not in STATE_FORMATS:
            raise InputError(fl["file"], str(path), "is not a file of states (a vibsand run, shoot or branch output: "
                             "format " + ", ".join(f"'{x}'" for x in STATE_FORMATS) + ")")
        require_complete(f, fl["file"], path)
        f = ScanFile(f)
        if not f.has_final:
            raise InputError(fl["file"], str(path), "holds no final states (/final): it was run with "
                             "record.final_state = false")
        n = f.n_members
        names = f.verdict_names or list(SELECTABLE)
        vcode = f.verdicts()[:n]
        done = f.done()[:n]
        if select is not None:
            hits = np.flatnonzero(done & (vcode == names.index(select)))
            if not hits.size:
                counts = ", ".join(f"{nm} {int((vcode == k).sum())}" for k, nm in enumerate(names) if (vcode == k).any())
                raise InputError(fl["select"], select, f"no member of {path} has that verdict "
                                 f"({counts or 'no member has a verdict yet'})")
            k = int(hits[0])
        else:
            k = 0 if member is None else int(member)
            if not 0 <= k < n:
                raise InputError(fl["member"], k, f"allowed range is [0, {n - 1}] ({path} has {n} members)")
            if not done[k]:
                raise InputError(fl["member"], k, f"member {k} of {path} has not run yet (resume that run first)")
        cells = f.cells(k)
        geometry, boundary = f.geometry(k), f.boundary(k)
        effects = Effects.from_names(f.effects(k), geometry=geometry, boundary=boundary)
        params = {name: float(f.param(name, k)) for name in SPECS if f.has_param(name)}
        for name, spec in SPECS.items():  # a file from before a parameter existed: its default
            params.setdefault(name, spec.default)
        h = np.asarray(f.final_h(k)[:cells], dtype=np.float64)
        v = np.asarray(f.final_v(k)[:cells], dtype=np.float64)
        t = f.final_t(k)
        code = int(vcode[k])
        verdict = names[code] if 0 <= code < len(names) else "not run"
        drive, precision = f.drive(k), f.precision(k)
    if not (np.isfinite(h).all() and np.isfinite(v).all() and np.isfinite(t)) or (h < 0).any():
        raise InputError(fl["member"] if select is None else fl["select"], k if select is None else select,
                         f"member {k} of {path} has no usable final state (non-finite or negative h: "
                         f"verdict {verdict})")
    h.setflags(write=False)
    v.setflags(write=False)
    digest = _digest(h, v, t, params, cells, effects, drive, precision)
    return StoredState(params=params, effects=effects, cells=cells, length=params["length"], drive=drive,
                       precision=precision, h=h, v=v, t=t, member=k, verdict=verdict, source=source, digest=digest)


def _digest(h, v, t, params, cells, effects, drive, precision) -> str:
    d = hashlib.sha256()
    d.update(np.ascontiguousarray(h, dtype="<f8").tobytes())
    d.update(np.ascontiguousarray(v, dtype="<f8").tobytes())
    d.update(repr((float(t), sorted(params.items()), int(cells), effects.enabled, effects.geometry,
                   effects.boundary, drive, precision)).encode())
    return d.hexdigest()


# --------------------------------------------------------------------------- remapping
def _cell_weights(length: float, n: int, geometry: str, alpha: float = 1.0) -> np.ndarray:
    return cell_volumes(n, length / n, radial=geometry == "radial", alpha=alpha)  # as the kernels weigh the cells


def _coord(faces: np.ndarray, geometry: str, alpha: float = 1.0) -> np.ndarray:
    """The coordinate in which a cell's weight is its width: x (planar), s = r^(alpha+1) / (alpha+1)
    (radial; r^2 / 2 for the disk)."""
    if geometry != "radial":
        return faces
    if alpha == 1.0:
        return 0.5 * faces * faces
    return faces ** (alpha + 1.0) / (alpha + 1.0)


def remap(h, v, *, length: float, geometry: str, cells: int, length_to: float | None = None,
          boundary: str | None = None, alpha: float = 1.0):
    """(h, v) of a state on `cells` cells of a domain `length_to` (default: the same `length`).

    See the module docstring. `boundary` defaults to "wall" for radial, "periodic" for planar; alpha is
    a radial layer's metric exponent (the cell weights that conserve its mass).
    Returns float64 arrays; on the same grid the inputs themselves (unchanged, bit for bit).
    """
    from scipy.interpolate import PchipInterpolator

    h = np.asarray(h, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if h.ndim != 1 or v.shape != h.shape:
        raise InputError("state", h.shape, "h and v must be 1-D arrays of equal length")
    n0 = h.size
    cells = int(cells)
    if cells < 1:
        raise InputError("cells", cells, "must be >= 1")
    boundary = boundary or ("wall" if geometry == "radial" else "periodic")
    L0 = float(length)
    L1 = L0 if length_to is None else float(length_to)
    if cells == n0 and L1 == L0:
        return h, v
    # faces of the old grid, with the left end; the state padded to cover [0, L1]
    f0 = np.arange(n0 + 1) * (L0 / n0)
    hh, vv = h, v
    if L1 > L0:
        extra = int(np.ceil((L1 - L0) / (L0 / n0) - 1e-9))
        f0 = np.arange(n0 + extra + 1) * (L0 / n0)
        hh = np.concatenate([h, np.full(extra, h[-1])])
        vv = np.concatenate([v, np.zeros(extra)])
    w0 = _cell_weights(f0[-1], hh.size, geometry, alpha) if L1 > L0 else _cell_weights(L0, n0, geometry, alpha)
    F = np.concatenate([[0.0], np.cumsum(hh * w0)])
    c0 = _coord(f0, geometry, alpha)
    f1 = np.arange(cells + 1) * (L1 / cells)
    c1 = _coord(f1, geometry, alpha)
    G = PchipInterpolator(c0, F)(c1)
    G[0] = 0.0
    if L1 == L0:
        G[-1] = F[-1]  # the whole mass, exactly
    w1 = _cell_weights(L1, cells, geometry, alpha)
    h1 = np.maximum(np.diff(G), 0.0) / w1
    # v at faces: v_i sits at face i + 1; the left end is 0 (axis, wall) or the periodic image
    left = vv[n0 - 1] if (boundary == "periodic" and L1 == L0) else 0.0
    v1 = np.interp(f1[1:], f0, np.concatenate([[left], vv]))
    if boundary == "wall":
        v1[-1] = 0.0
    return h1, v1
