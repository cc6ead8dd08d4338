"""What a failed write says: :class:`StoreError`, and one line for an OS or HDF5 error (:func:`reason`, :func:`errno_of`).

The lowest module of vibsand.io: the store (vibsand.io.store), its verifier (vibsand.io.verify) and the one writer
of new files (vibsand.io.writer) all report through it, so none of them needs another to name a failure.
"""
from __future__ import annotations

import re

__all__ = ["StoreError", "reason", "errno_of"]


class StoreError(OSError):
    """Writing the output failed (disk full, file gone, ...): not an input error.

    ``resumable``: the output exists and keeps the members finished so far (False when the file
    could not even be created).
    """

    def __init__(self, message: str, resumable: bool = True):
        super().__init__(message)
        self.resumable = resumable


def reason(e) -> str:
    """One line: HDF5's own 'error message' (e.g. 'No space left on device') and what it was doing."""
    s = getattr(e, "strerror", None) or str(e) or type(e).__name__
    m = re.search(r"error message = '([^']*)'", s)
    if m:
        head = s.split("(", 1)[0].strip()
        s = f"{m.group(1)} ({head})" if head else m.group(1)
    return " ".join(s.split())


def errno_of(e):
    """The errno of an OSError, or the one HDF5 names in its message ('errno = 28')."""
    if getattr(e, "errno", None):
        return e.errno
    m = re.search(r"errno = (\d+)", str(e))
    return int(m.group(1)) if m else None
