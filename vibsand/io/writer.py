"""One writer for every file vibsand creates: run outputs, shoot files, branch files, any state file.

Every new file is made the same way, whatever the command:

* :func:`check_name`: an empty or odd output name (white space only, a control character, a folder,
  a name vibsand keeps for its lock, journal or temporary files) is refused before any compute;
* :class:`Claim`: the output's lock (``OUT.lock``, vibsand.io.outpath.OutputLock) is taken before
  the computation starts and held until the file is in place, so a second writer to the same name
  is refused at once; the existing file's inode is probed (another process holding it for writing,
  under this or any other name, e.g. a hard link: refused; HDF5's flock or vibsand's own record lock
  on the inode, which holds with HDF5_USE_FILE_LOCKING=FALSE too) and then held with a shared ``flock``
  and a read record lock for the claim's life, so no in-place writer (a run resuming it, HDF5's
  exclusive lock) can start on it meanwhile; an existing file is replaced only with ``--overwrite``, never when it is one of
  the command's own inputs;
* :func:`build_image`: the HDF5 file is built in memory (HDF5's core driver, no backing store), so
  HDF5 itself never writes to the disk while a file is created; a run file gets its rescue block
  (vibsand.io.rescue: scene and device, readable without HDF5) in the HDF5 user block at its start;
* :func:`publish`: the image is written to a temporary file ``.NAME.tmp-PID`` beside the output
  by plain ``write`` calls, ``fsync``'ed, renamed over the output and the folder ``fsync``'ed. A
  full disk, a file-size limit or a quota (ENOSPC, EFBIG, EDQUOT, EIO) and a MemoryError become a
  :class:`vibsand.io.errors.StoreError` (one line, exit 1); a path that cannot be written an
  InputError (exit 2). The temporary file is removed on every failure, KeyboardInterrupt included.

``vibsand.io.store.Store.create`` (run outputs) and ``vibsand.io.orbit_io.write_states`` (every
state file) go through here; no other code creates an HDF5 file (tests/test_writer.py checks).
"""
from __future__ import annotations

import errno
import itertools
import os
import re
import stat
from pathlib import Path

from vibsand.errors import InputError
from vibsand.io.errors import StoreError, errno_of, reason
from vibsand.io.outpath import OutputLock, check_kind, open_or_refuse
from vibsand.io.rescue import block_size

__all__ = ["check_name", "Claim", "build_image", "publish", "move_into_place", "inode_writer", "hold_for_writing",
           "temp_path", "FULL_ERRNOS"]

#: errno values that mean "the device (or a limit) cannot take the data", not "the path is wrong"
FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO}
#: what vibsand keeps beside an output: OUT.lock, OUT.journal
RESERVED_SUFFIXES = (".lock", ".journal")
_TEMP = re.compile(r"^\..*\.tmp-\d+$")
_counter = itertools.count()


def temp_path(path) -> Path:
    """The temporary name a new file is written under before its rename: ``.NAME.tmp-PID`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def check_name(path, field: str = "-o") -> Path:
    """The output name as a Path, or InputError for an empty or odd one (checked before any compute)."""
    if path is None:
        raise InputError(field, path, "must be a file name")
    s = os.fspath(path)
    if isinstance(s, bytes):  # pragma: no cover - the command line gives str
        s = os.fsdecode(s)
    if not s.strip():
        raise InputError(field, s, "must be a file name (it is empty)")
    if s != s.strip():
        raise InputError(field, s, "begins or ends with white space; give the name without it")
    if any(ord(c) < 32 or ord(c) == 127 for c in s):
        raise InputError(field, s, "contains a control character (a newline, a tab, ...); give a plain file name")
    if s.endswith(("/", os.sep)):
        raise InputError(field, s, "ends with a '/': give the name of a file, not of a folder")
    name = Path(s).name
    if name in ("", ".", ".."):
        raise InputError(field, s, "names a folder, not a file")
    try:
        n = len(os.fsencode(name))
    except UnicodeError:
        raise InputError(field, s, "cannot be encoded as a file name here") from None
    if n > 200:
        raise InputError(field, s, f"its file name is {n} bytes long; at most 200 (the lock and temporary files "
                         "beside it need room for their suffixes)")
    if name.endswith(RESERVED_SUFFIXES) or _TEMP.match(name):
        raise InputError(field, s, "ends like the lock (.lock), journal (.journal) or temporary files (.NAME.tmp-PID) "
                         "that vibsand keeps beside an output; choose another name")
    return Path(s)


def _ident(st) -> tuple | None:
    return None if st is None else (st.st_dev, st.st_ino)


def _lstat(path):
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None


# ------------------------------------------------------------------ the inode's own lock (OFD record locks)
# HDF5 locks a file it opens with flock (exclusive for writing), but not where HDF5_USE_FILE_LOCKING=FALSE (or on a
# filesystem without flock), and a name's OUT.lock does not see another name of the same file (a hard link). So
# vibsand also holds an open-file-description record lock on the inode itself: a write lock while a run writes
# the file (vibsand.io.store.Store), a read lock while a Claim may replace it. These locks are independent of
# flock (HDF5's lock is never in their way) and belong to one open file, not to a process (closing another
# descriptor of the file, as HDF5 does, keeps them).
_FLOCK = "hhqqi4x"   # struct flock on Linux: l_type, l_whence, l_start, l_len, l_pid


def _ofd(fd, ltype, probe: bool = False) -> bool:
    """Take (probe False) an OFD lock of `ltype` (fcntl.F_RDLCK or F_WRLCK) on the whole file open as `fd`,
    without waiting: True if granted. probe True: only ask whether another open file holds a conflicting lock
    (True: one does). Where OFD locks do not exist (not Linux, an old kernel, a filesystem without record
    locks), take: True, probe: False."""
    import fcntl
    import struct

    cmd = getattr(fcntl, "F_OFD_GETLK" if probe else "F_OFD_SETLK", None)
    if cmd is None:  # pragma: no cover - not Linux
        return not probe
    try:
        got = fcntl.fcntl(fd, cmd, struct.pack(_FLOCK, ltype, os.SEEK_SET, 0, 0, 0))
    except OSError as e:
        if e.errno in (errno.EAGAIN, errno.EACCES) and not probe:
            return False
        if e.errno in (errno.EINVAL, errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):  # pragma: no cover
            return not probe
        raise
    return struct.unpack(_FLOCK, got)[0] != fcntl.F_UNLCK if probe else True


def hold_for_writing(path, ident=None, field: str = "output") -> int:
    """A descriptor of the file at `path` that holds the inode's write lock (see above) until it is closed:
    taken by a run before it writes the file, so that no second writer (another run through a hard link, a
    shoot with --overwrite) can start on the same inode, HDF5's file locking on or off. `ident`: the (dev, ino)
    the caller has open; InputError where the path no longer names it or another process holds the inode."""
    import fcntl

    fd = open_or_refuse(path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC, field,
                        "cannot be opened for writing ({reason})")
    try:
        st = os.fstat(fd)
        if ident is not None and (st.st_dev, st.st_ino) != tuple(ident):
            raise InputError(field, str(path), "was replaced by another program while vibsand opened it; try again")
        if not _ofd(fd, fcntl.F_WRLCK):
            raise InputError(field, str(path), _in_use_line("it"))
    except BaseException:
        os.close(fd)
        raise
    return fd


def inode_writer(path) -> bool:
    """Does another process hold the regular file at `path` for writing (an exclusive flock on its inode:
    HDF5's lock of a file open for writing; or vibsand's own write lock on the inode, which holds with HDF5's
    file locking off), under this name or any other? Only looks."""
    import fcntl

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        if _ofd(fd, fcntl.F_RDLCK, probe=True):   # a write lock conflicts with a read lock: a writer holds it
            return True
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            return e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)
        return False
    finally:
        os.close(fd)  # closing the descriptor drops the probe's lock


def _in_use_line(kind: str) -> str:
    return (f"{kind} is open for writing in another process (a vibsand run on it, under this name or another "
            "one such as a hard link?): wait for it to end or choose another -o; --overwrite does not replace a "
            "file in use")


class Claim:
    """The right to create `path`: taken before any compute, held until the finished file is in place.

    ``Claim(path, overwrite=..., field="-o", sources=[input files]).acquire()``, then ``write(fill)``
    (fill(f) fills a new, open h5py File), then ``release()`` (or use it as a context manager).
    """

    def __init__(self, path, *, overwrite: bool = False, field: str = "-o", sources=()):
        self.path = path
        self.overwrite = overwrite
        self.field = field
        self.sources = [s for s in sources if s is not None]
        self.lock = None
        self._fd = None       # a shared flock on the inode of the file this claim may replace
        self.expect = None    # (dev, ino) of what is at the path (None: nothing), checked again before the rename

    def acquire(self) -> Claim:
        """Claim the output before any compute (refused: an odd name, an input, an existing file without
        overwrite, a file another process writes); returns self."""
        path = self.path = check_name(self.path, self.field)
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise InputError(self.field, str(path), "its folder does not exist")
        if not os.access(parent, os.W_OK):
            raise InputError(self.field, str(path), "its folder is not writable")
        check_kind(path, self.overwrite, self.field)
        self.lock = OutputLock(path, field=self.field).acquire()
        try:
            st = check_kind(path, self.overwrite, self.field)   # again, now that no other vibsand run can change it
            if st is not None and stat.S_ISREG(st.st_mode):
                self._check_sources(path, st)
                self._hold_inode(path, st)
                if not self.overwrite:
                    raise InputError(self.field, str(path), "exists; pass --overwrite to replace it or choose "
                                     "another name")
            self.expect = _ident(st)
        except BaseException:
            self.release()
            raise
        return self

    def _check_sources(self, path, st) -> None:
        for src in self.sources:
            try:
                s = os.stat(src)
            except (OSError, ValueError):
                continue
            if (s.st_dev, s.st_ino) == (st.st_dev, st.st_ino):
                raise InputError(self.field, str(path), f"is the input {src} itself (the same file): write to "
                                 "another file; replacing the file being read is never done, not even with "
                                 "--overwrite")

    def _hold_inode(self, path, st) -> None:
        import fcntl

        try:
            fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as e:
            if self.overwrite:  # unreadable but replaceable (the rename needs only the folder)
                return
            raise InputError(self.field, str(path), f"exists and cannot be examined ({e.strerror}); pass "
                             "--overwrite to replace it") from None
        try:
            now = os.fstat(fd)
            if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                raise InputError(self.field, str(path), "was replaced by another program while vibsand looked at "
                                 "it; try again")
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise InputError(self.field, str(path), _in_use_line("it")) from None
                raise InputError(self.field, str(path), f"cannot be locked ({e.strerror})") from None
            if not _ofd(fd, fcntl.F_RDLCK):   # a run writes the inode (HDF5's file locking off): never replaced
                raise InputError(self.field, str(path), _in_use_line("it"))
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd

    def write(self, fill) -> tuple:
        """Build the file in memory with fill(f), then publish it over the path. Returns its (dev, ino)."""
        if self.lock is None:
            raise RuntimeError("Claim.write before acquire")  # pragma: no cover - a programming error
        image = build_image(fill, self.path, field=self.field)
        return publish(self.path, image, field=self.field, expect=self.expect)

    def release(self) -> None:
        """Give the claim up (its locks released)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)
        if self.lock is not None:
            lk, self.lock = self.lock, None
            lk.release()

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _creation_error(e, path, field):
    """The error a failed creation of `path` raises: StoreError (exit 1) for a full disk, a limit or memory;
    InputError (exit 2) for a path that cannot be written."""
    if isinstance(e, MemoryError):
        return StoreError(f"creating {path} failed: out of memory" + (f" ({e})" if str(e) else ""), resumable=False)
    if errno_of(e) in FULL_ERRNOS:
        return StoreError(f"creating {path} failed: {reason(e)}", resumable=False)
    if isinstance(e, OSError) and getattr(e, "errno", None):
        return InputError(field, str(path), f"cannot be created: {e.strerror or e}")
    return StoreError(f"creating {path} failed: {reason(e)}", resumable=False)


def build_image(fill, path="file", *, field: str = "-o", head: bytes = b"") -> bytes:
    """The bytes of a new HDF5 file that fill(f) fills, built in memory: nothing touches the disk.

    head: bytes to put in the file's HDF5 user block (HDF5 never reads it), e.g. vibsand.io.rescue's record; the
    block is vibsand.io.rescue.block_size(head) bytes, the superblock follows it. Empty: no user block."""
    import h5py

    ub = block_size(head) if head else 0
    name = f"vibsand-image-{os.getpid()}-{next(_counter)}"
    try:
        f = h5py.File(name, "w", driver="core", backing_store=False, userblock_size=ub)
    except (OSError, RuntimeError, ValueError, MemoryError) as e:
        raise _creation_error(e, path, field) from None
    try:
        fill(f)
        f.flush()
        # the core driver's image starts at the superblock: the user block is put in front of it here
        return head.ljust(ub, b"\0") + f.id.get_file_image() if ub else f.id.get_file_image()
    except (OSError, RuntimeError, MemoryError) as e:
        raise _creation_error(e, path, field) from None
    finally:
        try:
            f.close()
        except Exception:  # noqa: BLE001 - an in-memory file: closing it cannot lose anything
            pass


def _write_all(fd, data) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _fsync_fd(fd) -> None:
    os.fsync(fd)


def _fsync_dir(d) -> None:
    fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def publish(path, image: bytes, *, field: str = "-o", expect=None) -> tuple:
    """Write `image` to ``.NAME.tmp-PID``, fsync it, rename it over `path` and fsync the folder.

    `expect`: the (dev, ino) at the path when the caller checked it (None: nothing was there); if the path
    changed since, nothing is replaced. Returns the new file's (dev, ino). The temporary file is removed on
    every failure."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    tmp = temp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except (OSError, MemoryError) as e:
        raise _creation_error(e, path, field) from None
    made = None
    try:
        try:
            _write_all(fd, image)
            _fsync_fd(fd)
            made = os.fstat(fd)
        finally:
            os.close(fd)
        now = _ident(_lstat(path))
        if now != expect:
            raise InputError(field, str(path), ("was created" if expect is None else "was replaced" if now else
                                                "was removed") + " by another program while vibsand worked on it: "
                             "left as it is; run again")
        os.replace(tmp, path)
        try:
            _fsync_dir(parent)
        except OSError:  # pragma: no cover - a filesystem without directory fsync
            pass
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, (OSError, MemoryError)) and not isinstance(e, InputError):
            if isinstance(e, StoreError):
                raise
            raise _creation_error(e, path, field) from None
        raise
    return made.st_dev, made.st_ino


def move_into_place(tmp, path, *, field: str = "output", expect=None) -> None:
    """Rename the finished file `tmp` (written and closed by the caller) over `path`: fsync it, check that the path
    still holds `expect` (its (dev, ino) when the caller looked), rename, fsync the folder. `tmp` is removed if
    anything fails."""
    tmp, path = Path(tmp), Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        try:
            _fsync_fd(fd)
        finally:
            os.close(fd)
        now = _ident(_lstat(path))
        if now != expect:
            raise InputError(field, str(path), "was replaced by another program while vibsand rebuilt it: left as it "
                             "is; run again")
        os.replace(tmp, path)
        _fsync_dir(parent)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and not isinstance(e, InputError):
            raise _creation_error(e, path, field) from None
        raise
