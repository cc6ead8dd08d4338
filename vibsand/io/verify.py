"""Checking a vibsand file member by member: ``vibsand verify FILE [--repair]``.

Two checks, both on the bytes as stored:

* every chunked dataset carries HDF5's Fletcher-32 filter, so a damaged chunk fails to read
  ("checksum" / "filter returned failure"); the big per-member arrays have one member per chunk,
  so the failure names the member;
* ``members/digest`` holds, for every member marked done, a 64-bit BLAKE2b digest of that member's
  row in every dataset with the member axis first (``members/*`` less ``done`` and ``digest``,
  ``members/params/*``, ``members/metrics/*``, ``obs``, ``snapshots/h``, ``snapshots/v``,
  ``final/*``, ``ramp/amp``, ``ramp/flat``, ``ramp/onset``, ``ramp/decay``), in name order. It is
  computed from the file when the member is marked done; a changed byte anywhere in the member's
  rows (the contiguous small arrays too, which have no filter) changes it.

* the root attribute ``layout_digest`` (format 3 files made since layout digests) holds a 128-bit BLAKE2b
  digest of everything that is not a member's row: coordinates, scene text, attributes, dimension
  scales, the structure (vibsand.io.digest.layout_digest), stored at creation and after every change of
  layout; ``vibsand verify`` checks it (a file-wide failure).

* the rescue block (vibsand.io.rescue) in the HDF5 user block at the file's start: its SHA-256, and its scene
  text and device against the file's attributes (checked where the layout digest passes); a file-wide failure
  that ``--repair`` mends by writing the record again in place.

A member fails when it is marked done and one of its rows does not read or its digest differs.
A resume (``vibsand run`` on the file) and ``vibsand verify --repair`` mark failed members not done
and run them again.
"""
from __future__ import annotations

import hashlib

import numpy as np

from vibsand.io.digest import DIGEST, DONE, LAYOUT, digest_datasets, digests, layout_digest, n_members
from vibsand.io.errors import reason
from vibsand.io.rescue import read as read_rescue

__all__ = ["digest_datasets", "digests", "check_file", "check_layout", "check_rescue", "metadata_hangs", "Failure",
           "RESCUE"]

#: the name failures of the rescue block are reported under
RESCUE = "rescue block"

BLOCK = 256  # members read per dataset call


class Failure(tuple):
    """(member, dataset, reason)."""

    __slots__ = ()

    def __new__(cls, member, dataset, reason):
        return super().__new__(cls, (member, dataset, reason))

    def line(self) -> str:
        """The failure as one line: member, dataset, reason."""
        m, d, r = self
        return f"member {m}: {d}: {r}" if m is not None else f"{d}: {r}"


#: the longest the layout digest may take (it reads metadata and coordinates only: well under a second for a
#: healthy file); HDF5 2.0.0 can loop for ever on a damaged global heap (H5HG__cache_heap_deserialize)
LAYOUT_TIMEOUT_S = 60


def _guarded(fn, f, timeout: float) -> str:
    """fn(f) (a str) computed in a forked child that is killed after `timeout` seconds (TimeoutError): HDF5 itself
    can hang on damaged metadata, and no Python code can interrupt it in this process. Without fork: fn(f)."""
    import os
    import select
    import signal

    if not hasattr(os, "fork"):  # pragma: no cover - not POSIX
        return fn(f)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compute, write, leave without running any exit handler
        code = 0
        try:
            os.close(r)
            msg = "=" + fn(f)
        except BaseException as e:  # noqa: BLE001 - handed to the parent
            msg, code = "!" + reason(e), 1
        try:
            os.write(w, msg.encode("utf-8", "replace")[:65536])
        finally:
            os._exit(code)
    os.close(w)
    try:
        ready, _, _ = select.select([r], [], [], timeout)
        if not ready:
            os.kill(pid, signal.SIGKILL)
            raise TimeoutError(f"no answer in {timeout} s")
        chunks = []
        while True:
            b = os.read(r, 65536)
            if not b:
                break
            chunks.append(b)
        msg = b"".join(chunks).decode("utf-8", "replace")
    finally:
        os.close(r)
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:  # pragma: no cover
            pass
    if msg.startswith("="):
        return msg[1:]
    raise RuntimeError(msg[1:] or "the child reading the metadata died")


def _read_all_attributes(f) -> str:
    """Read every attribute of every object of `f` (the root's too); the count, as a str (for ``_guarded``)."""
    n = [0]

    def visit(_name, obj):
        for k in obj.attrs:
            obj.attrs[k]
            n[0] += 1

    visit("/", f)
    f.visititems(visit)
    return str(n[0])


def metadata_hangs(f, timeout: float | None = None) -> bool:
    """Does reading the attributes of `f` (an open h5py.File) fail to finish within `timeout` seconds (default
    LAYOUT_TIMEOUT_S)? Some damaged metadata (a global heap, an attribute message) makes HDF5 loop for ever on the
    first read, which nothing in this process could then stop; the reads run in a forked child with a deadline.
    A read that fails quickly is not a hang (False): the caller's own reads then report it."""
    try:
        _guarded(_read_all_attributes, f, LAYOUT_TIMEOUT_S if timeout is None else timeout)
    except TimeoutError:
        return True
    except Exception:  # noqa: BLE001 - damaged but not looping: the caller reads it and says what failed
        return False
    return False


def _layout_verdict(f) -> str:
    """'none' (no layout digest), 'ok' or 'differs'; raises where the metadata does not read."""
    if LAYOUT not in f.attrs:
        return "none"
    stored = f.attrs[LAYOUT]
    stored = stored.decode() if isinstance(stored, bytes) else str(stored)
    return "ok" if layout_digest(f) == stored else "differs"


def check_layout(f) -> list:
    """[Failure] of the file-wide part of a run's file: its layout digest (vibsand.io.digest.layout_digest: the
    coordinates, the scene text, every attribute, the dimension scales, the structure) against the one stored when
    it was created or last changed its layout. [] for a file without one (made before layout digests). The whole
    check runs in a forked child with a deadline (LAYOUT_TIMEOUT_S)."""
    try:
        v = _guarded(_layout_verdict, f, LAYOUT_TIMEOUT_S)
    except TimeoutError:
        return [Failure(None, "layout", f"reading the file's metadata did not finish within {LAYOUT_TIMEOUT_S} s "
                        "(HDF5 loops on some damaged metadata): treated as damaged")]
    except Exception as e:  # noqa: BLE001 - a damaged object header, attribute or coordinate
        return [Failure(None, "layout", f"does not read ({reason(e)})")]
    if v == "differs":
        return [Failure(None, "layout", "the coordinates, attributes or structure differ from the file's layout "
                        "digest (something outside the members' rows was changed)")]
    return []


def check_rescue(path, f, compare: bool = True) -> tuple:
    """([Failure], info) of the rescue block of the run file `path`, open as `f` (vibsand.io.rescue): info is the
    record's {device, scene_name, scene_origin, scene_text} where it checks out, else None. A file without an HDF5
    user block was made before rescue blocks: no failure. compare: also check the record against the file's
    scene_text, scene_name, scene_origin and device attributes (only meaningful where those are sound)."""
    state, got = read_rescue(path)
    try:
        ub = int(f.userblock_size)
    except Exception:  # noqa: BLE001 - the creation properties do not read: the layout check says so
        ub = 0
    if state == "absent":
        return ([Failure(None, RESCUE, "its first line is damaged")] if ub else []), None
    if state == "damaged":
        return [Failure(None, RESCUE, got)], None
    if compare:
        try:
            attrs = {k: _dec(f.attrs[k]) for k in got}
        except Exception:  # noqa: BLE001 - damaged attributes: the layout digest reports them
            return [], got
        if attrs != got:
            return [Failure(None, RESCUE, "its scene or device differs from the file's attributes")], got
    return [], got


def _dec(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def check_file(f, layout: bool = False) -> tuple:
    """(n_members, n_done, failures, has_digest) of an open vibsand file; failures: [Failure]. layout: check the
    layout digest too (check_layout)."""
    m = n_members(f)
    fails = check_layout(f) if layout else []
    try:
        done = f[DONE][...].astype(bool)
    except Exception as e:  # noqa: BLE001 - a damaged flag array: nothing can be trusted
        return m, 0, [Failure(None, DONE, reason(e))], DIGEST in f
    has = DIGEST in f
    try:
        stored = f[DIGEST][...] if has else None
    except Exception as e:  # noqa: BLE001
        fails.append(Failure(None, DIGEST, reason(e)))
        stored, has = None, False
    dsets = digest_datasets(f)
    bad = set()
    for b0 in range(0, m, BLOCK):
        b1 = min(m, b0 + BLOCK)
        if not done[b0:b1].any():
            continue
        hs = [hashlib.blake2b(digest_size=8) for _ in range(b1 - b0)]
        dead = np.zeros(b1 - b0, dtype=bool)
        for ds in dsets:
            try:
                rows = np.asarray(ds[b0:b1])
            except Exception:  # noqa: BLE001 - find the members whose chunk fails
                rows = None
            for j in range(b1 - b0):
                if dead[j]:
                    continue
                if rows is not None:
                    r = rows[j]
                else:
                    try:
                        r = np.asarray(ds[b0 + j])
                    except Exception as e:  # noqa: BLE001
                        dead[j] = True
                        if done[b0 + j]:
                            fails.append(Failure(b0 + j, ds.name.lstrip("/"), f"does not read ({reason(e)})"))
                            bad.add(b0 + j)
                        continue
                hs[j].update(np.ascontiguousarray(r).tobytes())
        if stored is not None:
            for j in range(b1 - b0):
                i = b0 + j
                if done[i] and not dead[j] and int.from_bytes(hs[j].digest(), "little") != int(stored[i]):
                    fails.append(Failure(i, DIGEST, "the member's data differs from its digest"))
                    bad.add(i)
    return m, int(done.sum()), fails, has


def failed_members(fails) -> np.ndarray:
    """The member indices among `fails` (file-wide failures excluded)."""
    return np.array(sorted({f[0] for f in fails if f[0] is not None}), dtype=np.int64)
