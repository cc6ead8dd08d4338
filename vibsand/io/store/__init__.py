"""The HDF5 files of vibsand: a run's output (created whole, filled batch by batch, resumable) and the files of
states of `vibsand shoot` and `vibsand continue`, written once and read by name. docs/hdf5.md documents the layout;
every group, dataset and attribute is named in this package (and the datasets a member's digest covers in
vibsand.io.digest, below it), nowhere else (tests/test_layout_names.py).

One module per concept; every name is importable from here (``from vibsand.io.store import ScanFile``):

* :mod:`~vibsand.io.store.layout`: the formats, the objects each file must hold, the shared encodings;
* :mod:`~vibsand.io.store.scanfile`: :class:`ScanFile`, a file read by name, and whole-file reads;
* :mod:`~vibsand.io.store.schema`: what a new run file holds (datasets, dtypes, chunks, filters, new members' rows);
* :mod:`~vibsand.io.store.runfile`: :class:`Store`, the open run file, written durably (flush, fsync, room checks);
* :mod:`~vibsand.io.store.opening`: :func:`open_output`, create or resume a run's output under its lock;
* :mod:`~vibsand.io.store.rebuild`: a run file made again from its scene, keeping its sound members;
* :mod:`~vibsand.io.store.labels`: dimension scales, coordinates and units for netCDF readers;
* :mod:`~vibsand.io.store.xarray_view`: :func:`open_xarray` (``vibsand.open``);
* :mod:`~vibsand.io.store.state_files`: the groups of shoot, branch and fold files.

Below the package: vibsand.io.errors (:class:`StoreError`), vibsand.io.digest (the member and layout digests),
vibsand.io.verify (checking them) and vibsand.io.writer (the one writer of new files); none imports the store.
"""
from __future__ import annotations

from vibsand.io.digest import DIGEST, DONE, LAYOUT, digest_datasets, layout_digest, seal
from vibsand.io.errors import StoreError, reason
from vibsand.io.store.labels import label, x_coordinate
from vibsand.io.store.layout import (
    BRANCH_FORMAT,
    FOLD_FORMAT,
    FORMAT,
    FORMAT_VERSION,
    STATE_FORMATS,
    STATES_FORMAT,
    effect_mask,
    file_format,
    mask_effects,
    missing_objects,
    require_complete,
)
from vibsand.io.store.opening import in_use, open_output
from vibsand.io.store.rebuild import rebuild_keeping_members, scene_rows_differ
from vibsand.io.store.runfile import FSIZE_RESERVE_BYTES, FSIZE_TIGHT_BYTES, RESERVE_BYTES, Store, put_pad
from vibsand.io.store.scanfile import ScanFile, differing_arrays, differing_datasets, read_datasets, read_members
from vibsand.io.store.state_files import (
    put_branch,
    put_fold,
    put_shoot,
    read_branch_file,
    read_fold_file,
    write_states_file,
)
from vibsand.io.store.xarray_view import open_xarray

__all__ = ["Store", "StoreError", "reason", "FORMAT", "FORMAT_VERSION", "open_output", "read_members", "effect_mask",
           "mask_effects", "in_use", "read_datasets", "differing_arrays", "differing_datasets", "label", "open_xarray", "x_coordinate",
           "DONE", "DIGEST", "LAYOUT", "digest_datasets", "layout_digest", "seal", "STATES_FORMAT", "BRANCH_FORMAT",
           "FOLD_FORMAT", "STATE_FORMATS", "file_format", "missing_objects", "require_complete", "ScanFile",
           "put_pad", "RESERVE_BYTES", "FSIZE_RESERVE_BYTES", "FSIZE_TIGHT_BYTES", "scene_rows_differ",
           "rebuild_keeping_members", "write_states_file", "put_shoot", "put_branch", "read_branch_file", "put_fold",
           "read_fold_file"]
