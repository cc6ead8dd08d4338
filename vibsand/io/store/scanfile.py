"""Reading a vibsand file by name: :class:`ScanFile` (the figures, the runner, refinement, ``vibsand verify``),
and whole-file reads for plots and tests (:func:`read_members`, :func:`read_datasets`, :func:`differing_datasets`).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io import digest
from vibsand.io.outpath import check_input
from vibsand.io.store.layout import FORMAT, dec, file_format, mask_effects, require_complete

__all__ = ["ScanFile", "read_members", "read_datasets", "differing_arrays", "differing_datasets"]


def _text_attribute(name: str, doc: str) -> property:
    """A read-only property of ScanFile: the root attribute `name` as text ("" where the file has none)."""

    def get(self) -> str:
        v = self.f.attrs.get(name, "")
        return dec(v) if isinstance(v, (bytes, str)) else v

    return property(get, doc=doc)


class ScanFile:
    """A vibsand file read by name (the figures, the runner, refinement, ``vibsand verify``): every path
    and attribute name these readers use is spelled here, in the package that writes them (vibsand.io.store,
    docs/hdf5.md).
    Works on run outputs and on the files of states of `vibsand shoot` / `vibsand continue`."""

    def __init__(self, f):
        self.f = f

    @classmethod
    def open(cls, path, *, field: str = "file", formats=(FORMAT,), wrong: str | None = None,
             complete: bool = True) -> ScanFile:
        """Open `path` read-only; InputError naming `field` unless it is an HDF5 file of one of `formats`
        (`wrong`: the message for another format)."""
        import h5py

        p = Path(path)
        check_input(p, field)   # a FIFO or a device: refused before HDF5 opens (and blocks on) it
        try:
            f = h5py.File(p, "r")
        except (OSError, ValueError) as e:
            raise InputError(field, str(path), f"is not a readable HDF5 file ({e})") from None
        if file_format(f) not in formats:
            f.close()
            raise InputError(field, str(path), wrong if wrong is not None else
                             "is not a vibsand output (no format = 'vibsand-scan' attribute)"
                             if formats == (FORMAT,) else "is not a file of " + ", ".join(f"'{x}'" for x in formats))
        try:
            if complete:     # a reader of a file's own datasets alone (a branch overlay) passes False
                require_complete(f, field, path)
        except InputError:
            f.close()
            raise
        return cls(f)

    def close(self) -> None:
        """Close the file."""
        self.f.close()

    def stable_points(self):
        """(n_members,) bool of a branch or fold file's ``stable``; None where the file has none."""
        n = self.n_members
        if "stable" not in self.f or self.f["stable"].shape != (n,):
            return None
        return np.asarray(self.f["stable"][()], dtype=bool)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- root attributes
    @property
    def format(self) -> str:
        """The file's format attribute ("vibsand-scan", a states, branch or fold format)."""
        return file_format(self.f)

    scene_name = _text_attribute("scene_name", "The name of the scene the file was run from.")
    scene_text = _text_attribute("scene_text", "The scene's TOML text as run.")
    scene_origin = _text_attribute("scene_origin", 'Where the scene came from ("builtin:NAME" or its path).')
    device = _text_attribute("device", "The device the file's first session ran on.")

    @property
    def n_members(self) -> int:
        """The number of members."""
        return digest.n_members(self.f)

    @property
    def complete(self) -> bool:
        """True once every member is done and the file was finalised."""
        return bool(self.f.attrs["complete"])

    @property
    def refine_round(self) -> int:
        """The refinement round the file has reached (0 without [refine])."""
        return int(self.f.attrs.get("refine_round", 0))

    @property
    def refine(self):
        """The ``refine`` attribute as a dict; None for a scene without [refine]."""
        return json.loads(self.f.attrs["refine"] or "{}") if "refine" in self.f.attrs else None

    @property
    def verdict_names(self) -> list:
        """The verdict names, by verdict code."""
        return [dec(x) for x in self.f.attrs.get("verdict_names", [])]

    @property
    def obs_names(self) -> list:
        """The names of the observable columns of ``obs``."""
        return [dec(x) for x in self.f.attrs["obs_names"]]

    @property
    def varying(self) -> list:
        """The parameters that vary between members."""
        return [dec(v) for v in self.f.attrs.get("varying", [])]

    @property
    def thresholds(self) -> dict:
        """The verdict thresholds the file's verdicts were drawn with."""
        return json.loads(self.f.attrs["thresholds"])

    @property
    def sessions(self) -> list:
        """The sessions that wrote the file, oldest first (device, host, command, times, ...)."""
        return json.loads(self.f.attrs.get("sessions", "[]"))

    # -- members
    def _m(self, name, i=None):
        ds = self.f["members"][name]
        return ds[...] if i is None else ds[i]

    def _s(self, name, i):
        return dec(self.f["members"][name][i])

    @property
    def rows(self) -> int:
        """Rows of the member arrays (n_members, or more in the middle of a refinement round)."""
        return int(self.f["members/verdict"].shape[0])

    def verdicts(self, i=None):
        """The verdict codes (M,), or member i's."""
        return self._m("verdict", i)

    def done(self) -> np.ndarray:
        """Which members are done (M,) bool."""
        return self._m("done").astype(bool)

    def points(self):
        """Each member's parameter point index (M,)."""
        return self._m("point")

    def repeats(self):
        """Each member's repeat (seed) index at its point (M,)."""
        return self._m("repeat")

    def rounds(self):
        """The refinement round each member was added in (M,)."""
        return self._m("round")

    def seed(self, i) -> int:
        """Member i's seed."""
        return int(self._m("seed", i))

    def cells(self, i) -> int:
        """Member i's cell count."""
        return int(self._m("cells", i))

    def effects(self, i) -> tuple:
        """The effects member i ran with (names)."""
        return mask_effects(int(self._m("effects", i)))

    def geometry(self, i) -> str:
        """Member i's geometry ("planar" or "radial")."""
        return self._s("geometry", i)

    def boundary(self, i) -> str:
        """Member i's boundary ("periodic" or "wall")."""
        return self._s("boundary", i)

    def drive(self, i) -> str:
        """Member i's drive ("ball" or "delta")."""
        return self._s("drive", i)

    def precision(self, i) -> str:
        """Member i's precision ("float32" or "float64")."""
        return self._s("precision", i)

    def ic_kinds(self) -> list:
        """Each member's initial-condition kind (M,)."""
        return [dec(k) for k in self._m("ic_kind")]

    def params_group(self):
        """The group of the parameter datasets (one per parameter of vibsand.sim.params.SPECS, by its name)."""
        return self.f["members/params"]

    def metrics_group(self):
        """The group of the verdict metrics (by metric name)."""
        return self.f["members/metrics"]

    def param_names(self) -> list:
        """The names of the stored parameters."""
        return list(self.f["members/params"])

    def has_param(self, name) -> bool:
        """Whether the file stores the parameter `name`."""
        return name in self.f["members/params"]

    def param(self, name, i=None):
        """Parameter `name` of every member (M,), or of member i."""
        ds = self.f["members/params"][name]
        return ds[...] if i is None else ds[i]

    def param_unit(self, name) -> str:
        """The unit of parameter `name` ("1" where none is stored)."""
        ds = self.f["members/params"].get(name)
        return "1" if ds is None else dec(ds.attrs.get("unit", "1"))

    def has_metric(self, name) -> bool:
        """Whether the file stores the verdict metric `name`."""
        return name in self.f["members/metrics"]

    def metric(self, name):
        """Verdict metric `name` of every member (M,)."""
        return self.f["members/metrics"][name][...]

    # -- observables, snapshots, final state, ramp
    def obs(self, col=None, i=None):
        """obs (M, P, NOBS), or one member's (i), or one column by name (col)."""
        ds = self.f["obs"]
        sel = (slice(None) if i is None else i, slice(None))
        if col is not None:
            return ds[sel + (self.obs_names.index(col),)]
        return ds[sel]

    @property
    def has_snapshots(self) -> bool:
        """Whether the file holds snapshots of h."""
        return "snapshots" in self.f

    def snapshot_h(self, i):
        """Member i's snapshots of h (S, N)."""
        return self.f["snapshots/h"][i]

    def snapshot_periods(self):
        """The periods the snapshots were taken at (S,)."""
        return self.f["snapshots/periods"][...]

    @property
    def has_final(self) -> bool:
        """Whether the file holds the members' final states."""
        return "final" in self.f and "h" in self.f["final"]

    def final_h(self, i=None):
        """The final h of every member (M, N), or of member i (N,)."""
        return self.f["final/h"][()] if i is None else self.f["final/h"][i]

    def final_v(self, i):
        """Member i's final v (N,)."""
        return self.f["final/v"][i]

    def final_t(self, i) -> float:
        """Member i's final time."""
        return float(self.f["final/t"][i])

    def state_dtype(self, snapshots: bool):
        """The stored dtype of h in the snapshots (True) or the final state."""
        return self.f["snapshots/h" if snapshots else "final/h"].dtype

    @property
    def has_ramp(self) -> bool:
        """Whether the file holds a Gamma ramp's results."""
        return "ramp" in self.f

    def ramp(self, name):
        """A ramp dataset: ``gamma``, ``direction``, ``level_start``, ``amp``, ``flat``, ``onset``, ``decay``."""
        if name not in _RAMP_DATASETS:
            raise KeyError(f"ramp/{name} is not a ramp dataset ({', '.join(_RAMP_DATASETS)})")
        return self.f["ramp"][name][...]


_RAMP_DATASETS = ("gamma", "direction", "level_start", "amp", "flat", "onset", "decay")


def read_members(path) -> dict:
    """A small dict view of a finished file's member table (for plots and tests)."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["members"]
        out = {k: g[k][...] for k in g if isinstance(g[k], h5py.Dataset)}
        out["params"] = {k: g["params"][k][...] for k in g["params"]}
        out["metrics"] = {k: g["metrics"][k][...] for k in g["metrics"]}
    return out


def read_datasets(path) -> dict:
    """Every dataset of an HDF5 file as {path inside the file: numpy array}."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[...]) if isinstance(obj, h5py.Dataset) else None)
    return out


def differing_datasets(a, b) -> list:
    """The datasets in which two files differ, compared bit for bit (NaN padding included);
    a dataset present in one file only counts as differing. Empty: the files hold the same data."""
    return differing_arrays(read_datasets(a), read_datasets(b))


def differing_arrays(da: dict, db: dict) -> list:
    """The names whose arrays differ between two name -> array dicts in any byte, dtype or shape, and the names
    only one of them has (sorted: those first, then the differing ones). Empty: the same arrays."""
    bad = sorted(set(da) ^ set(db))
    for k in sorted(set(da) & set(db)):
        x, y = da[k], db[k]
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            bad.append(k)
    return bad
