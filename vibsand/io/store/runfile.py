"""The HDF5 output of a run: created whole at the start, filled batch by batch, resumable.

:class:`Store`: the open run file, written under the run's lock (vibsand.io.store.opening.open_output creates
or resumes one). The layout is documented in docs/hdf5.md (vibsand.io.store.schema makes it). How the file
stays usable when the process dies:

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

import errno as _errno
import json
import os
from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.batch import BatchResult
from vibsand.io.digest import digest_datasets, digests, seal
from vibsand.io.errors import StoreError, reason
from vibsand.io.rescue import record
from vibsand.io.store.labels import label
from vibsand.io.store.schema import chunk_bytes, member_rows, now_utc, run_file_fill
from vibsand.io.writer import build_image, hold_for_writing, publish
from vibsand.sim.params import SPECS

__all__ = ["Store", "put_pad", "RESERVE_BYTES", "FSIZE_RESERVE_BYTES", "FSIZE_TIGHT_BYTES"]

#: free space kept beyond what a write adds (HDF5 metadata, chunk index, session records)
RESERVE_BYTES = 1 << 20
#: the same under a file-size limit (ulimit -f), where the growth of the file itself is measured
FSIZE_RESERVE_BYTES = 64 << 10
#: what a write adds beyond its compressed chunks (chunk-index nodes, attributes, the finish's labels and session
#: record: 2.4 KB measured at the finish of a 24-member run), where the room left is tight
FSIZE_TIGHT_BYTES = 16 << 10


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
    """An open output file. Use :func:`vibsand.io.store.open_output` to create or resume one."""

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
        path = Path(path)
        try:
            before = os.lstat(path)
            expect = (before.st_dev, before.st_ino)
        except FileNotFoundError:
            expect = None
        layout = run_file_fill(scene, device, command)   # every group, dataset and attribute (vibsand.io.store.schema)

        def fill(f):
            layout(f)
            label(f)  # dimension scales, coordinates and units for netCDF readers (see label)
            seal(f)   # the digest of everything but the members' rows, checked by vibsand verify

        # built in memory, then written in one piece by the one writer of every vibsand file (vibsand.io.writer):
        # HDF5 never meets a full disk or a file-size limit while the file is created
        # with the rescue block (vibsand.io.rescue) in front: the scene survives damage to the HDF5 metadata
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
            for name, val in member_rows(mem, groups, round_).items():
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

    def _reserve(self, nbytes: int = 0, res: BatchResult | None = None) -> None:
        """StoreError unless the device has room for `nbytes` (uncompressed) plus RESERVE_BYTES.

        Called before anything is written, so a full disk stops the run with the file as it was at
        the last flush: it still opens, and a rerun resumes it once there is space. Under a file-size
        limit (ulimit -f) the need is first twice the growth measured on the last batch; where that does
        not fit, `res` (the batch's results) is compressed as HDF5 will store it (:func:`vibsand.io.store.schema.chunk_bytes`)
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
            need = int(1.1 * chunk_bytes(self.f, res)) + FSIZE_TIGHT_BYTES
        elif room < need and not nbytes:      # results, flags, the finish: a few KB of metadata and attributes
            need = FSIZE_TIGHT_BYTES
        if room < need:
            raise StoreError(f"writing {self.path} stopped before the file-size limit: the next write needs up to "
                             f"{need / 1e6:.3g} MB, the limit (ulimit -f) leaves {max(room, 0) / 1e6:.3g} MB "
                             f"({os.strerror(_errno.EFBIG)})")

    def write_batch(self, idx: np.ndarray, res: BatchResult) -> None:
        """Write one batch's computed arrays (rows `idx`, increasing, contiguous or not): observables, snapshots,
        final state, status, steps. Its verdicts are :meth:`write_results`'."""
        idx = np.asarray(idx, dtype=np.int64)
        sl = _rows(idx)
        f = self.f
        self.check_identity()
        raw = sum(np.asarray(v).nbytes for v in res.arrays().values())
        self._reserve(raw, res)
        self._batch0 = (_size(self.path), raw)

        def put(name, val):
            f[name][sl] = val

        def write():
            put("obs", res.obs)
            if res.snap_h is not None and "snapshots" in f:
                n = res.snap_h.shape[-1]
                put_pad(f["snapshots/h"], sl, res.snap_h, n)
                put_pad(f["snapshots/v"], sl, res.snap_v, n)
            if "final" in f:
                n = res.final_h.shape[-1]
                put_pad(f["final/h"], sl, res.final_h, n)
                put_pad(f["final/v"], sl, res.final_v, n)
                put("final/t", res.final_t)
            put("members/status", res.status)
            put("members/steps", res.steps)

        self._w(write)

    def write_results(self, idx, res: BatchResult) -> None:
        """Write the verdicts and metrics (and ramp results) of the classified result `res` of the members `idx`,
        flush, fsync (:meth:`mark_done` then marks them done)."""
        sl = _rows(np.asarray(idx, dtype=np.int64))
        f = self.f
        self._reserve()

        def write():
            f["members/verdict"][sl] = res.verdict
            for k, v in res.metrics.items():
                f[f"members/metrics/{k}"][sl] = v
            if res.ramp is not None and "ramp" in f:
                for k, v in res.ramp.items():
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
            f.attrs["finished_utc"] = now_utc()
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
