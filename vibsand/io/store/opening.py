"""Opening a run's output: :func:`open_output` creates it or reopens it to resume, under the output's lock and with
its journal; a file that no longer opens is rebuilt from the journal, a resumed one is checked member by member
(vibsand.io.verify). :func:`in_use`: is a file held open for writing by another process.
"""
from __future__ import annotations

import errno as _errno
import os
import stat
from pathlib import Path

from vibsand.errors import InputError
from vibsand.io.errors import errno_of, reason
from vibsand.io.journal import Journal, journal_path
from vibsand.io.outpath import OutputLock, check_kind, kind_name
from vibsand.io.store.layout import FORMAT
from vibsand.io.store.runfile import Store
from vibsand.io.verify import check_file, failed_members
from vibsand.io.writer import check_name, inode_writer

__all__ = ["open_output", "in_use"]


def open_output(path, scene, device: str, *, overwrite: bool = False, command: str = "") -> tuple[Store, bool]:
    """Create the output, or reopen it to resume. Returns (store, resumed); the store holds the output's
    lock (vibsand.io.outpath.OutputLock) and its journal (vibsand.io.journal) until it is closed.

    An existing file is resumed only if it was written by the same scene text on the same device; anything
    else is an InputError unless ``overwrite``. An existing file that no longer opens is rebuilt from its
    journal when the journal holds batches of this scene and device. A resumed file is checked member by
    member (vibsand.io.verify): members that fail are marked not done, so that the run computes them again.
    """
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

    # never resume into, or replace, a file another program is writing (under this name or another: its inode)
    if path.exists() and (inode_writer(path) or in_use(path)):
        raise InputError("output", str(path), "is open in another process (a run on it still going?): wait for "
                         "it to end or choose another -o" + ("; --overwrite does not replace a file in use"
                                                             if overwrite else ""))
    if path.exists() and not overwrite:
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
