"""The digests of a vibsand file: what they cover and how they are made, so that the store writes them and the
verifier checks them with one definition.

* ``members/digest``: per member, a 64-bit BLAKE2b of its row in every dataset with the member axis first
  (:func:`digest_datasets`, in path order; :func:`digests`), set when the member is marked done;
* the root attribute ``layout_digest``: a 128-bit BLAKE2b of everything that is not a member's row
  (:func:`layout_digest`), stored by :func:`seal` at creation and after every change of layout.

Below both the store (vibsand.io.store, which seals files and marks members done) and its verifier
(vibsand.io.verify); it imports neither.
"""
from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["DONE", "DIGEST", "LAYOUT", "n_members", "digest_datasets", "digests", "layout_digest", "seal"]

#: the done flags and digests of the members (vibsand.io.verify)
DONE = "members/done"
DIGEST = "members/digest"
_DIGEST_RAMP = ("ramp/amp", "ramp/flat", "ramp/onset", "ramp/decay")
_DIGEST_SKIP = (DONE, DIGEST)


def digest_datasets(f) -> list:
    """The datasets a member's digest covers (member axis first), sorted by their path."""
    import h5py

    m = int(f.attrs["n_members"])
    out = []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and obj.ndim >= 1 and obj.shape[0] == m:
            out.append(obj)

    f["members"].visititems(lambda n, o: visit("members/" + n, o))
    for name in ("obs", "snapshots/h", "snapshots/v", "final/h", "final/v", "final/t") + _DIGEST_RAMP:
        if name in f:
            visit(name, f[name])
    return sorted((d for d in out if d.name.lstrip("/") not in _DIGEST_SKIP), key=lambda d: d.name)


#: the root attribute that holds the digest of everything but the members' rows (vibsand.io.verify)
LAYOUT = "layout_digest"
#: root attributes that change while a run goes on (not in the layout digest)
_LAYOUT_MUTABLE = frozenset({"sessions", "complete", "finished_utc", LAYOUT})


def _canon(v, f, out: list) -> None:
    """Append a canonical byte form of the attribute or dataset value `v` to `out`: object references become the
    path they point to (so the form does not depend on where HDF5 placed an object)."""
    import h5py

    if isinstance(v, h5py.Reference):
        name = f[v].name if v else "(null)"
        out.append(b"ref:" + (name or "(unlinked)").encode())   # an unlinked object (an old scale) has no path
    elif isinstance(v, (bytes, str)):
        out.append(b"s:" + (v if isinstance(v, bytes) else v.encode("utf-8", "surrogateescape")))
    elif isinstance(v, np.ndarray) and (v.dtype.kind == "O" or v.dtype.names):
        out.append(f"a:{v.shape}:{len(v.dtype.names or ())}".encode())
        for x in v.reshape(-1):
            if v.dtype.names:
                for n in v.dtype.names:
                    _canon(x[n], f, out)
            else:
                _canon(x, f, out)
    elif isinstance(v, np.void) and v.dtype.names:
        for n in v.dtype.names:
            _canon(v[n], f, out)
    else:
        a = np.asarray(v)
        out.append(f"n:{a.dtype.str}:{a.shape}:".encode() + np.ascontiguousarray(a).tobytes())


def layout_digest(f) -> str:
    """BLAKE2b (128 bits, hex) of everything in a run's file that is not a member's row: every group's and
    dataset's path, every attribute (the root's less those a run changes: sessions, complete, finished_utc), the
    type, shape and chunking of every dataset, and the values of every dataset without a member axis
    (coordinates /x, /periods, /snapshots/period, ..., the scales and the ramp's levels). Raises where something
    does not read."""
    import h5py

    rows = {d.name for d in digest_datasets(f)} | {"/" + DONE, "/" + DIGEST}
    h = hashlib.blake2b(digest_size=16)

    def put(*parts):
        for x in parts:
            h.update(len(x).to_bytes(8, "little"))
            h.update(x)

    def item(name, obj):
        root = name == "/"
        if isinstance(obj, h5py.Dataset):
            put(b"D", name.encode(), str(obj.dtype).encode(), repr((obj.shape, obj.chunks, obj.maxshape)).encode())
            if name not in rows:
                out = []
                _canon(obj[()], f, out)
                put(*out)
        else:
            put(b"G", name.encode())
        for a in sorted(obj.attrs.keys()):
            if root and a in _LAYOUT_MUTABLE:
                continue
            out = []
            _canon(obj.attrs[a], f, out)
            put(b"@", a.encode(), *out)

    item("/", f)
    names = []
    f.visititems(lambda n, o: names.append(n))
    for n in sorted(names):
        item("/" + n, f[n])
    return h.hexdigest()


def seal(f) -> None:
    """Store the layout digest of the open, writable file `f` (at creation and after every change of layout)."""
    f.attrs[LAYOUT] = np.bytes_(layout_digest(f))   # fixed length: kept in the object header, not a heap


def n_members(f) -> int:
    """The member count of an open vibsand file: its ``n_members`` attribute, else the rows of ``members/verdict``."""
    return int(f.attrs["n_members"]) if "n_members" in f.attrs else int(f["members/verdict"].shape[0])


def digests(f, sel, datasets=None) -> np.ndarray:
    """(k,) uint64 digests of the members in `sel` (a slice or increasing index array): raises on a read
    failure (use vibsand.io.verify.check_file to locate one)."""
    datasets = digest_datasets(f) if datasets is None else datasets
    rows = [np.asarray(ds[sel]) for ds in datasets]
    k = rows[0].shape[0] if rows else 0
    out = np.empty(k, dtype=np.uint64)
    for j in range(k):
        h = hashlib.blake2b(digest_size=8)
        for r in rows:
            h.update(np.ascontiguousarray(r[j]).tobytes())
        out[j] = int.from_bytes(h.digest(), "little")
    return out
