"""The HDF5 output of a run: created whole at the start, filled batch by batch, resumable.

The layout is documented in docs/hdf5.md. How the file stays usable when the process dies:

* it is created complete (every dataset at full size) in a temporary file that is renamed
  into place, so a file at the output path is always a whole vibsand file;
* big per-member arrays (observables, snapshots, final state) are chunked one member per
  chunk and compressed: each chunk is written once, when its member's batch ends;
* small per-member arrays (status, verdict, done, ...) are contiguous and overwritten in
  place;
* the metadata cache does not evict, so metadata reaches the disk only at a flush; after
  every batch the data is flushed and fsync'ed, then the batch's ``done`` flags are set and
  flushed and fsync'ed again. A member is marked done only after its data is durable;
* HDF5 that runs out of disk space in the middle of a write or flush leaves a file that no
  longer opens (measured: "addr overflow" on open, docs/reliability.md), so every write that can
  grow the file first checks that the device has room for it plus ``RESERVE_BYTES``, and stops
  with a :class:`StoreError` before writing anything otherwise.
"""
from __future__ import annotations

import datetime as _dt
import errno as _errno
import json
import os
import platform
from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.digest import DIGEST, DONE, LAYOUT, digest_datasets, digests, layout_digest, seal
from vibsand.io.errors import StoreError, errno_of, reason
from vibsand.kernels.observe import NOBS, OBS_NAMES
from vibsand.vocabulary import EFFECT_NAMES, STATUS_NAMES

__all__ = ["Store", "StoreError", "FORMAT", "FORMAT_VERSION", "open_output", "read_members", "effect_mask",
           "mask_effects", "in_use", "read_datasets", "differing_datasets", "label", "open_xarray", "x_coordinate",
           "DONE", "DIGEST", "LAYOUT", "digest_datasets", "layout_digest", "seal"]

#: the old private name of vibsand.io.errors.reason (vibsand.scan.runner and vibsand.cli.verify import it)
_reason = reason

FORMAT = "vibsand-scan"
FORMAT_VERSION = 3  # 2: members/round; a [refine] scene's member axis grows. 3: members/digest, Fletcher-32
_STR = "S16"
_GZIP = dict(compression="gzip", compression_opts=4, shuffle=True, fletcher32=True)
#: free space kept beyond what a write adds (HDF5 metadata, chunk index, session records)
RESERVE_BYTES = 1 << 20
#: the same under a file-size limit (ulimit -f), where the growth of the file itself is measured
FSIZE_RESERVE_BYTES = 64 << 10
#: what a write adds beyond its compressed chunks (chunk-index nodes, attributes, the finish's labels and session
#: record: 2.4 KB measured at the finish of a 24-member run), where the room left is tight
FSIZE_TIGHT_BYTES = 16 << 10
#: the datasets a batch's results go to (write_batch)
_RESULT_DATASETS = {"obs": "obs", "snap_h": "snapshots/h", "snap_v": "snapshots/v", "final_h": "final/h",
                    "final_v": "final/v"}
#: errno values that mean "the device cannot take the data", not "the path is wrong"
_FULL = {_errno.ENOSPC, _errno.EDQUOT, _errno.EFBIG, _errno.EIO}


#: the other vibsand files with the member layout: `vibsand shoot` and `vibsand continue` (vibsand.io.orbit_io)
STATES_FORMAT = "vibsand-states"
BRANCH_FORMAT = "vibsand-branch"
FOLD_FORMAT = "vibsand-fold"
#: every format whose members a state can be loaded from (vibsand.io.states)
STATE_FORMATS = (FORMAT, STATES_FORMAT, BRANCH_FORMAT, FOLD_FORMAT)


def file_format(f) -> str:
    """The ``format`` attribute of an open file ("" where it has none)."""
    return _dec(f.attrs.get("format", ""))


#: what every file of states holds (docs/hdf5.md); the run output adds _SCAN_REQUIRED, the others /final
_REQUIRED = ("members", "members/params", "members/done", "members/verdict", "members/status", "members/cells",
             "members/effects", "members/geometry", "members/boundary", "members/drive", "members/precision",
             "members/seed")
_SCAN_REQUIRED = ("members/steps", "members/point", "members/repeat", "members/group", "obs", "periods")
_FINAL_REQUIRED = ("final/h", "final/v", "final/t")


def missing_objects(f) -> list:
    """The paths (``/members/params``, ``@n_members`` for a root attribute) that a vibsand file of f's format
    must hold and f lacks; [] for a complete file or a format this does not know."""
    fmt = file_format(f)
    if fmt not in STATE_FORMATS:
        return []
    need = list(_REQUIRED)
    if fmt == FORMAT:
        need += _SCAN_REQUIRED
        if int(f.attrs.get("format_version", 0)) >= 3:
            need.append(DIGEST)
        if "final" in f:
            need += _FINAL_REQUIRED
    else:
        need += _FINAL_REQUIRED
    out = [f"@{a}" for a in ("n_members",) if a not in f.attrs]
    for name in need:
        try:
            ok = name in f
        except Exception:  # noqa: BLE001 - a damaged link reads as missing
            ok = False
        if not ok:
            out.append("/" + name)
    return out


def require_complete(f, field: str, path) -> None:
    """InputError naming what is missing unless `f` holds everything its format needs."""
    miss = missing_objects(f)
    if miss:
        raise InputError(field, str(path), "is not a complete vibsand file: missing " + ", ".join(miss[:6])
                         + (f" and {len(miss) - 6} more" if len(miss) > 6 else ""))


class ScanFile:
    """A vibsand file read by name (the figures, the runner, refinement, ``vibsand verify``): every path
    and attribute name these readers use is spelled here, in the module that writes them (docs/hdf5.md).
    Works on run outputs and on the files of states of `vibsand shoot` / `vibsand continue`."""

    def __init__(self, f):
        self.f = f

    @classmethod
    def open(cls, path, *, field: str = "file", formats=(FORMAT,), wrong: str | None = None,
             complete: bool = True) -> ScanFile:
        """Open `path` read-only; InputError naming `field` unless it is an HDF5 file of one of `formats`
        (`wrong`: the message for another format)."""
        import h5py

        from vibsand.io.outpath import check_input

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

    def _attr(self, name, default=None):
        v = self.f.attrs.get(name, default)
        return _dec(v) if isinstance(v, (bytes, str)) else v

    @property
    def scene_name(self) -> str:
        """The name of the scene the file was run from."""
        return self._attr("scene_name", "")

    @property
    def scene_text(self) -> str:
        """The scene's TOML text as run."""
        return self._attr("scene_text", "")

    @property
    def scene_origin(self) -> str:
        """Where the scene came from ("builtin:NAME" or its path)."""
        return self._attr("scene_origin", "")

    @property
    def device(self) -> str:
        """The device the file's first session ran on."""
        return self._attr("device", "")

    @property
    def n_members(self) -> int:
        """The number of members."""
        return int(self.f.attrs["n_members"]) if "n_members" in self.f.attrs else self.rows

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
        return [_dec(x) for x in self.f.attrs.get("verdict_names", [])]

    @property
    def obs_names(self) -> list:
        """The names of the observable columns of ``obs``."""
        return [_dec(x) for x in self.f.attrs["obs_names"]]

    @property
    def varying(self) -> list:
        """The parameters that vary between members."""
        return [_dec(v) for v in self.f.attrs.get("varying", [])]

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
        return _dec(self.f["members"][name][i])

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
        return [_dec(k) for k in self._m("ic_kind")]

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
        return "1" if ds is None else _dec(ds.attrs.get("unit", "1"))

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


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def effect_mask(effects) -> int:
    """The effect names as the store's bit mask (bit k: EFFECT_NAMES[k])."""
    return int(sum(1 << k for k, n in enumerate(EFFECT_NAMES) if n in effects))


def mask_effects(mask: int) -> tuple:
    """The effect names of a bit mask (the inverse of :func:`effect_mask`)."""
    return tuple(n for k, n in enumerate(EFFECT_NAMES) if int(mask) >> k & 1)


def _versions() -> dict:
    import h5py

    from vibsand._version import __version__
    from vibsand.sim.machine import versions

    warp_v = versions(("warp-lang",)).get("warp-lang", "unknown")

    return {
        "vibsand_version": __version__,
        "warp_version": warp_v,
        "numpy_version": np.__version__,
        "h5py_version": h5py.__version__,
        "hdf5_version": h5py.version.hdf5_version,
        "python_version": platform.python_version(),
        "platform": platform.platform(),
    }


def _no_evictions(f) -> None:
    try:
        c = f.id.get_mdc_config()
        c.incr_mode = 0
        c.decr_mode = 0
        c.flash_incr_mode = 0
        c.evictions_enabled = False
        f.id.set_mdc_config(c)
    except Exception:  # pragma: no cover - older HDF5: keep the default cache
        pass


class Store:
    """An open output file. Use :func:`open_output` to create or resume one."""

    def __init__(self, f, path: Path):
        self.f = f
        self.path = Path(path)
        self.lock = None      # the OutputLock held for the run (vibsand.io.outpath)
        self.journal = None   # the run's vibsand.io.journal.Journal
        self.notes = []       # lines for the run summary (a rebuild, members rerun after a failed check)
        self.poisoned = False
        self._ident = None
        self._ident = self._file_identity()
        self._held = []
        self.hold()
        self._growth = None   # bytes the file grew per raw byte written, measured on the last batch
        self._batch0 = None
        self._inode_fd = None  # holds the inode's write lock (Store.open)

    def hold(self) -> None:
        """Keep one open handle on every dataset for the life of the store: HDF5 then writes a dataset's
        cached chunks at a flush, where a failure raises and stops the run, and never when a temporary
        handle is closed, where h5py can only print the error and go on (measured under ulimit -f)."""
        import h5py

        held = []
        self.f.visititems(lambda n, o: held.append(o) if isinstance(o, h5py.Dataset) else None)
        self._held = held
        self._digest_ds = None

    # -- identity: the open file is the one at the path ------------------------------------------
    def _file_identity(self):
        try:
            st = os.fstat(self.f.id.get_vfd_handle())
        except Exception:  # pragma: no cover - a driver without a descriptor
            return None
        return st.st_dev, st.st_ino

    def check_identity(self, scene_text: str | None = None) -> None:
        """StoreError unless the path still names the open file (same device and inode) and, if given,
        the file's scene text is `scene_text`."""
        if self._ident is None:
            return
        try:
            st = os.stat(self.path)
            now = (st.st_dev, st.st_ino)
        except OSError:
            now = None
        if now != self._ident:
            raise StoreError(f"{self.path} was " + ("removed" if now is None else "replaced") + " by another "
                             "program while this run was writing it: stopped; the members this run finished are "
                             f"in {self.journal.dir if self.journal else 'its journal'}")
        if scene_text is not None and self.f.attrs.get("scene_text", None) != scene_text:
            raise StoreError(f"{self.path} now holds another scene's file: stopped")

    def _poison(self) -> None:
        """After HDF5 failed inside a write or flush, keep it off the file for good: its descriptor now
        points at /dev/null, so nothing HDF5 still holds (close, dealloc) can reach the file. The file
        stays as the last successful flush left it; the journal has every finished member."""
        if self.poisoned:
            return
        self.poisoned = True
        try:
            fd = self.f.id.get_vfd_handle()
            null = os.open(os.devnull, os.O_RDWR)
            os.dup2(null, fd)
            os.close(null)
        except Exception:  # pragma: no cover
            pass

    # -- creation ------------------------------------------------------------------------
    @classmethod
    def create(cls, path, scene, device: str, *, command: str = "") -> Store:
        """A new output file for `scene` on `device`, built in memory and put in place whole."""
        from vibsand.io.writer import build_image, publish
        from vibsand.sim.params import SPECS
        from vibsand.vocabulary import METRIC_NAMES, VERDICTS

        path = Path(path)
        try:
            before = os.lstat(path)
            expect = (before.st_dev, before.st_ino)
        except FileNotFoundError:
            expect = None
        mem = scene.members
        m, p = mem.size, scene.periods
        nmax = scene.max_cells
        s = scene.n_snapshots
        item = np.float64 if "float64" in set(mem.structural["precision"]) else np.float32
        grow = getattr(scene, "refine", None) is not None
        mk = _Maker(grow, m)

        def fill(f):
            a = f.attrs
            a["format"] = FORMAT
            a["format_version"] = FORMAT_VERSION
            for k, v in _versions().items():
                a[k] = v
            a["device"] = device
            a["scene_name"] = scene.name
            a["scene_origin"] = scene.origin
            a["scene_text"] = scene.text
            a["scene_description"] = scene.description
            a["created_utc"] = _now()
            a["finished_utc"] = ""
            a["complete"] = 0
            a["command"] = command
            a["n_members"] = m
            a["periods"] = p
            a["n_snapshots"] = s
            a["strobe_phase"] = scene.record.strobe_phase
            a["snapshot_every"] = scene.record.snapshot_every if s else 0
            a["obs_names"] = list(OBS_NAMES)
            a["verdict_names"] = list(VERDICTS)
            a["effect_names"] = list(EFFECT_NAMES)
            a["status_names"] = json.dumps({str(k): v for k, v in STATUS_NAMES.items()})
            a["thresholds"] = json.dumps(scene.verdict.as_dict())
            a["varying"] = list(mem.varying)
            a["sessions"] = "[]"
            g = f.create_group("members")
            gp = g.create_group("params")
            for name, spec in SPECS.items():
                d = gp.create_dataset(name, data=mem.params[name], chunks=(min(m, 65536),),
                                      **mk.grow_kw(1, (m,)), **_GZIP)
                d.attrs["unit"] = spec.unit
                d.attrs["doc"] = spec.doc
            rows = _member_rows(mem, _group_codes(mem))
            for name, val in rows.items():
                d = mk.small(g, name, val)
                if name == "effects":
                    d.attrs["bits"] = list(EFFECT_NAMES)
                if name == "verdict":
                    d.attrs["names"] = list(VERDICTS)
            gm = g.create_group("metrics")
            for name in METRIC_NAMES + ("hmin_min", "mass_drift"):
                mk.small(gm, name, np.full(m, np.nan))
            if grow:
                a["refine"] = "{}"
                a["refine_round"] = 0
            pc = min(p, 8192)
            d = f.create_dataset("obs", shape=(m, p, NOBS), dtype=np.float64, chunks=(1, pc, NOBS),
                                 fillvalue=np.nan, **mk.grow_kw(3, (m, p, NOBS)), **_GZIP)
            d.attrs["columns"] = list(OBS_NAMES)
            d.attrs["units"] = ["tau", "h0", "h0^2 (planar) / h0^3 (radial: int h r dr)", "h0", "h0", "h0", "h0",
                                "h0", "h0", "1", "sqrt(g h0)"]
            f.create_dataset("periods", data=np.arange(p, dtype=np.int64))
            if s:
                gs = f.create_group("snapshots")
                every = scene.record.snapshot_every
                gs.create_dataset("periods", data=np.arange(every - 1, p, every, dtype=np.int64)[:s])
                sc = max(1, min(s, (1 << 20) // (nmax * np.dtype(item).itemsize)))
                for name in ("h", "v"):
                    gs.create_dataset(name, shape=(m, s, nmax), dtype=item, chunks=(1, sc, nmax), fillvalue=np.nan,
                                      **mk.grow_kw(3, (m, s, nmax)), **_GZIP)
            if scene.record.final_state:
                gf = f.create_group("final")
                for name in ("h", "v"):
                    gf.create_dataset(name, shape=(m, nmax), dtype=item, chunks=(1, nmax), fillvalue=np.nan,
                                      **mk.grow_kw(2, (m, nmax)), **_GZIP)
                mk.small(gf, "t", np.full(m, np.nan))
            if scene.ramp is not None:
                r = scene.ramp
                gr = f.create_group("ramp")
                gr.attrs["mode"] = r.mode
                gr.attrs["dwell"] = r.dwell
                gr.attrs["reinject_noise"] = int(getattr(r, "reinject_noise", False))
                gr.create_dataset("gamma", data=np.asarray(r.gammas))
                gr.create_dataset("direction", data=np.asarray(r.direction, dtype=np.int8))
                gr.create_dataset("level_start", data=r.level_starts())
                gr.create_dataset("amp", data=np.full((m, r.n_levels), np.nan))
                gr.create_dataset("flat", data=np.zeros((m, r.n_levels), dtype=np.uint8))
                gr.create_dataset("onset", data=np.full(m, np.nan))
                gr.create_dataset("decay", data=np.full(m, np.nan))
            label(f)  # dimension scales, coordinates and units for netCDF readers (see label)
            seal(f)   # the digest of everything but the members' rows, checked by vibsand verify

        # built in memory, then written in one piece by the one writer of every vibsand file (vibsand.io.writer):
        # HDF5 never meets a full disk or a file-size limit while the file is created
        # with the rescue block (vibsand.io.rescue) in front: the scene survives damage to the HDF5 metadata
        from vibsand.io.rescue import record

        head = record(scene.text, scene.name, scene.origin, device)
        made = publish(path, build_image(fill, path, field="output", head=head), field="output", expect=expect)
        st = cls.open(path)
        if st._ident is not None and st._ident != made:  # pragma: no cover - needs a rival
            st.close()                                                           # program that ignores the lock
            raise StoreError(f"{path} was replaced by another program right after this run created it: stopped",
                             resumable=False)
        st.check_identity(scene.text)
        return st

    @classmethod
    def open(cls, path) -> Store:
        """The run file at `path`, open for writing, its inode's write lock held (vibsand.io.writer.hold_for_writing:
        one writer per file, whatever its name, HDF5's file locking on or off) until :meth:`close`."""
        import h5py

        from vibsand.io.writer import hold_for_writing

        ino = hold_for_writing(path)   # before HDF5 opens it: a second writer never gets as far
        try:
            try:
                f = h5py.File(path, "r+")
            except (OSError, ValueError) as e:
                raise InputError("output", str(path), f"exists but cannot be opened for writing ({reason(e)}); "
                                 "pass --overwrite to replace it") from None
            _no_evictions(f)
            st = cls(f, path)
        except BaseException:
            os.close(ino)
            raise
        st._inode_fd = ino
        if st._ident is not None and st._ident != _ident_of_fd(ino):  # pragma: no cover - replaced in between
            st.close()
            raise InputError("output", str(path), "was replaced by another program while vibsand opened it; try again")
        if "refine" in f.attrs:
            st._truncate()
        return st

    # -- state ---------------------------------------------------------------------------
    @property
    def n_members(self) -> int:
        """The number of members."""
        return int(self.f.attrs["n_members"])

    def done(self) -> np.ndarray:
        """Which members are done (M,) bool."""
        return self.f["members/done"][...].astype(bool)

    @property
    def complete(self) -> bool:
        """True once the file was finalised."""
        return bool(self.f.attrs["complete"])

    def add_session(self, info: dict) -> None:
        """Append one session record (device, host, command, ...) to the file's ``sessions``."""
        s = json.loads(self.f.attrs.get("sessions", "[]"))
        s.append(info)
        self._reserve()
        self._w(lambda: self.f.attrs.__setitem__("sessions", json.dumps(s)))

    # -- refinement: the member axis grows ---------------------------------------------------
    def member_datasets(self) -> list:
        """Every dataset with the member axis first (resized together by append_members)."""
        import h5py

        f, out = self.f, []
        f["members"].visititems(lambda n, o: out.append(o) if isinstance(o, h5py.Dataset) else None)
        for name in ("obs", "snapshots/h", "snapshots/v", "final/h", "final/v", "final/t"):
            if name in f:
                out.append(f[name])
        return out

    def _truncate(self) -> None:
        """Drop rows beyond n_members (an append that died before its commit)."""
        m = self.n_members
        for ds in self.member_datasets():
            if ds.shape[0] > m:
                self._w(lambda ds=ds: ds.resize(m, axis=0))

    def append_members(self, mem, round_: int, groups, refine_json: str, m0: int) -> None:
        """Add the members of refinement round `round_` (rows m0.., not run), then commit the
        new n_members; a crash before the commit leaves rows that the next open drops."""
        from vibsand.sim.params import SPECS

        f = self.f
        k = mem.size
        m1 = m0 + k
        if m0 != self.n_members:
            raise ValueError(f"append at {m0}, but the file has {self.n_members} members")

        def write():
            for ds in self.member_datasets():
                ds.resize(m1, axis=0)
            sl = slice(m0, m1)
            for name in SPECS:
                f[f"members/params/{name}"][sl] = mem.params[name]
            for name, val in _member_rows(mem, groups, round_).items():
                f[f"members/{name}"][sl] = val
            for name in f["members/metrics"]:
                f[f"members/metrics/{name}"][sl] = np.nan
            if "final/t" in f:
                f["final/t"][sl] = np.nan

        row = sum(ds.dtype.itemsize * int(np.prod(ds.shape[1:], dtype=np.int64)) for ds in self.member_datasets()
                  if ds.name.startswith("/members") or ds.name == "/final/t")
        self._reserve(k * row)
        self._w(write)
        self.sync()
        self.set_refine(round_, refine_json, n_members=m1)
        self._digest_ds = None  # the member axis grew: list the datasets again

    def set_refine(self, round_: int, refine_json: str, n_members: int | None = None) -> None:
        """Record the refinement round reached (and the grown member count)."""
        self._reserve()

        def write():
            if n_members is not None:
                self.f.attrs["n_members"] = n_members
            self.f.attrs["refine_round"] = round_
            self.f.attrs["refine"] = refine_json
            seal(self.f)

        self._w(write)
        self.sync()

    # -- writing -------------------------------------------------------------------------
    def _w(self, fn):
        if self.poisoned:
            raise StoreError(f"writing {self.path} failed earlier in this run")
        try:
            return fn()
        except (OSError, RuntimeError) as e:
            self._poison()
            raise StoreError(f"writing {self.path} failed: {reason(e)}") from None

    def _reserve(self, nbytes: int = 0, res: dict | None = None) -> None:
        """StoreError unless the device has room for `nbytes` (uncompressed) plus RESERVE_BYTES.

        Called before anything is written, so a full disk stops the run with the file as it was at
        the last flush: it still opens, and a rerun resumes it once there is space. Under a file-size
        limit (ulimit -f) the need is first twice the growth measured on the last batch; where that does
        not fit, `res` (the batch's results) is compressed as HDF5 will store it (:func:`_chunk_bytes`)
        and the need is 1.1 times that plus FSIZE_TIGHT_BYTES, so a limit a little above the finished
        file's size still lets the run finish.
        """
        free = _free_bytes(self.path)
        need = int(1.1 * nbytes) + RESERVE_BYTES
        if free is not None and free < need:
            raise StoreError(f"writing {self.path} stopped before the disk is full: the next write needs up to "
                             f"{need / 1e6:.3g} MB, {free / 1e6:.3g} MB are free ({os.strerror(_errno.ENOSPC)})")
        room = _fsize_room(self.path)
        if room is None:
            return
        ratio = 1.1 if self._growth is None else min(1.1, 2.0 * self._growth)  # twice the measured compression
        need = int(ratio * nbytes) + FSIZE_RESERVE_BYTES
        if room < need and res is not None:   # tight: what this batch's chunks take, compressed as HDF5 will
            need = int(1.1 * _chunk_bytes(self.f, res)) + FSIZE_TIGHT_BYTES
        elif room < need and not nbytes:      # results, flags, the finish: a few KB of metadata and attributes
            need = FSIZE_TIGHT_BYTES
        if room < need:
            raise StoreError(f"writing {self.path} stopped before the file-size limit: the next write needs up to "
                             f"{need / 1e6:.3g} MB, the limit (ulimit -f) leaves {max(room, 0) / 1e6:.3g} MB "
                             f"({os.strerror(_errno.EFBIG)})")

    def write_batch(self, idx: np.ndarray, res: dict) -> None:
        """Write one batch's results (rows `idx`, increasing, contiguous or not), flush, fsync."""
        idx = np.asarray(idx, dtype=np.int64)
        sl = _rows(idx)
        f = self.f
        self.check_identity()
        raw = sum(np.asarray(v).nbytes for v in res.values())
        self._reserve(raw, res)
        self._batch0 = (_size(self.path), raw)

        def put(name, val):
            f[name][sl] = val

        def write():
            put("obs", res["obs"])
            if "snap_h" in res and "snapshots" in f:
                n = res["snap_h"].shape[-1]
                put_pad(f["snapshots/h"], sl, res["snap_h"], n)
                put_pad(f["snapshots/v"], sl, res["snap_v"], n)
            if "final_h" in res and "final" in f:
                n = res["final_h"].shape[-1]
                put_pad(f["final/h"], sl, res["final_h"], n)
                put_pad(f["final/v"], sl, res["final_v"], n)
                put("final/t", res["final_t"])
            put("members/status", res["status"])
            put("members/steps", res["steps"])

        self._w(write)

    def write_results(self, idx, verdict, metrics: dict, ramp: dict | None = None) -> None:
        """Write the verdicts and metrics (and ramp results) of the members `idx` and mark them done."""
        sl = _rows(np.asarray(idx, dtype=np.int64))
        f = self.f
        self._reserve()

        def write():
            f["members/verdict"][sl] = verdict
            for k, v in metrics.items():
                f[f"members/metrics/{k}"][sl] = v
            if ramp is not None and "ramp" in f:
                for k, v in ramp.items():
                    f[f"ramp/{k}"][sl] = v

        self._w(write)
        self.sync()

    def mark_done(self, idx) -> None:
        """Set the members' digests (of their rows as the file holds them, vibsand.io.verify) and done flags."""
        sl = _rows(np.asarray(idx, dtype=np.int64))

        if self._digest_ds is None:
            self._digest_ds = digest_datasets(self.f)

        def write():
            if "members/digest" in self.f:
                self.f["members/digest"][sl] = digests(self.f, sl, self._digest_ds)
            self.f["members/done"][sl] = 1

        self._w(write)
        self.sync()
        if self._batch0 is not None and self._batch0[1] > 0:  # how much the file grew for this batch
            self._growth = max(0.0, (_size(self.path) - self._batch0[0]) / self._batch0[1])
            self._batch0 = None

    def sync(self) -> None:
        """Flush the file and fsync it (a crash after this keeps what was written)."""
        def do():
            self.f.flush()
            _fsync(self.path)

        self._w(do)

    def finalize(self, extra_attrs: dict | None = None, ramp_stats: dict | None = None) -> None:
        """Mark the file complete (with `extra_attrs` and the ramp's statistics), then sync it."""
        f = self.f
        self._reserve(sum(np.asarray(v).nbytes for v in (ramp_stats or {}).values()))

        def write():
            if ramp_stats is not None and "ramp" in f:
                if "stats" in f["ramp"]:
                    del f["ramp/stats"]
                g = f["ramp"].create_group("stats")
                for k, v in ramp_stats.items():
                    g.create_dataset(k, data=np.asarray(v))
            for k, v in (extra_attrs or {}).items():
                f.attrs[k] = v
            f.attrs["finished_utc"] = _now()
            f.attrs["complete"] = 1
            label(f)  # the member axis may have grown ([refine]), ramp/stats is new
            seal(f)

        self._w(write)
        self.sync()

    # -- reading -------------------------------------------------------------------------
    def read_obs(self, idx, p0: int, p1: int) -> np.ndarray:
        """The observables of the members `idx` over periods p0 to p1 (K, p1 - p0, NOBS)."""
        sl = _rows(np.asarray(idx, dtype=np.int64))
        return self.f["obs"][sl, p0:p1, :]

    def mark_not_done(self, idx) -> None:
        """Members that failed a check: not done, so that the run computes them again."""
        idx = np.asarray(idx, dtype=np.int64)
        if not idx.size:
            return
        self._reserve()

        def write():
            self.f["members/done"][_rows(idx)] = 0
            if self.f.attrs["complete"]:
                self.f.attrs["complete"] = 0
                self.f.attrs["finished_utc"] = ""

        self._w(write)
        self.sync()

    def close(self) -> None:
        """Close the file (an error in closing it is not raised) and release its locks."""
        self._held = []
        try:
            self.f.close()
        except Exception:
            pass
        if self._inode_fd is not None:   # the inode's write lock goes with it
            fd, self._inode_fd = self._inode_fd, None
            os.close(fd)
        if self.lock is not None:
            self.lock.release()
            self.lock = None


class _Maker:
    """Dataset creation: fixed size (contiguous small arrays), or resizable along the member
    axis for a [refine] scene (chunked, so HDF5 can grow it)."""

    def __init__(self, grow: bool, m: int):
        self.grow, self.m = grow, m

    def grow_kw(self, ndim: int, shape=None) -> dict:
        """maxshape for a chunked dataset: unlimited members, the other axes as created."""
        return {"maxshape": (None,) + tuple(shape[1:])} if self.grow else {}

    def small(self, g, name, data):
        if not self.grow:
            return g.create_dataset(name, data=data)
        return g.create_dataset(name, data=data, maxshape=(None,), chunks=(4096,), fletcher32=True)


def _group_codes(mem) -> np.ndarray:
    uniq = {}
    return np.array([uniq.setdefault(k, len(uniq)) for k in mem.group_keys()], dtype=np.int32)


def _member_rows(mem, groups, round_: int = 0) -> dict:
    """The small per-member arrays of new (not yet run) members."""
    from vibsand.vocabulary import STRUCTURAL

    m = mem.size
    st = mem.structural
    rows = {
        "seed": mem.seeds.astype(np.int64),
        "point": mem.point.astype(np.int64),
        "repeat": mem.repeat.astype(np.int64),
        "round": np.full(m, round_, dtype=np.int32),
        "cells": np.asarray(st["cells"], dtype=np.int32),
        "effects": np.array([effect_mask(e) for e in st["effects"]], dtype=np.int32),
    }
    for name in STRUCTURAL:
        if name not in ("cells", "effects"):
            rows[name] = np.array([str(x).encode() for x in st[name]], dtype=_STR)
    rows.update({
        "group": np.asarray(groups, dtype=np.int32),
        "done": np.zeros(m, dtype=np.uint8),
        "status": np.full(m, -1, dtype=np.int32),
        "steps": np.zeros(m, dtype=np.int64),
        "verdict": np.full(m, -1, dtype=np.int8),
        "digest": np.zeros(m, dtype=np.uint64),
    })
    return rows


def put_pad(ds, sl, val, n):
    """Write val (..., n) into the first n columns of ds (members narrower than the widest)."""
    if n == ds.shape[-1]:
        ds[sl] = val
    else:
        ds[(sl,) + (slice(None),) * (ds.ndim - 2) + (slice(0, n),)] = val


def _rows(idx: np.ndarray):
    """A slice when idx is a contiguous run, else the index array (h5py needs it increasing)."""
    if idx.size and idx[-1] - idx[0] + 1 == idx.size and (np.diff(idx) == 1).all():
        return slice(int(idx[0]), int(idx[-1]) + 1)
    if idx.size > 1 and not (np.diff(idx) > 0).all():
        raise ValueError("row indices must be increasing")
    return idx


def _fsync(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _chunk_bytes(f, res: dict) -> int:
    """Bytes the chunked datasets of run file `f` take for one batch's results `res`, each member's rows split
    into the datasets' chunks and compressed as HDF5 does (shuffle, gzip at the same level, the Fletcher-32
    word), plus the raw size of the rest (the small member arrays). An estimate of the file's growth for that
    batch, used only under a tight file-size limit (it costs a second compression of the batch)."""
    import zlib

    total = 0
    for key, v in res.items():
        a = np.asarray(v)
        name = _RESULT_DATASETS.get(key)
        ds = f[name] if name is not None and name in f else None
        if ds is None or ds.chunks is None or a.ndim < 2:
            total += a.nbytes
            continue
        c1 = ds.chunks[1]
        a = np.ascontiguousarray(a.astype(ds.dtype, copy=False))
        item = a.dtype.itemsize
        for row in a:
            for p0 in range(0, row.shape[0], c1):
                b = np.ascontiguousarray(row[p0:p0 + c1]).view(np.uint8).reshape(-1, item).T.tobytes()
                total += len(zlib.compress(b, _GZIP["compression_opts"])) + 4
    return total


def _ident_of_fd(fd) -> tuple:
    st = os.fstat(fd)
    return st.st_dev, st.st_ino


def _size(path) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


def _fsize_room(path):
    """Bytes the file at `path` may still grow by under this process's RLIMIT_FSIZE (None: unlimited)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        size = os.stat(path).st_size
    except OSError:
        size = 0
    return int(soft) - int(size)


def _free_bytes(path):
    """Bytes an unprivileged writer may still add on the device of `path` (None: unknown)."""
    try:
        st = os.statvfs(Path(path).parent if str(Path(path).parent) else ".")
    except (OSError, AttributeError, ValueError):
        return None
    if not st.f_blocks:  # a filesystem that reports no size (some FUSE and network mounts): unknown
        return None
    return int(st.f_bavail) * int(st.f_frsize)


#: the member rows a run writes (a member run again rewrites them); every other member row comes from the scene
_RESULT_ROWS = ("members/done", "members/digest", "members/status", "members/steps", "members/verdict")


def scene_rows_differ(f, scene) -> list:
    """The member datasets of the open run file `f` whose rows are made from the scene at creation (parameters,
    seeds, grid, structure: a member run again does not rewrite them) and no longer read or no longer equal what
    the scene makes. [] when every one is intact."""
    from vibsand.sim.params import SPECS

    mem = scene.members
    want = {f"members/params/{n}": np.asarray(mem.params[n]) for n in SPECS}
    for name, val in _member_rows(mem, _group_codes(mem)).items():
        if f"members/{name}" not in _RESULT_ROWS:
            want[f"members/{name}"] = val
    bad = []
    for name, val in sorted(want.items()):
        try:
            if name not in f:
                continue
            got = f[name][...]
            nan = val.dtype.kind in "fc"
            if got.shape[0] < val.shape[0] or not np.array_equal(got[: val.shape[0]].astype(val.dtype), val,
                                                                 equal_nan=nan):
                bad.append(name)
        except Exception:  # noqa: BLE001 - a damaged chunk or header
            bad.append(name)
    return bad


def rebuild_keeping_members(path, scene, device: str, *, command: str = "", read_old: bool = True) -> tuple[int, int]:
    """Rebuild the run file at `path` from its scene (coordinates, attributes, dimension scales and structure as at
    creation) and copy into it every done member whose rows read and match their digest; returns (kept, dropped).

    For a file whose members are sound but whose layout is damaged (vibsand verify's layout digest): nothing is
    recomputed for the members kept. Written under a temporary name beside the file and renamed over it (the
    caller holds the output's lock). A file HDF5 no longer opens (its superblock or root-group metadata damaged)
    is rebuilt with no member kept (`scene` then comes from its rescue block, vibsand.io.rescue; the journal's
    members are replayed by the resume that follows); so is one whose metadata makes HDF5 loop (`read_old` False).
    InputError where it cannot be done: a [refine] file, or a file whose members no longer match its scene text."""
    import h5py

    from vibsand.io.writer import move_into_place

    path = Path(path)
    if getattr(scene, "refine", None) is not None:
        raise InputError("file", str(path), "is a [refine] scan: its layout cannot be rebuilt from the scene; rerun "
                         "its `vibsand run` with --overwrite")
    before = os.lstat(path)
    try:   # read_old False: the file's metadata makes HDF5 loop (vibsand.io.verify.metadata_hangs): not opened
        old = h5py.File(path, "r") if read_old else None
    except (OSError, ValueError):
        old = None   # nothing of it can be read: every member comes from the journal or runs again
    tmp = path.with_name(f".{path.name}.rebuild-{os.getpid()}")
    st = None
    try:
        try:
            done = old[DONE][...].astype(bool)
            stored = old[DIGEST][...]
        except Exception:  # noqa: BLE001 - flags or digests unreadable (or no file): no member can be vouched for
            done, stored = np.zeros(scene.size, dtype=bool), None
        if done.shape != (scene.size,):
            raise InputError("file", str(path), f"holds {done.shape[0]} members, its scene {scene.size}: it cannot "
                             "be rebuilt from that scene; rerun its `vibsand run` with --overwrite")
        # the old file's attributes are not read again (a damaged global heap can make HDF5 loop on them): the
        # new file has its own creation time, the given command and no sessions before this one
        st = Store.create(tmp, scene, device, command=command)
        new = st.f
        import hashlib

        from vibsand.sim.params import SPECS

        params = {n: new[f"members/params/{n}"][...] for n in SPECS}   # the scene's
        names = [d.name for d in digest_datasets(new)]   # sorted by path, as the digests are made
        cand = np.flatnonzero(done) if stored is not None else np.array([], dtype=np.int64)
        kept = []
        for b0 in range(0, cand.size, 256):
            sel = cand[b0:b0 + 256]
            rows, dead = {}, np.zeros(sel.size, dtype=bool)
            for name in names:   # every row of a kept member must read from the old file, else it runs again
                try:
                    rows[name] = list(np.asarray(old[name][sel]))
                except Exception:  # noqa: BLE001 - find the members whose rows do not read
                    rows[name] = []
                    for j, i in enumerate(sel):
                        try:
                            rows[name].append(np.asarray(old[name][int(i)]))
                        except Exception:  # noqa: BLE001
                            rows[name].append(None)
                            dead[j] = True
            for j, i in enumerate(sel):
                if dead[j]:
                    continue
                h = hashlib.blake2b(digest_size=8)
                for name in names:
                    h.update(np.ascontiguousarray(rows[name][j]).tobytes())
                if int.from_bytes(h.digest(), "little") != int(stored[i]):
                    continue   # kept only where the rows hash to the digest stored when the member was done
                for n in SPECS:
                    if not np.array_equal(rows[f"/members/params/{n}"][j], params[n][i], equal_nan=True):
                        raise InputError("file", str(path), f"member {int(i)}'s {n} differs from the file's scene "
                                         "text: it cannot be rebuilt from that scene; rerun its `vibsand run` with "
                                         "--overwrite")
                for name in names:
                    new[name][int(i)] = rows[name][j]
                kept.append(int(i))
        idx = np.array(kept, dtype=np.int64)
        if idx.size:
            new[DIGEST][idx] = stored[idx]
            new[DONE][idx] = 1
        st.sync()
        st.close()
        st = None
        if old is not None:
            old.close()
        move_into_place(tmp, path, field="file", expect=(before.st_dev, before.st_ino))
        return int(idx.size), int(done.sum() - idx.size)
    except BaseException:
        if st is not None:
            st.close()
        try:
            if old is not None:
                old.close()
        except Exception:  # noqa: BLE001
            pass
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def open_output(path, scene, device: str, *, overwrite: bool = False, command: str = "") -> tuple[Store, bool]:
    """Create the output, or reopen it to resume. Returns (store, resumed); the store holds the output's
    lock (vibsand.io.outpath.OutputLock) and its journal (vibsand.io.journal) until it is closed.

    An existing file is resumed only if it was written by the same scene text on the same device; anything
    else is an InputError unless ``overwrite``. An existing file that no longer opens is rebuilt from its
    journal when the journal holds batches of this scene and device. A resumed file is checked member by
    member (vibsand.io.verify): members that fail are marked not done, so that the run computes them again.
    """
    from vibsand.io.journal import Journal
    from vibsand.io.outpath import OutputLock, check_kind
    from vibsand.io.writer import check_name

    path = check_name(path, "output")        # an empty or odd name: refused before anything is made
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise InputError("output", str(path), f"cannot be created: directory {parent} does not exist")
    check_kind(path, overwrite)            # a FIFO, a device, a directory: refused before anything is made
    lock = OutputLock(path).acquire()      # one writer per output, from here to the end of the run
    try:
        check_kind(path, overwrite)        # again, now that no other vibsand run can change it
        journal = Journal(path, scene.text, device)
        _check_journal_kind(path)          # OUT.journal must be absent or a real folder: never written through a link
        store, resumed = _open_locked(path, parent, scene, device, overwrite, command, journal)
    except BaseException:
        lock.release()
        raise
    store.lock, store.journal = lock, journal
    return store, resumed


def _check_journal_kind(path) -> None:
    """InputError unless the journal folder beside the output is absent or a folder (not a link, a FIFO, a file)."""
    import stat

    from vibsand.io.journal import journal_path
    from vibsand.io.outpath import kind_name

    jp = journal_path(path)
    try:
        st = os.lstat(jp)
    except FileNotFoundError:
        return
    if stat.S_ISDIR(st.st_mode):
        return
    what = "a symbolic link" if stat.S_ISLNK(st.st_mode) else kind_name(st.st_mode) or "a regular file"
    raise InputError("output", str(path), f"its journal {jp} is {what}, not a folder: vibsand writes its journal "
                     "only into a folder of its own; remove it")


def _open_locked(path, parent, scene, device, overwrite, command, journal):
    import h5py

    from vibsand.io.writer import inode_writer

    # never resume into, or replace, a file another program is writing (under this name or another: its inode)
    if path.exists() and (inode_writer(path) or in_use(path)):
        raise InputError("output", str(path), "is open in another process (a run on it still going?): wait for "
                         "it to end or choose another -o" + ("; --overwrite does not replace a file in use"
                                                             if overwrite else ""))
    if path.exists() and not overwrite:
        from vibsand.io.verify import check_file, failed_members

        fails, damage = [], None
        try:
            with h5py.File(path, "r") as f:
                attrs = {k: f.attrs[k] for k in f.attrs}   # every attribute must read, not only these
                fmt = attrs.get("format", None)
                text = attrs.get("scene_text", None)
                dev = attrs.get("device", None)
                n = int(attrs.get("n_members", -1))
                if fmt == FORMAT and text == scene.text and dev == device:
                    _, _, fails, _ = check_file(f)
                    bad = [x for x in fails if x[0] is None]
                    if bad:
                        damage = "; ".join(x.line() for x in bad[:3])
        except (OSError, ValueError, RuntimeError, KeyError) as e:
            fmt, damage = None, reason(e)
        if damage is not None:
            if journal.matches(scene):  # the file died inside a write: rebuild it, the journal replays into it
                st = Store.create(path, scene, device, command=command)
                st.notes.append(f"rebuilt {path} from its journal (the old file was damaged: {damage})")
                return st, True
            if fmt is None:
                raise InputError("output", str(path), f"exists and is not a readable HDF5 file ({damage}); "
                                 "pass --overwrite to replace it") from None
            raise InputError("output", str(path), f"exists but is damaged ({damage}) and has no journal to rebuild "
                             "it from; pass --overwrite to replace it")
        if fmt != FORMAT:
            raise InputError("output", str(path), "exists and is not a vibsand output; pass --overwrite to replace it")
        if text != scene.text:
            raise InputError("output", str(path), "exists and was written by a different scene text; pass --overwrite "
                             "to replace it or choose another -o")
        if dev != device:
            raise InputError("--device", device, f"{path} was started on {dev}; resume on the same device "
                             "(results are bit-for-bit per device) or pass --overwrite")
        if n < scene.size or (n != scene.size and scene.refine is None):  # pragma: no cover - same text
            raise InputError("output", str(path), "member count differs from the scene")
        st = Store.open(path)
        try:
            st.check_identity(scene.text)
            bad = failed_members(fails)
            if bad.size:
                st.mark_not_done(bad)
                st.notes.append(f"{bad.size} member(s) failed their check and run again: "
                                + ", ".join(map(str, bad[:10].tolist())) + (" ..." if bad.size > 10 else ""))
        except BaseException:
            st.close()
            raise
        return st, True
    if path.exists() and overwrite and not os.access(path, os.W_OK) and not os.access(parent, os.W_OK):
        raise InputError("output", str(path), "cannot be replaced: permission denied")
    st = Store.create(path, scene, device, command=command)
    if overwrite:
        journal.remove()  # the batches of the file just replaced
    return st, False


def in_use(path) -> bool:
    """Is the HDF5 file at `path` held open for writing by another process (HDF5's file lock)?"""
    import h5py

    try:
        h5py.File(path, "r").close()
    except (OSError, ValueError) as e:
        return errno_of(e) in (_errno.EAGAIN, _errno.EWOULDBLOCK)
    return False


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
    da, db = read_datasets(a), read_datasets(b)
    bad = sorted(set(da) ^ set(db))
    for k in sorted(set(da) & set(db)):
        x, y = da[k], db[k]
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            bad.append(k)
    return bad


# ------------------------------------------------------------------ labels for netCDF readers, vibsand.open
# Named dimensions, coordinates and units for a vibsand HDF5 file, and :func:`open_xarray` (``vibsand.open``) into xarray.
#
# :func:`label` takes an open, writable h5py File of the layout docs/hdf5.md describes and adds
# what netCDF-4 readers need to see it as data (the datasets themselves are left as they are):
#
# * coordinate variables, each an HDF5 dimension scale: ``/member`` (M,), ``/period`` (P,),
#   ``/observable`` (NOBS,) the observable names, ``/x`` or ``/r`` (N,) the cell centres and
#   ``/x_face`` or ``/r_face`` (N,) the faces where v lives, ``/snapshots/period`` (S,) the
#   period of each snapshot, ``/ramp/level`` (L,), ``/ramp/stats/point`` and
#   ``/ramp/stats/level``;
# * every dataset's axes attached to those scales, so ``obs`` is (member, period, observable),
#   ``snapshots/h`` (member, period, x), ``final/v`` (member, x_face), ``members/*`` (member);
# * ``units`` (and ``long_name``) attributes, and ``_Encoding = "utf-8"`` on the fixed-width
#   string datasets so that they come back as str.
#
# Then ``xarray.open_dataset(path, engine="h5netcdf")`` gives named dimensions with
# coordinates (``group="members"``, ``"snapshots"``, ... for the groups). The store calls
# :func:`label` when it creates a file and again when it finishes one (the member axis of a
# ``[refine]`` scene grows in between, and ``ramp/stats`` is written at the end).
#
# The x coordinate is in h0 where every member has the same length and cells; otherwise (a
# scan over the domain length or the grid) it is the cell centre as a fraction of each
# member's own length (``units = "L"``), and ``members/params/length`` gives L.
#
# :func:`open_xarray` (``vibsand.open``) reads any vibsand file (also one written before these labels existed) into
# one ``xarray.Dataset`` of the members: parameters, verdicts, metrics, observables, and the
# final state.
def _dec(x):
    return x.decode() if isinstance(x, bytes) else str(x)


def x_coordinate(f):
    """(name, centres, faces, units, long_name) of the grid axis of file `f` (h5py File or Group root)."""
    g = f["members"]
    n = None
    for name in ("snapshots/h", "final/h"):
        if name in f:
            n = f[name].shape[-1]
            break
    if n is None:
        n = int(np.max(g["cells"][...])) if g["cells"].shape[0] else 0
    geo = {_dec(s) for s in g["geometry"][...]} if "geometry" in g else {"planar"}
    name = "r" if geo == {"radial"} else "x"
    lengths = np.unique(g["params/length"][...]) if g["params/length"].shape[0] else np.array([1.0])
    cells = np.unique(g["cells"][...]) if g["cells"].shape[0] else np.array([n])
    i = np.arange(n, dtype=np.float64)
    if lengths.size == 1 and cells.size == 1 and int(cells[0]) == n:
        dx = float(lengths[0]) / n
        return name, (i + 0.5) * dx, (i + 1.0) * dx, "h0", f"cell centre {name} (faces: {name}_face)"
    return (name, (i + 0.5) / n, (i + 1.0) / n, "L",
            "cell centre as a fraction of each member's length L (members/params/length); lengths or grids differ")


def _scale(parent, name, values, units, long_name, dtype=None):
    """Create or refresh the coordinate variable parent/name (a dimension scale)."""
    values = np.asarray(values) if dtype is None else np.asarray(values, dtype=dtype)
    if name in parent:
        ds = parent[name]
        if ds.shape != values.shape:
            if ds.maxshape[0] is None:
                ds.resize(values.shape)
            else:
                del parent[name]
                return _scale(parent, name, values, units, long_name, dtype)
        ds[...] = values
    else:
        kw = ({"maxshape": (None,), "chunks": (max(1, min(4096, values.shape[0] or 1)),), "fletcher32": True}
              if name == "member" else {})   # chunked: it grows with a [refine] member axis; checksummed like every chunked dataset
        ds = parent.create_dataset(name, data=values, dtype=dtype, **kw)
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    if not ds.is_scale:
        ds.make_scale(name)
    return ds


def _attach(ds, *scales, units=None, long_name=None):
    for k, sc in enumerate(scales):
        if sc is None or ds.shape[k] != sc.shape[0]:
            continue
        if not ds.dims[k] or not any(s == sc for s in ds.dims[k].values()):
            for old in list(ds.dims[k].values()):
                ds.dims[k].detach_scale(old)
            ds.dims[k].attach_scale(sc)
    if units is not None:
        ds.attrs["units"] = units
    if long_name is not None:
        ds.attrs["long_name"] = long_name


def label(f) -> None:
    """Add dimension scales, coordinates and units to the open (writable) vibsand file `f`."""
    g = f["members"]
    m = int(g["done"].shape[0])
    member = _scale(f, "member", np.arange(m, dtype=np.int64), "1", "member index")
    period = _scale(f, "period", np.arange(f["obs"].shape[1], dtype=np.int64), "1",
                    "drive period k; its sample is taken at t = (k + 1 + strobe_phase) T")
    names = [_dec(s) for s in f["obs"].attrs.get("columns", f.attrs.get("obs_names", []))]
    observable = _scale(f, "observable", _fixed(names), "1", "observable (column of obs)")
    observable.attrs["_Encoding"] = "utf-8"
    units = [_dec(u) for u in f["obs"].attrs.get("units", [])]
    if len(units) == len(names):
        ou = _scale_free(f, "observable_units", _fixed(units))
        ou.attrs["_Encoding"] = "utf-8"
        _attach(ou, observable, long_name="units of each observable")
    _attach(f["obs"], member, period, observable, long_name="stroboscopic observables, one sample per period")
    if "periods" in f:
        _attach(f["periods"], period, units="1", long_name="drive period index k (same as /period)")
    xname, xc, xf, xu, xl = x_coordinate(f)
    x = _scale(f, xname, xc, xu, xl)
    xface = _scale(f, f"{xname}_face", xf, xu, f"face position {xname} (where v lives)")
    from vibsand.sim.params import SPECS

    for name, ds in g["params"].items():
        _attach(ds, member, units=_dec(ds.attrs.get("unit", SPECS[name].unit if name in SPECS else "1")),
                long_name=_dec(ds.attrs.get("doc", name)))
    for ds in g.values():
        if hasattr(ds, "shape"):
            _attach(ds, member, units="1")
            if ds.dtype.kind == "S":
                ds.attrs["_Encoding"] = "utf-8"
    for name, ds in g["metrics"].items():
        _attach(ds, member, units="h0" if name in ("hmin_min",) else "1")
    if "snapshots" in f:
        s = f["snapshots"]
        sp = _scale(s, "period", s["periods"][...], "1", "drive period of each snapshot")
        _attach(s["periods"], sp, units="1", long_name="drive period of each snapshot (same as period)")
        _attach(s["h"], member, sp, x, units="h0", long_name="layer thickness h at the cell centres")
        _attach(s["v"], member, sp, xface, units="sqrt(g h0)", long_name="velocity v at the faces")
    if "final" in f:
        fi = f["final"]
        _attach(fi["h"], member, x, units="h0", long_name="layer thickness h at the end of the run")
        _attach(fi["v"], member, xface, units="sqrt(g h0)", long_name="velocity v at the end of the run")
        _attach(fi["t"], member, units="tau", long_name="time at the end of the run")
    if "ramp" in f:
        r = f["ramp"]
        lev = _scale(r, "level", np.arange(r["gamma"].shape[0], dtype=np.int64), "1", "ramp level, in order")
        for name in ("gamma", "direction", "level_start"):
            _attach(r[name], lev, units="1")
        _attach(r["amp"], member, lev, units="h0", long_name="mean amplitude over the end of each level")
        _attach(r["flat"], member, lev, units="1", long_name="1 where the member was flat at the level")
        _attach(r["onset"], member, units="1", long_name="Gamma where waves appeared (NaN: none)")
        _attach(r["decay"], member, units="1", long_name="Gamma where waves died (NaN: none)")
        if "stats" in r:
            st = r["stats"]
            npt = st["points"].shape[0]
            pt = _scale(st, "point", np.arange(npt, dtype=np.int64), "1", "parameter point (index into points)")
            sl = _scale(st, "level", np.arange(st["levels"].shape[0], dtype=np.int64), "1", "histogram level") \
                if "levels" in st else None
            for name, ds in st.items():
                if name in ("point", "level"):
                    continue
                if name == "levels":
                    _attach(ds, sl, units="1")
                elif ds.ndim == 2:
                    _attach(ds, pt, sl, units="1")
                elif ds.ndim == 1 and ds.shape[0] == npt:
                    _attach(ds, pt, units="1")


def _scale_free(parent, name, values):
    if name in parent:
        del parent[name]
    return parent.create_dataset(name, data=values)


def _fixed(strings) -> np.ndarray:
    """Fixed-width UTF-8 bytes (compared bit for bit like any dataset; ``_Encoding`` makes them str in xarray)."""
    b = [str(x).encode() for x in strings]
    return np.array(b, dtype=f"S{max([len(x) for x in b] + [1])}")


def open_xarray(path, extra_attrs: dict | None = None):
    """An ``xarray.Dataset`` of the members of the vibsand file at `path`.

    Dimensions member, period, observable, x (or r) and x_face; variables: every parameter
    (``gamma``, ``omega``, ...), ``verdict`` (str) and ``verdict_code``, the structural settings
    (``geometry``, ``effects``, ...: str), ``seed``, ``point``, ``repeat``, ``status``, ``done``,
    the verdict metrics (``metric_<name>``), ``obs`` (member, period, observable) and one
    variable per observable (``amp``, ``d1``, ...: (member, period)), and ``h``, ``v`` (the final
    state) where the file has them. Units are in each variable's ``units`` attribute; the
    file's attributes (scene, provenance) are the Dataset's. Reads everything into memory.
    `extra_attrs` are added to the Dataset's attributes (not to the file:
    ``vibsand.run`` adds its ``run_summary``).
    """
    import h5py
    import xarray as xr

    from vibsand.errors import InputError

    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as e:
        raise InputError("file", str(path), f"is not a readable HDF5 file ({' '.join(str(e).split())})") from None
    with f:
        if _dec(f.attrs.get("format", "")) != "vibsand-scan":
            raise InputError("file", str(path), "is not a vibsand output (no format = 'vibsand-scan' attribute)")
        g = f["members"]
        m = int(f.attrs["n_members"])
        names = [_dec(s) for s in f["obs"].attrs.get("columns", f.attrs.get("obs_names", []))]
        units = [_dec(u) for u in f["obs"].attrs.get("units", [])] or ["1"] * len(names)
        verdicts = [_dec(s) for s in f.attrs.get("verdict_names", [])]
        obs = f["obs"][:m]
        P = obs.shape[1]
        xname, xc, xf, xu, xl = x_coordinate(f)
        coords = {
            "member": ("member", np.arange(m), {"units": "1", "long_name": "member index"}),
            "period": ("period", np.arange(P), {"units": "1", "long_name": "drive period k"}),
            "observable": ("observable", np.array(names, dtype=object), {"units": "1"}),
            xname: (xname, xc, {"units": xu, "long_name": xl}),
            f"{xname}_face": (f"{xname}_face", xf, {"units": xu, "long_name": f"face position {xname}"}),
        }
        data = {}
        for name, ds in g["params"].items():
            data[name] = ("member", ds[:m], {"units": _dec(ds.attrs.get("unit", "1")),
                                             "long_name": _dec(ds.attrs.get("doc", name))})
        code = g["verdict"][:m].astype(np.int64)
        data["verdict_code"] = ("member", code, {"units": "1", "names": ", ".join(verdicts),
                                                 "long_name": "verdict code (-1: not run)"})
        data["verdict"] = ("member", np.array([verdicts[c] if 0 <= c < len(verdicts) else "not run" for c in code],
                                              dtype=object), {"long_name": "verdict"})
        for name, ds in g.items():
            if not hasattr(ds, "shape") or name == "verdict" or name == "member":
                continue
            a = ds[:m]
            if a.dtype.kind == "S":
                a = np.array([_dec(s) for s in a], dtype=object)
            data[name] = ("member", a, {"units": "1"})
        if "effects" in g:
            data["effects"] = ("member", np.array([",".join(mask_effects(int(k))) for k in g["effects"][:m]],
                                                  dtype=object), {"long_name": "effects compiled in"})
        for name, ds in g["metrics"].items():
            data[f"metric_{name}"] = ("member", ds[:m], {"units": "1", "long_name": f"verdict metric {name}"})
        data["obs"] = (("member", "period", "observable"), obs, {"long_name": "stroboscopic observables"})
        for k, (name, u) in enumerate(zip(names, units)):
            key = name if name not in data and name not in coords else f"obs_{name}"
            data[key] = (("member", "period"), obs[:, :, k], {"units": u, "long_name": f"observable {name}"})
        if "final" in f:
            n = xc.size
            data["h"] = (("member", xname), f["final/h"][:m, :n], {"units": "h0", "long_name": "final h"})
            data["v"] = (("member", f"{xname}_face"), f["final/v"][:m, :n],
                         {"units": "sqrt(g h0)", "long_name": "final v"})
        attrs = {}
        for k, v in f.attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            elif isinstance(v, np.ndarray) and v.dtype.kind in "OS":
                v = [_dec(s) for s in v]
            elif isinstance(v, np.generic):
                v = v.item()
            attrs[k] = v
    # the verdicts first: a Dataset's repr shows its first and last few variables only
    first = ("verdict", "verdict_code")
    data = {**{k: data[k] for k in first if k in data}, **{k: v for k, v in data.items() if k not in first}}
    return xr.Dataset(data_vars=data, coords=coords, attrs={**attrs, **(extra_attrs or {})})


# ------------------------------------------------------------------ files of states (vibsand.io.orbit_io)
def write_states_file(f, *, fmt: str, orbits, U, t, verdicts, attrs: dict | None = None) -> None:
    """The member layout for states U (K, n) of `orbits` into the new, open h5py File `f` (vibsand.io.orbit_io)."""
    from vibsand.sim.params import SPECS
    from vibsand.vocabulary import VERDICTS

    U = np.atleast_2d(np.asarray(U, dtype=np.float64))
    k = U.shape[0]
    n = orbits[0].cells
    a = f.attrs
    a["format"] = fmt
    a["format_version"] = 1
    a["n_members"] = k
    a["verdict_names"] = list(VERDICTS)
    a["effect_names"] = list(EFFECT_NAMES)
    a["status_names"] = json.dumps({str(c): v for c, v in STATUS_NAMES.items()})
    a["strobe_phase"] = orbits[0].strobe_phase
    for key, val in (attrs or {}).items():
        a[key] = val
    g = f.create_group("members")
    gp = g.create_group("params")
    for name, spec in SPECS.items():
        d = gp.create_dataset(name, data=np.array([o.params.get(name, spec.default) for o in orbits]))
        d.attrs["unit"] = spec.unit
        d.attrs["doc"] = spec.doc
    o0 = orbits[0]
    g.create_dataset("cells", data=np.full(k, n, dtype=np.int32))
    g.create_dataset("effects", data=np.full(k, effect_mask(o0.effects.enabled), dtype=np.int32)).attrs["bits"] = \
        list(EFFECT_NAMES)
    for name, val in (("geometry", o0.effects.geometry), ("boundary", o0.effects.boundary),
                      ("drive", o0.drive), ("precision", "float64"), ("ic_kind", "given")):
        g.create_dataset(name, data=np.array([val.encode()] * k, dtype=_STR))
    g.create_dataset("seed", data=np.zeros(k, dtype=np.int64))
    g.create_dataset("done", data=np.ones(k, dtype=np.uint8))
    g.create_dataset("status", data=np.zeros(k, dtype=np.int32))
    codes = np.array([VERDICTS.index(v) if v in VERDICTS else -1 for v in verdicts], dtype=np.int8)
    g.create_dataset("verdict", data=codes).attrs["names"] = list(VERDICTS)
    gf = f.create_group("final")
    h, v = zip(*(o.unpack(u) for o, u in zip(orbits, U)))
    gf.create_dataset("h", data=np.array(h))
    gf.create_dataset("v", data=np.array(v))
    gf.create_dataset("t", data=np.broadcast_to(np.asarray(t, dtype=np.float64), (k,)))


def _pairs(z) -> np.ndarray:
    z = np.asarray(z, dtype=complex)
    return np.stack([z.real, z.imag], axis=-1)


def put_shoot(f, orbit, result, top: int) -> None:
    """The group ``/shoot`` of a shoot file: residuals, multipliers, neutral, and the Newton run's attributes."""
    fl = result.floquet
    g = f.create_group("shoot")
    g.create_dataset("residuals", data=np.asarray(result.residuals, dtype=np.float64))
    g.create_dataset("multipliers", data=_pairs(fl.multipliers[:top]))
    g.create_dataset("neutral", data=_pairs([fl.neutral])[0])
    for key, val in dict(converged=int(result.converged), iterations=int(result.iterations),
                         max_multiplier=fl.max_multiplier, stable=int(fl.stable), amplitude=result.amplitude,
                         periods=orbit.periods, reason=result.reason).items():
        g.attrs[key] = val


def put_branch(f, orbit, branch, k: int) -> None:
    """A branch file's own datasets (values, amplitude, stable, multipliers, base_params, bifurcations)."""
    import h5py

    pts = branch.points
    f.attrs["param"] = branch.param
    f.attrs["stop_reason"] = branch.stop_reason
    f.create_dataset("values", data=branch.values).attrs["param"] = branch.param
    f.create_dataset("amplitude", data=branch.amplitude)
    f.create_dataset("stable", data=branch.stable.astype(np.uint8))
    f.create_dataset("max_multiplier", data=np.array([p.floquet.max_multiplier for p in pts]))
    f.create_dataset("multipliers", data=np.array([_pairs(p.floquet.multipliers[:k]) for p in pts]))
    f.create_dataset("arclength", data=np.array([p.s for p in pts]))
    gb = f.create_group("base_params")
    for name, val in orbit.params.items():
        gb.create_dataset(name, data=float(val))
    g = f.create_group("bifurcations")
    bif = branch.bifurcations
    g.create_dataset("param", data=np.array([b["param"] for b in bif], dtype=np.float64))
    g.create_dataset("kind", data=np.array([b["kind"] for b in bif], dtype=object),
                     dtype=h5py.string_dtype())
    g.create_dataset("amplitude", data=np.array([b["amplitude"] for b in bif], dtype=np.float64))
    mult = [b["multiplier"] if isinstance(b["multiplier"], list) else [np.nan, np.nan] for b in bif]
    g.create_dataset("multiplier", data=np.array(mult, dtype=np.float64).reshape(len(bif), 2))


def read_branch_file(f) -> dict:
    """A branch file's datasets: param, values, amplitude, stable, max_multiplier, bifurcations
    (list of {param, kind, amplitude}), base_params, stop_reason
    (max_multiplier and the bifurcations' amplitude: None and NaN where a file lacks them)."""
    g = f["bifurcations"]
    kinds = [_dec(k) for k in g["kind"][()]]
    bp = g["param"][()]
    ba = g["amplitude"][()] if "amplitude" in g else np.full(len(kinds), np.nan)
    return dict(param=_dec(f.attrs["param"]), values=f["values"][()], amplitude=f["amplitude"][()],
                stable=f["stable"][()].astype(bool),
                max_multiplier=f["max_multiplier"][()] if "max_multiplier" in f else None,
                base_params={k: float(f["base_params"][k][()]) for k in f["base_params"]},
                stop_reason=_dec(f.attrs.get("stop_reason", "")),
                bifurcations=[dict(param=float(p), kind=k, amplitude=float(a)) for p, k, a in zip(bp, kinds, ba)])


def put_fold(f, orbit, curve, k: int) -> None:
    """A fold file's own datasets: values, values2 (the two parameters), amplitude, stable,
    max_multiplier, multipliers, arclength, sigma, c2, base_params and the group cusps."""
    pts = curve.points
    for key, val in (("kind", curve.kind), ("param", curve.param), ("param2", curve.param2),
                     ("stop_reason", curve.stopped), ("launches", int(curve.launches))):
        f.attrs[key] = val
    f.create_dataset("values", data=np.array([p.a for p in pts])).attrs["param"] = curve.param
    f.create_dataset("values2", data=np.array([p.b for p in pts])).attrs["param"] = curve.param2
    f.create_dataset("amplitude", data=np.array([p.amplitude for p in pts]))
    f.create_dataset("stable", data=np.array([p.stable for p in pts], dtype=np.uint8))
    f.create_dataset("max_multiplier", data=np.array([p.floquet.max_multiplier for p in pts]))
    f.create_dataset("multipliers", data=np.array([_pairs(p.floquet.multipliers[:k]) for p in pts]))
    f.create_dataset("arclength", data=np.array([p.s for p in pts]))
    f.create_dataset("sigma", data=np.array([p.sigma for p in pts]))
    f.create_dataset("c2", data=np.array([p.c2 for p in pts]))
    gb = f.create_group("base_params")
    for name, val in orbit.params.items():
        gb.create_dataset(name, data=float(val))
    g = f.create_group("cusps")
    g.create_dataset("param", data=np.array([c["param"] for c in curve.cusps], dtype=np.float64))
    g.create_dataset("param2", data=np.array([c["param2"] for c in curve.cusps], dtype=np.float64))
    g.create_dataset("extrapolated", data=np.array([bool(c.get("extrapolated")) for c in curve.cusps], dtype=np.uint8))


def read_fold_file(f) -> dict:
    """A fold file's datasets: kind, param, param2, values, values2, amplitude, stable, max_multiplier,
    c2, base_params, stop_reason, cusps (list of {param, param2, extrapolated})."""
    g = f["cusps"]
    cusps = [dict(param=float(a), param2=float(b), extrapolated=bool(e))
             for a, b, e in zip(g["param"][()], g["param2"][()], g["extrapolated"][()])]
    return dict(kind=_dec(f.attrs["kind"]), param=_dec(f.attrs["param"]), param2=_dec(f.attrs["param2"]),
                values=f["values"][()], values2=f["values2"][()], amplitude=f["amplitude"][()],
                stable=f["stable"][()].astype(bool), max_multiplier=f["max_multiplier"][()], c2=f["c2"][()],
                base_params={k: float(f["base_params"][k][()]) for k in f["base_params"]},
                stop_reason=_dec(f.attrs.get("stop_reason", "")), cusps=cusps)
