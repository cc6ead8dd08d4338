"""The run driver: a validated scene -> batches of ensembles -> an HDF5 file, resumably.

Members are processed in fixed batches of consecutive member indices (``numerics.batch_size``;
the command line may change it: results do not depend on it). Within a batch, members that
differ in a structural setting (effect set, geometry, boundary, cells, drive, precision, IC
kind) run as separate :class:`vibsand.sim.solver.Ensemble` s. Each ensemble advances
``numerics.periods_per_launch`` periods per kernel launch (a ramp level boundary also ends a
launch). When a batch ends, its observables, snapshots, final state and status are written and
made durable, its verdicts (and ramp onset/decay) are computed from the stored observables and
written, and only then are its members marked done.

Re-running on an existing output skips the members marked done. Because every member computes
the same alone or in any batch (the solver's guarantee), and the launch windows are fixed by
the scene, a resumed run equals an uninterrupted one bit for bit on the same device.

The parts live beside this module: the checks before a run in :mod:`vibsand.scan.preflight`, the
compute half of a batch in :mod:`vibsand.scan.batch` (and a stored initial state in
:mod:`vibsand.scan.initial`), the summary, time split and progress bar in :mod:`vibsand.scan.report`.
This module is the scene loop: it opens the output, plans the batches, hands them to a backend, and
commits each batch's results (journal, HDF5 file, verdicts, done flags), then completes the file.
"""
from __future__ import annotations

import json
import os
import socket
import threading
import time

import numpy as np

from vibsand.errors import InputError
from vibsand.io.batch import BatchResult
from vibsand.io.store import ScanFile, StoreError, open_output, reason
from vibsand.kernels.observe import OBS
from vibsand.scan.batch import LocalBackend, compute_batch, default_threads, plan_batches
from vibsand.scan.batch import run_group as run_group
from vibsand.scan.initial import carry_to_phase as carry_to_phase
from vibsand.scan.initial import state_initial as state_initial
from vibsand.scan.preflight import _proc_status_bytes as _proc_status_bytes  # tests/test_faults.py reads it here
from vibsand.scan.preflight import check_cost, check_device, check_memory, effective_batch_size, steps_per_period
from vibsand.scan.ramp import onset_decay, onset_decay_valid, seed_stats, step_summary
from vibsand.scan.refine import Refiner
from vibsand.scan.report import RunSummary, TimeSplit, bar_note, progress_bar
from vibsand.scan.verdict import VERDICTS, classify
from vibsand.sim import compile_note, machine
from vibsand.sim.forms import check_form

__all__ = ["run_scene", "RunSummary", "check_device", "check_memory", "check_cost", "steps_per_period", "plan_batches",
           "compute_batch", "commit_batch", "LocalBackend", "TimeSplit"]


def _check_state(scene, store, resumed: bool) -> dict:
    """The session record of the scene's stored state; on a resume, InputError if the state differs from
    the one the file was started with (a changed file behind initial.file)."""
    if scene.state is None:
        return {}
    st = scene.state
    rec = {"source": st.source, "member": st.member, "digest": st.digest}
    if resumed:
        for old in ScanFile(store.f).sessions:
            prev = old.get("initial_state")
            if prev and prev.get("digest") != st.digest:
                raise InputError("initial.file", st.source, f"the state (member {st.member}) differs from the one "
                                 f"this output was started with ({prev.get('source')}, member {prev.get('member')}): "
                                 "restore it, or pass --overwrite to start again")
    return {"initial_state": rec}


def commit_batch(scene, store, idx, res: BatchResult, split: TimeSplit | None = None) -> None:
    """Classify the result `res` of members `idx` (verdicts, metrics, ramp results), make it durable in the
    journal (its own file), then write it into the HDF5 file, make it durable there, add the verdicts, and only
    then mark the members done (vibsand.io.journal). The seconds spent writing are added to `split.io`, the
    batch's kernel seconds to `split.kernel`."""
    idx = np.asarray(idx, dtype=np.int64)
    if split is not None:
        split.kernel += float(res.kernel_seconds)
    code, metrics = _verdicts(scene, store, idx, res)
    res = res.classified(code, metrics, _ramp_results(scene, res) if scene.ramp is not None else None)
    t_io = time.perf_counter()
    try:
        _durable(scene, store, idx, res)
    finally:
        if split is not None:
            split.io += time.perf_counter() - t_io


def _durable(scene, store, idx, res: BatchResult) -> None:
    if getattr(store, "journal", None) is not None:
        try:
            store.journal.write(scene, idx, res)
        except OSError as e:
            raise StoreError(f"writing the journal {store.journal.dir} failed: {reason(e)}") from None
    _write(store, idx, res)


def _write(store, idx, res: BatchResult) -> None:
    store.write_batch(idx, res)
    store.sync()
    store.write_results(idx, res)
    store.mark_done(idx)


def replay_journal(scene, store, todo: np.ndarray) -> np.ndarray:
    """Write into the HDF5 file every journal batch of members in `todo` (members finished by an earlier
    run whose HDF5 write did not complete); returns the members still to compute."""
    j = getattr(store, "journal", None)
    todo = np.asarray(todo, dtype=np.int64)
    if j is None or not todo.size:
        return todo
    left = np.ones(todo.size, dtype=bool)
    pos = {int(i): k for k, i in enumerate(todo)}
    n = 0
    for i0, i1, path in j.entries():
        if not any(i in pos and left[pos[i]] for i in range(i0, i1)):
            continue
        got = j.load(scene, path)
        if got is None:  # another scene's, or damaged: drop it
            j.discard(path)
            continue
        idx, res = got
        keep = np.array([int(i) in pos and left[pos[int(i)]] for i in idx])
        if not keep.any():
            continue
        _write(store, idx[keep], res.take(keep))
        for i in idx[keep]:
            left[pos[int(i)]] = False
        n += int(keep.sum())
    if n:
        store.notes.append(f"{n} member(s) taken from the journal {j.dir.name}")
    return todo[left]


def _verdicts(scene, store, idx, res: BatchResult):
    P, K = scene.periods, scene.verdict.last
    last = np.asarray(res.obs)[:, P - K:P]  # float64 as stored: the same bits the file holds
    mem = scene.members
    domain = mem.params["length"][idx]
    with np.errstate(all="ignore"):
        hm = res.obs[:, :, OBS["hmin"]]
        hmin_all = np.min(np.where(np.isfinite(hm), hm, np.inf), axis=1)
        mass = res.obs[:, :, OBS["mass"]]
        m0 = mass[:, :1]
        dev = np.abs(mass - m0) / np.abs(m0)
        drift = np.max(np.where(np.isfinite(dev), dev, -np.inf), axis=1)
        drift = np.where(np.isfinite(drift), drift, np.nan)
    radial = np.array([g == "radial" for g in mem.structural["geometry"][idx]], dtype=bool)
    code, metrics = classify(last, res.status, domain, scene.verdict, hmin_all=hmin_all, radial=radial)
    metrics["hmin_min"] = np.where(np.isfinite(hmin_all), hmin_all, np.nan)
    metrics["mass_drift"] = drift
    return code, metrics


def _ramp_results(scene, res: BatchResult):
    r = scene.ramp
    amp = res.obs[:, :, OBS["amp"]]
    amp_lev, flat_lev = step_summary(amp, r, scene.verdict.last, scene.verdict.flat_amp)
    onset, decay = onset_decay(flat_lev, r.gammas, r.direction)
    onset, decay = onset_decay_valid(onset, decay, res.status)
    return {"amp": amp_lev, "flat": flat_lev.astype(np.uint8), "onset": onset, "decay": decay}


def _finish(scene, store):
    """Whole-file results once every member is done: verdict counts, ramp statistics."""
    f = ScanFile(store.f)
    v = f.verdicts()
    counts = {name: int((v == k).sum()) for k, name in enumerate(VERDICTS)}
    attrs = {"verdict_counts": json.dumps(counts)}
    ramp = None
    stats = None
    if scene.ramp is not None:
        onset = f.ramp("onset")
        decay = f.ramp("decay")
        point = f.points()
        stats = seed_stats(onset, decay, point, scene.ramp.gammas)
        lines = []
        for j, p in enumerate(stats["points"][:20]):
            lines.append(f"point {int(p)}: onset {stats['onset_mean'][j]:.4g} +- {stats['onset_std'][j]:.2g} "
                         f"({stats['onset_count'][j]}/{stats['n'][j]}), decay {stats['decay_mean'][j]:.4g} "
                         f"+- {stats['decay_std'][j]:.2g} ({stats['decay_count'][j]}/{stats['n'][j]})")
        if len(stats["points"]) > 20:
            lines.append(f"... {len(stats['points']) - 20} more points in ramp/stats")
        ramp = {"lines": lines}
    store.finalize(attrs, stats)
    if getattr(store, "journal", None) is not None:  # every member is in the complete, fsync'ed file
        store.journal.remove()
    return counts, ramp


def run_scene(scene, out, *, device: str | None = None, overwrite: bool = False, batch_size: int | None = None,
              progress: bool = True, max_batches: int | None = None, threads: int | None = None,
              command: str = "", backend=None) -> RunSummary:
    """Run (or resume) a scene into the HDF5 file `out`.

    `backend` computes the batches (default :class:`LocalBackend`: in this process); whatever
    it is, only this process writes the file.
    """
    if batch_size is not None and not (1 <= int(batch_size) <= 100_000):
        raise InputError("--batch-size", batch_size, "allowed range is [1, 100000]")
    if max_batches is not None and int(max_batches) < 0:
        raise InputError("--max-batches", max_batches, "must be >= 0")
    field = "numerics.device" if device is None else "--device"
    backend = backend if backend is not None else LocalBackend()
    dev = backend.check_device(device or scene.numerics.device, field)
    if threads is not None and not (1 <= int(threads) <= 1024):
        raise InputError("--threads", threads, "allowed range is [1, 1024]")
    n_threads = int(threads or scene.numerics.threads or default_threads(dev))
    check_memory(scene)
    check_cost(scene)
    check_form(scene.numerics.kernel, dev)
    store, resumed = open_output(out, scene, dev, overwrite=overwrite, command=command)
    t0 = time.perf_counter()
    split = TimeSplit()
    try:
        ref = None
        if scene.refine is not None:  # the members of every refinement round already in the file
            ref = Refiner(scene, store)
            scene = ref.scene
        state_info = _check_state(scene, store, resumed)
        done = store.done()
        n_before = int(done.sum())
        todo = np.flatnonzero(~done)
        store.add_session({"started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "device": dev,
                           "device_name": machine.device_name(dev), "host": socket.gethostname(),
                           "done_at_start": n_before, "pid": os.getpid(), "command": command,
                           **state_info, **backend.session_info()})
        B = effective_batch_size(scene, batch_size)
        bar = None
        lock = threading.Lock()
        if progress and (todo.size or (ref is not None and not store.complete)):
            bar = progress_bar(scene, n_before)
        def upd(x):
            with lock:
                bar.update(x)

        upd = upd if bar is not None else None
        quiet_before = compile_note.listen(bar_note if bar is not None else None)
        n_run = 0
        left = None if max_batches is None else int(max_batches)
        try:
            while True:
                t_io = time.perf_counter()
                todo = replay_journal(scene, store, todo)
                split.io += time.perf_counter() - t_io
                batches = plan_batches(todo, B)
                if left is not None:
                    batches = batches[:left]
                    left -= len(batches)
                work = backend.run(scene, batches, dev, n_threads, upd)
                try:
                    for idx, res in work:
                        commit_batch(scene, store, idx, res, split)
                        n_run += np.asarray(idx).size
                        if bar is not None:
                            with lock:
                                bar.done = n_before + n_run
                                bar.refresh()
                finally:
                    if hasattr(work, "close"):  # a generator backend cancels what is still running
                        work.close()
                # a refined scene: once a round is done, plan the next one into the same file
                if ref is None or not store.done().all() or not ref.next_round(store):
                    break
                scene = ref.scene
                todo = np.flatnonzero(~store.done())
                if bar is not None:
                    bar.total = scene.size
                    bar.refresh()
                if left is not None and left <= 0:
                    break
        finally:
            compile_note.listen(quiet_before)
            if bar is not None:
                bar.close()
        complete = bool(store.done().all()) and (ref is None or ref.finished)
        counts, ramp = {}, None
        if complete:
            t_io = time.perf_counter()
            counts, ramp = _finish(scene, store)
            split.io += time.perf_counter() - t_io
        secs = time.perf_counter() - t0
        # kernel seconds from other processes (a Dask cluster) overlap: no split for those
        local = isinstance(backend, LocalBackend)
        return RunSummary(path=str(out), n_members=scene.size, n_done_before=n_before, n_run=n_run,
                          complete=complete, seconds=secs, resumed=resumed, device=dev, verdict_counts=counts,
                          ramp=ramp, refine=ref.lines() if ref is not None else None, notes=list(store.notes),
                          split=split.as_dict(secs) if local and n_run else None)
    finally:
        store.close()
