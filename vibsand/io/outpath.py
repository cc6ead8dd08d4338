"""The output path of a run: one writer at a time, and only ever a regular file.

* :class:`OutputLock`: an exclusive ``flock`` on ``OUT.lock`` beside the output, taken before the
  output path is looked at and held until the run ends. A second run on the same output is refused
  at once (one line, exit 2), whatever the timing: two runs started at the same instant race for the
  lock, and the kernel gives it to exactly one. The lock file is removed when the run ends; a lock
  taken on a lock file that was removed meanwhile is dropped and taken again on the new one, so two
  holders never exist (the inode is checked after the lock is granted).
* :func:`check_kind`: the output path must be absent or a regular file. FIFOs, character and block
  devices, sockets and directories are refused before anything opens them (``os.lstat`` only: a FIFO
  is never opened, so a run cannot hang on it), with ``--overwrite`` too. A symbolic link is never
  written through: without ``--overwrite`` it is refused, with ``--overwrite`` the link itself is
  replaced by the new file and the file it points to is left alone.
"""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from vibsand.errors import InputError

__all__ = ["OutputLock", "check_kind", "lock_path", "kind_name", "held_by", "check_input", "read_input",
           "open_or_refuse", "SCENE_MAX_BYTES"]

#: the largest scene file read (a scene of 10^5 tabulated members is about 5 MB of TOML)
SCENE_MAX_BYTES = 16 << 20

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a directory"))


def lock_path(path) -> Path:
    """The lock file beside the output `path` (``<name>.lock``)."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


def kind_name(mode: int) -> str | None:
    """'a FIFO (named pipe)', ... for a mode that is not a regular file or a link; None otherwise."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return None


def check_kind(path, overwrite: bool, field: str = "output") -> os.stat_result | None:
    """The lstat of the output path (None: absent); InputError for anything but a regular file or,
    with --overwrite, a symbolic link (which is then replaced, never followed)."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as e:
        raise InputError(field, str(path), f"cannot be examined: {e.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(field, str(path), "is a directory")
    what = kind_name(st.st_mode)
    if what is not None:
        raise InputError(field, str(path), f"is {what}, not a regular file: vibsand writes only regular files "
                         "and never replaces anything else, not even with --overwrite")
    if stat.S_ISLNK(st.st_mode) and not overwrite:
        raise InputError(field, str(path), "is a symbolic link: vibsand does not write through links; give the "
                         "path of the file it points to, or pass --overwrite to replace the link itself (the file "
                         "it points to is left alone)")
    return st


def _not_regular(field, path, mode):
    what = kind_name(mode) or "not a regular file"
    return InputError(field, str(path), f"is {what}, not a regular file: vibsand reads only regular files "
                      "(a FIFO or a device would be read without end)")


def check_input(path, field: str = "file") -> os.stat_result:
    """The stat of an input file (links followed); InputError unless it is a regular file. Never opens it, so a
    FIFO cannot block and /dev/zero is never read."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(field, str(path), "does not exist") from None
    except (OSError, ValueError) as e:
        raise InputError(field, str(path), f"cannot be examined: {getattr(e, 'strerror', None) or e}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(field, str(path), "is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise _not_regular(field, path, st.st_mode)
    return st


def open_or_refuse(path, flags: int, field: str, failure: str) -> int:
    """The descriptor ``os.open(path, flags)``, or InputError(field, path, `failure`) with the system's reason
    put in for ``{reason}`` (``"cannot be read: {reason}"``)."""
    try:
        return os.open(path, flags)
    except OSError as e:
        raise InputError(field, str(path), failure.format(reason=e.strerror or e)) from None


def read_input(path, field: str = "file", max_bytes: int | None = None) -> bytes:
    """The bytes of the regular file `path`, at most `max_bytes` (InputError beyond, or for anything else than a
    regular file: opened without blocking and checked on the open descriptor, so a FIFO swapped in after the
    check cannot hang the read). max_bytes: SCENE_MAX_BYTES unless given."""
    max_bytes = SCENE_MAX_BYTES if max_bytes is None else int(max_bytes)
    check_input(path, field)
    fd = open_or_refuse(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC, field, "cannot be read: {reason}")
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _not_regular(field, path, st.st_mode)
        if st.st_size > max_bytes:
            raise InputError(field, str(path), f"is {st.st_size} bytes; at most {max_bytes} are read")
        chunks, n = [], 0
        while True:
            b = os.read(fd, min(1 << 20, max_bytes + 1 - n))
            if not b:
                break
            chunks.append(b)
            n += len(b)
            if n > max_bytes:
                raise InputError(field, str(path), f"is more than {max_bytes} bytes; at most {max_bytes} are read")
        return b"".join(chunks)
    except OSError as e:
        raise InputError(field, str(path), f"cannot be read: {e.strerror or e}") from None
    finally:
        os.close(fd)


class OutputLock:
    """An exclusive lock on ``OUT.lock``: ``acquire()`` or InputError; ``release()`` removes it."""

    def __init__(self, path, field: str = "output"):
        self.path = Path(path)
        self.lock = lock_path(self.path)
        self.field = field
        self.fd = None

    def acquire(self) -> OutputLock:
        """Take the lock (InputError naming the field where another process holds it); returns self."""
        import fcntl

        for _ in range(20):
            try:
                fd = os.open(self.lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
            except OSError as e:
                if e.errno == errno.ELOOP:
                    raise InputError(self.field, str(self.path), f"its lock file {self.lock} is a symbolic link; "
                                     "remove it") from None
                if e.errno in (errno.ENOENT, errno.ENOTDIR):
                    raise InputError(self.field, str(self.path), f"cannot be created: {e.strerror}") from None
                what = "cannot be created" if not self.path.exists() else "exists but cannot be opened for writing"
                raise InputError(self.field, str(self.path), f"{what} ({e.strerror}; lock file {self.lock})") from None
            try:
                st = os.fstat(fd)
                if not stat.S_ISREG(st.st_mode):
                    raise InputError(self.field, str(self.path), f"its lock file {self.lock} is "
                                     f"{kind_name(st.st_mode) or 'not a regular file'}; remove it")
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as e:
                    if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                        raise InputError(self.field, str(self.path), f"cannot be locked ({e.strerror}; lock file "
                                         f"{self.lock})") from None
                    pid = _read_pid(fd)
                    raise InputError(self.field, str(self.path), "is being written by another vibsand run"
                                     + (f" (pid {pid})" if pid else "") + ": wait for it to end or choose another -o"
                                     ) from None
                try:  # the lock file may have been removed (its holder ended) between open and flock
                    now = os.stat(self.lock, follow_symlinks=False)
                except FileNotFoundError:
                    now = None
                if now is None or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                    os.close(fd)
                    fd = None
                    continue
            except BaseException:
                if fd is not None:
                    os.close(fd)
                raise
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self.fd = fd
            return self
        raise InputError(self.field, str(self.path), f"its lock file {self.lock} keeps changing; is another program "
                         "removing it?")  # pragma: no cover - 20 lost races in a row

    def release(self) -> None:
        """Release the lock (nothing where it is not held)."""
        if self.fd is None:
            return
        fd, self.fd = self.fd, None
        try:
            st, now = os.fstat(fd), os.stat(self.lock, follow_symlinks=False)
            if (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino):
                os.unlink(self.lock)  # still holding the lock: a waiter that opened it retries on a new file
        except OSError:
            pass
        finally:
            os.close(fd)

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def held_by(path) -> int | None:
    """The pid of the vibsand run that holds the output's lock (0 if unknown), or None when none does.
    Only looks: the lock file is neither created nor locked for longer than the test."""
    import fcntl

    try:
        fd = os.open(lock_path(path), os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return _read_pid(fd) or 0
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read_pid(fd) -> int | None:
    try:
        s = os.pread(fd, 32, 0).decode().strip()
        return int(s) if s else None
    except (OSError, ValueError, UnicodeDecodeError):
        return None
