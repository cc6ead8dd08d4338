"""The rescue block of a run file: its scene and device, readable when HDF5 no longer opens the file.

Every run file begins with an HDF5 user block (bytes HDF5 keeps for its user and never reads; the
superblock follows it). vibsand puts there, at creation, one record:

    VIBSAND-RESCUE-1\\n
    {"bytes": N, "sha256": "..."}\\n
    N bytes: zlib-compressed JSON {"device", "scene_name", "scene_origin", "scene_text"}

followed by zeros up to the user block's end. The block is at least 128 bytes longer than the
record, so one damaged run of up to 64 bytes cannot reach both the record and the superblock: a
file whose superblock or root-group metadata no longer parses still says which scene, on which
device, it holds, and ``vibsand verify --repair`` rebuilds it from that scene and the journal
(vibsand.io.journal; members not in the journal run again: results are bit for bit per device).
The record is made the same way every time (sorted keys, fixed compression), so a damaged record
is rewritten in place to the original bytes from the file's own attributes.
"""
from __future__ import annotations

import hashlib
import json
import os
import zlib

__all__ = ["MAGIC", "record", "block_size", "read", "rewrite"]

MAGIC = b"VIBSAND-RESCUE-1\n"
#: room left between the record and the superblock: more than one damaged run of 64 bytes spans
MARGIN = 128
#: the largest record read back (a scene file is at most 16 MB, vibsand.io.outpath.SCENE_MAX_BYTES)
MAX_RECORD = 64 << 20


def record(scene_text: str, scene_name: str, scene_origin: str, device: str) -> bytes:
    """The rescue record of a run file (deterministic: the same inputs give the same bytes)."""
    payload = zlib.compress(json.dumps({"device": device, "scene_name": scene_name, "scene_origin": scene_origin,
                                        "scene_text": scene_text}, sort_keys=True).encode("utf-8"), 9)
    head = json.dumps({"bytes": len(payload), "sha256": hashlib.sha256(payload).hexdigest()}, sort_keys=True)
    return MAGIC + head.encode("ascii") + b"\n" + payload


def block_size(rec: bytes) -> int:
    """The user block that holds `rec` with MARGIN to spare: a power of two, at least 512 (HDF5's rule)."""
    n = 512
    while n < len(rec) + MARGIN:
        n *= 2
    return n


def read(path) -> tuple:
    """(state, info) of the rescue block at the start of `path`: ("ok", {device, scene_name, scene_origin,
    scene_text}), ("absent", None) where the file does not begin with its first line (a file made before rescue
    blocks, not a vibsand file, or a block damaged there: vibsand.io.verify tells by the HDF5 user block), ("damaged", reason) where it begins like one but does not check out. Never uses HDF5."""
    try:
        with open(path, "rb") as fh:
            first = fh.read(4096)
            if not first.startswith(MAGIC):   # (a file whose HDF5 user block is not empty: a damaged one)
                return "absent", None
            end = first.find(b"\n", len(MAGIC))
            if end < 0:
                return "damaged", "its header line is damaged"
            try:
                head = json.loads(first[len(MAGIC):end].decode("ascii"))
                n, want = int(head["bytes"]), str(head["sha256"])
            except (ValueError, KeyError, TypeError, UnicodeError):
                return "damaged", "its header line is damaged"
            if not 0 < n <= MAX_RECORD:
                return "damaged", "its header line is damaged"
            fh.seek(end + 1)
            payload = fh.read(n)
    except OSError as e:
        return "damaged", f"does not read ({e.strerror or e})"
    if len(payload) != n or hashlib.sha256(payload).hexdigest() != want:
        return "damaged", "its checksum differs (the record was changed)"
    try:
        info = json.loads(zlib.decompress(payload).decode("utf-8"))
        info = {k: str(info[k]) for k in ("device", "scene_name", "scene_origin", "scene_text")}
    except (ValueError, KeyError, TypeError, UnicodeError, zlib.error):  # pragma: no cover - checksum passed
        return "damaged", "its contents do not parse"
    return "ok", info


def rewrite(path, rec: bytes, userblock: int) -> None:
    """Write the record `rec` over the user block (`userblock` bytes, HDF5's) of the closed file `path`, in place,
    and fsync it: the HDF5 part of the file is not touched. The caller holds the output's lock."""
    if block_size(rec) > userblock:
        raise ValueError(f"the record ({len(rec)} bytes) does not fit the file's user block ({userblock} bytes)")
    fd = os.open(path, os.O_WRONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        data = rec.ljust(userblock, b"\0")
        view, off = memoryview(data), 0
        while off < len(data):
            off += os.pwrite(fd, view[off:], off)
        os.fsync(fd)
    finally:
        os.close(fd)
