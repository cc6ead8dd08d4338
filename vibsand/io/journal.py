"""The journal of a run: every committed batch, in its own immutable file, before the HDF5 file sees it.

``OUT.journal/`` beside the output holds one file per committed batch,
``members-I0-I1.npz`` (members I0..I1-1, or the subset listed in it). A batch's file is written
whole to a temporary name, fsync'ed, renamed into place and the directory fsync'ed, all before
the batch is written into the HDF5 file; after that it is never written again. It holds
everything the HDF5 file gets for those members, the classified :class:`vibsand.io.batch.BatchResult`
(observables, snapshots, final state, status, steps, verdict, metrics, ramp results), as NumPy
arrays, bit for bit, plus a key: the SHA-256 of the scene text and the device, and of the members'
parameters and seeds. A file whose key does
not match the run, or that does not read back (zip CRC), is ignored and removed.

A run, and a resume, first replays into the HDF5 file every journal batch whose members it does
not mark done; a resume of an output that no longer opens (HDF5 hit EFBIG/ENOSPC/EIO inside a
flush, or died there) rebuilds the HDF5 file from the scene and replays the journal into it. The
journal is removed once the HDF5 file is complete and fsync'ed. See docs/reliability.md.
"""
from __future__ import annotations

import hashlib
import io
import os
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np

from vibsand.io.batch import BatchResult
from vibsand.sim.params import SPECS

__all__ = ["Journal", "journal_path", "scene_key", "members_key"]

_NAME = re.compile(r"^members-(\d{10})-(\d{10})\.npz$")


def journal_path(path) -> Path:
    """The journal file beside the output `path` (``<name>.journal``)."""
    path = Path(path)
    return path.with_name(path.name + ".journal")


def scene_key(scene_text: str, device: str) -> str:
    """SHA-256 of the scene's text and the device: what a journal's entries are valid for."""
    return hashlib.sha256(f"{device}\0{scene_text}".encode()).hexdigest()


def members_key(scene, idx) -> str:
    """SHA-256 of the parameters, seeds and structural settings of members `idx` of `scene`."""
    idx = np.asarray(idx, dtype=np.int64)
    mem = scene.members
    h = hashlib.sha256(idx.tobytes())
    for name in SPECS:
        h.update(np.ascontiguousarray(mem.params[name][idx], dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mem.seeds[idx], dtype=np.int64).tobytes())
    keys = mem.group_keys()
    h.update(repr([keys[int(i)] for i in idx]).encode())
    return h.hexdigest()


def _fsync_fd(fd) -> None:
    os.fsync(fd)


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Journal:
    """The journal of the run whose output is `path`, for its scene text and device (see the module docstring)."""

    def __init__(self, path, scene_text: str, device: str):
        self.dir = journal_path(path)
        self.key = scene_key(scene_text, device)

    # -- writing -----------------------------------------------------------------------------
    def write(self, scene, idx, res: BatchResult) -> Path:
        """Make the classified result `res` of members `idx` durable in its own file (temporary name, fsync,
        rename, fsync of the dir). Its entries: ``idx``, ``key``, ``members_key``, ``verdict``, then
        ``res.<name>`` per array, ``metric.<name>`` per metric and ``ramp.<name>`` per ramp result."""
        idx = np.asarray(idx, dtype=np.int64)
        arrays = {"idx": idx, "key": np.array(self.key), "members_key": np.array(members_key(scene, idx)),
                  "verdict": np.asarray(res.verdict)}
        arrays.update({f"res.{k}": np.asarray(v) for k, v in res.arrays().items()})
        arrays.update({f"metric.{k}": np.asarray(v) for k, v in res.metrics.items()})
        arrays.update({f"ramp.{k}": np.asarray(v) for k, v in (res.ramp or {}).items()})
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        data = buf.getvalue()
        new_dir = not self.dir.is_dir()
        self.dir.mkdir(exist_ok=True)
        if new_dir:
            _fsync_dir(self.dir.parent)
        final = self.dir / f"members-{int(idx[0]):010d}-{int(idx[-1]) + 1:010d}.npz"
        tmp = self.dir / f".tmp-{os.getpid()}-{final.name}"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
            try:
                view = memoryview(data)
                while view:
                    n = os.write(fd, view)
                    view = view[n:]
                _fsync_fd(fd)
            finally:
                os.close(fd)
            os.replace(tmp, final)
            _fsync_dir(self.dir)
        except OSError:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        return final

    # -- reading -----------------------------------------------------------------------------
    def entries(self) -> list:
        """[(i0, i1, path)] of the journal's batch files, in member order."""
        if not self.dir.is_dir():
            return []
        out = []
        for p in self.dir.iterdir():
            m = _NAME.match(p.name)
            if m:
                out.append((int(m.group(1)), int(m.group(2)), p))
        return sorted(out)

    def load(self, scene, path: Path):
        """(idx, classified BatchResult) of one batch file, or None if it is not this run's or unreadable."""
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError):
            return None
        try:
            idx = d["idx"].astype(np.int64)
            if str(d["key"]) != self.key or idx.size == 0 or int(idx[-1]) >= scene.size:
                return None
            if str(d["members_key"]) != members_key(scene, idx):
                return None
        except (KeyError, ValueError, IndexError):
            return None
        pick = lambda pre: {k[len(pre):]: v for k, v in d.items() if k.startswith(pre)}  # noqa: E731
        try:
            res = BatchResult.from_arrays(pick("res."), verdict=d["verdict"], metrics=pick("metric."),
                                          ramp=pick("ramp.") or None)
        except (KeyError, TypeError):  # not a batch this version wrote
            return None
        return idx, res

    def matches(self, scene) -> bool:
        """Does the journal hold at least one readable batch of this scene and device?"""
        return any(self.load(scene, p) is not None for _, _, p in self.entries())

    def members(self) -> int:
        """How many members the journal holds (by file name)."""
        return sum(i1 - i0 for i0, i1, _ in self.entries())

    def discard(self, path: Path) -> None:
        """Remove the journal file `path`, if it is there."""
        try:
            path.unlink()
        except OSError:
            pass

    def remove(self) -> None:
        """Delete the journal (the HDF5 file is complete and durable)."""
        if self.dir.is_dir():
            shutil.rmtree(self.dir, ignore_errors=True)
            try:
                _fsync_dir(self.dir.parent)
            except OSError:
                pass
