"""What a new run file holds: every group, dataset and attribute with its dtype, chunks and filters
(:func:`run_file_fill`), the rows of members not yet run (:func:`member_rows`), and how much a batch's results
take once compressed as HDF5 stores them (:func:`chunk_bytes`). vibsand.io.store.runfile.Store creates the file
from it and labels and seals it; docs/hdf5.md describes the layout.
"""
from __future__ import annotations

import datetime as _dt
import json
import platform
import zlib

import numpy as np

from vibsand._version import __version__
from vibsand.io.batch import BatchResult
from vibsand.io.store.layout import FORMAT, FORMAT_VERSION, GZIP, STR, effect_mask
from vibsand.kernels.observe import NOBS, OBS_NAMES
from vibsand.sim.machine import versions
from vibsand.sim.params import SPECS
from vibsand.vocabulary import EFFECT_NAMES, METRIC_NAMES, STATUS_NAMES, STRUCTURAL, VERDICTS

__all__ = ["RESULT_DATASETS", "run_file_fill", "member_rows", "group_codes", "chunk_bytes", "now_utc"]

#: the datasets the arrays of a batch's result (vibsand.io.batch.BatchResult) go to (write_batch)
RESULT_DATASETS = {"obs": "obs", "snap_h": "snapshots/h", "snap_v": "snapshots/v", "final_h": "final/h",
                    "final_v": "final/v"}


def now_utc() -> str:
    """The time now (UTC, ISO 8601, to the second), as the file's ``created_utc`` and ``finished_utc``."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _versions() -> dict:
    import h5py

    warp_v = versions(("warp-lang",)).get("warp-lang", "unknown")

    return {
        "vibsand_version": __version__,
        "warp_version": warp_v,
        "numpy_version": np.__version__,
        "h5py_version": h5py.__version__,
        "hdf5_version": h5py.version.hdf5_version,
        "python_version": platform.python_version(),
        "platform": platform.platform(),
    }


def run_file_fill(scene, device: str, command: str = ""):
    """fill(f): writes into a new, open h5py File every group, dataset and attribute of the run file of `scene` on
    `device` (all but the netCDF labels and the layout digest, which the store adds). What it needs of the scene is
    read here, when the store begins to create the file; fill runs while the file is built in memory."""
    mem = scene.members
    m, p = mem.size, scene.periods
    nmax = scene.max_cells
    s = scene.n_snapshots
    item = np.float64 if "float64" in set(mem.structural["precision"]) else np.float32
    grow = getattr(scene, "refine", None) is not None
    mk = _Maker(grow, m)

    def fill(f):
        a = f.attrs
        a["format"] = FORMAT
        a["format_version"] = FORMAT_VERSION
        for k, v in _versions().items():
            a[k] = v
        a["device"] = device
        a["scene_name"] = scene.name
        a["scene_origin"] = scene.origin
        a["scene_text"] = scene.text
        a["scene_description"] = scene.description
        a["created_utc"] = now_utc()
        a["finished_utc"] = ""
        a["complete"] = 0
        a["command"] = command
        a["n_members"] = m
        a["periods"] = p
        a["n_snapshots"] = s
        a["strobe_phase"] = scene.record.strobe_phase
        a["snapshot_every"] = scene.record.snapshot_every if s else 0
        a["obs_names"] = list(OBS_NAMES)
        a["verdict_names"] = list(VERDICTS)
        a["effect_names"] = list(EFFECT_NAMES)
        a["status_names"] = json.dumps({str(k): v for k, v in STATUS_NAMES.items()})
        a["thresholds"] = json.dumps(scene.verdict.as_dict())
        a["varying"] = list(mem.varying)
        a["sessions"] = "[]"
        g = f.create_group("members")
        gp = g.create_group("params")
        for name, spec in SPECS.items():
            d = gp.create_dataset(name, data=mem.params[name], chunks=(min(m, 65536),),
                                  **mk.grow_kw(1, (m,)), **GZIP)
            d.attrs["unit"] = spec.unit
            d.attrs["doc"] = spec.doc
        rows = member_rows(mem, group_codes(mem))
        for name, val in rows.items():
            d = mk.small(g, name, val)
            if name == "effects":
                d.attrs["bits"] = list(EFFECT_NAMES)
            if name == "verdict":
                d.attrs["names"] = list(VERDICTS)
        gm = g.create_group("metrics")
        for name in METRIC_NAMES + ("hmin_min", "mass_drift"):
            mk.small(gm, name, np.full(m, np.nan))
        if grow:
            a["refine"] = "{}"
            a["refine_round"] = 0
        pc = min(p, 8192)
        d = f.create_dataset("obs", shape=(m, p, NOBS), dtype=np.float64, chunks=(1, pc, NOBS),
                             fillvalue=np.nan, **mk.grow_kw(3, (m, p, NOBS)), **GZIP)
        d.attrs["columns"] = list(OBS_NAMES)
        d.attrs["units"] = ["tau", "h0", "h0^2 (planar) / h0^3 (radial: int h r dr)", "h0", "h0", "h0", "h0",
                            "h0", "h0", "1", "sqrt(g h0)"]
        f.create_dataset("periods", data=np.arange(p, dtype=np.int64))
        if s:
            gs = f.create_group("snapshots")
            every = scene.record.snapshot_every
            gs.create_dataset("periods", data=np.arange(every - 1, p, every, dtype=np.int64)[:s])
            sc = max(1, min(s, (1 << 20) // (nmax * np.dtype(item).itemsize)))
            for name in ("h", "v"):
                gs.create_dataset(name, shape=(m, s, nmax), dtype=item, chunks=(1, sc, nmax), fillvalue=np.nan,
                                  **mk.grow_kw(3, (m, s, nmax)), **GZIP)
        if scene.record.final_state:
            gf = f.create_group("final")
            for name in ("h", "v"):
                gf.create_dataset(name, shape=(m, nmax), dtype=item, chunks=(1, nmax), fillvalue=np.nan,
                                  **mk.grow_kw(2, (m, nmax)), **GZIP)
            mk.small(gf, "t", np.full(m, np.nan))
        if scene.ramp is not None:
            r = scene.ramp
            gr = f.create_group("ramp")
            gr.attrs["mode"] = r.mode
            gr.attrs["dwell"] = r.dwell
            gr.attrs["reinject_noise"] = int(getattr(r, "reinject_noise", False))
            gr.create_dataset("gamma", data=np.asarray(r.gammas))
            gr.create_dataset("direction", data=np.asarray(r.direction, dtype=np.int8))
            gr.create_dataset("level_start", data=r.level_starts())
            gr.create_dataset("amp", data=np.full((m, r.n_levels), np.nan))
            gr.create_dataset("flat", data=np.zeros((m, r.n_levels), dtype=np.uint8))
            gr.create_dataset("onset", data=np.full(m, np.nan))
            gr.create_dataset("decay", data=np.full(m, np.nan))

    return fill


class _Maker:
    """Dataset creation: fixed size (contiguous small arrays), or resizable along the member
    axis for a [refine] scene (chunked, so HDF5 can grow it)."""

    def __init__(self, grow: bool, m: int):
        self.grow, self.m = grow, m

    def grow_kw(self, ndim: int, shape=None) -> dict:
        """maxshape for a chunked dataset: unlimited members, the other axes as created."""
        return {"maxshape": (None,) + tuple(shape[1:])} if self.grow else {}

    def small(self, g, name, data):
        if not self.grow:
            return g.create_dataset(name, data=data)
        return g.create_dataset(name, data=data, maxshape=(None,), chunks=(4096,), fletcher32=True)


def group_codes(mem) -> np.ndarray:
    """Each member's group as an int32 code (members with equal structural settings share one ensemble), numbered
    in order of first appearance."""
    uniq = {}
    return np.array([uniq.setdefault(k, len(uniq)) for k in mem.group_keys()], dtype=np.int32)


def member_rows(mem, groups, round_: int = 0) -> dict:
    """The small per-member arrays of new (not yet run) members."""
    m = mem.size
    st = mem.structural
    rows = {
        "seed": mem.seeds.astype(np.int64),
        "point": mem.point.astype(np.int64),
        "repeat": mem.repeat.astype(np.int64),
        "round": np.full(m, round_, dtype=np.int32),
        "cells": np.asarray(st["cells"], dtype=np.int32),
        "effects": np.array([effect_mask(e) for e in st["effects"]], dtype=np.int32),
    }
    for name in STRUCTURAL:
        if name not in ("cells", "effects"):
            rows[name] = np.array([str(x).encode() for x in st[name]], dtype=STR)
    rows.update({
        "group": np.asarray(groups, dtype=np.int32),
        "done": np.zeros(m, dtype=np.uint8),
        "status": np.full(m, -1, dtype=np.int32),
        "steps": np.zeros(m, dtype=np.int64),
        "verdict": np.full(m, -1, dtype=np.int8),
        "digest": np.zeros(m, dtype=np.uint64),
    })
    return rows


def chunk_bytes(f, res: BatchResult) -> int:
    """Bytes the chunked datasets of run file `f` take for one batch's results `res`, each member's rows split
    into the datasets' chunks and compressed as HDF5 does (shuffle, gzip at the same level, the Fletcher-32
    word), plus the raw size of the rest (the small member arrays). An estimate of the file's growth for that
    batch, used only under a tight file-size limit (it costs a second compression of the batch)."""
    total = 0
    for key, v in res.arrays().items():
        a = np.asarray(v)
        name = RESULT_DATASETS.get(key)
        ds = f[name] if name is not None and name in f else None
        if ds is None or ds.chunks is None or a.ndim < 2:
            total += a.nbytes
            continue
        c1 = ds.chunks[1]
        a = np.ascontiguousarray(a.astype(ds.dtype, copy=False))
        item = a.dtype.itemsize
        for row in a:
            for p0 in range(0, row.shape[0], c1):
                b = np.ascontiguousarray(row[p0:p0 + c1]).view(np.uint8).reshape(-1, item).T.tobytes()
                total += len(zlib.compress(b, GZIP["compression_opts"])) + 4
    return total
