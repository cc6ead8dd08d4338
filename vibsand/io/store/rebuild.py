"""Mending a run file whose members are sound but whose layout is not: :func:`scene_rows_differ` (do the rows made
from the scene still match it?) and :func:`rebuild_keeping_members` (the file made again from its scene, every
done member whose rows match their digest copied in). ``vibsand verify --repair`` uses both.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.digest import DIGEST, DONE, digest_datasets
from vibsand.io.store.runfile import Store
from vibsand.io.store.schema import group_codes, member_rows
from vibsand.io.writer import move_into_place
from vibsand.sim.params import SPECS

__all__ = ["scene_rows_differ", "rebuild_keeping_members"]


#: the member rows a run writes (a member run again rewrites them); every other member row comes from the scene
_RESULT_ROWS = ("members/done", "members/digest", "members/status", "members/steps", "members/verdict")


def scene_rows_differ(f, scene) -> list:
    """The member datasets of the open run file `f` whose rows are made from the scene at creation (parameters,
    seeds, grid, structure: a member run again does not rewrite them) and no longer read or no longer equal what
    the scene makes. [] when every one is intact."""
    mem = scene.members
    want = {f"members/params/{n}": np.asarray(mem.params[n]) for n in SPECS}
    for name, val in member_rows(mem, group_codes(mem)).items():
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
