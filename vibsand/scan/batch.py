"""The compute half of a run: the members of one batch -> their results, in this process; nothing is written.

:func:`plan_batches` cuts the members still to run into fixed, aligned batches. A batch's members are
split into groups that share a kernel build (:func:`_groups`: the structural setting, unit exponents
and metric, a ramp's noise amplitude) and each group into shards, one per thread (:func:`run_batch`);
each shard is one :class:`vibsand.sim.solver.Ensemble` advanced over the scene's launch windows
(:func:`_advance_all`), and the shards' results are merged back into member order
(:func:`compute_batch`): one :class:`vibsand.io.batch.BatchResult` per batch, which the runner
classifies and writes. :class:`LocalBackend` is :func:`vibsand.scan.runner.run_scene`'s default
backend: it computes the batches here, one after the other.
"""
from __future__ import annotations

import os
import time

import numpy as np

from vibsand.errors import InputError
from vibsand.io.batch import BatchResult
from vibsand.kernels.observe import NOBS, OBS
from vibsand.scan.initial import state_initial
from vibsand.scan.preflight import check_device
from vibsand.scan.space import STRUCTURAL
from vibsand.sim import machine
from vibsand.sim.params import SPECS, ParamTable
from vibsand.sim.solver import Effects, Ensemble, has_unit_exponents, has_unit_metric
from vibsand.sim.warp_setup import WarpStartError, failure_line

__all__ = ["compute_batch", "run_batch", "run_group", "make_ensemble", "plan_batches", "default_threads",
           "LocalBackend"]


def plan_batches(todo: np.ndarray, batch_size: int) -> list:
    """Split the (sorted) member indices still to run into fixed batches.

    A batch holds consecutive member indices of one aligned block [k B, (k+1) B), so that an
    interrupted and resumed run forms the same batches as an uninterrupted one.
    """
    todo = np.asarray(todo, dtype=np.int64)
    if todo.size == 0:
        return []
    block = todo // batch_size
    cuts = np.flatnonzero(np.diff(block)) + 1
    return np.split(todo, cuts)


def _reinjects(scene) -> bool:
    return scene.ramp is not None and scene.ramp.reinject_noise


def _groups(scene, idx: np.ndarray) -> list:
    """[(key, sub-index)] of the members of a batch, in order of first appearance.

    Members are also split by ``has_unit_exponents`` and ``has_unit_metric`` (they select the kernel
    build, as the effect set does), and, for a ramp that re-injects noise, by the noise amplitude
    (``Ensemble.perturb`` takes one amplitude per ensemble); members are independent, so this
    changes no result, and no member's kernel depends on its batch companions.
    """
    keys = scene.members.group_keys()
    unit = has_unit_exponents(scene.members.params) & has_unit_metric(scene.members.params)
    noise = scene.members.params["noise"] if _reinjects(scene) else None
    out = {}
    for i in idx:
        k = (keys[i], bool(unit[i]), float(noise[i]) if noise is not None else None)
        out.setdefault(k, []).append(int(i))
    return [(k[0], np.asarray(v, dtype=np.int64)) for k, v in out.items()]


def _windows(scene):
    """[(p0, p1, level)] launch windows; level is the ramp level index or -1."""
    W = scene.numerics.periods_per_launch
    out = []
    if scene.ramp is None:
        for p0 in range(0, scene.periods, W):
            out.append((p0, min(p0 + W, scene.periods), -1))
        return out
    dw = scene.ramp.dwell
    for lev in range(scene.ramp.n_levels):
        a = lev * dw
        for p0 in range(a, a + dw, W):
            out.append((p0, min(p0 + W, a + dw), lev))
    return out


def _segments(scene):
    """[(p0, p1, level)]: the stretches of _windows(scene) at one Gamma (the whole run, or
    one ramp level each), whose launches Ensemble.run makes again from p0."""
    out = []
    for p0, p1, lev in _windows(scene):
        if out and out[-1][2] == lev:
            out[-1] = (out[-1][0], p1, lev)
        else:
            out.append((p0, p1, lev))
    return out


def make_ensemble(scene, key, sub: np.ndarray, device: str):
    """The :class:`Ensemble` of the members `sub` of `scene`, which share the structural setting `key` (one
    entry of ``scene.members.group_keys()``), on `device`: their parameters, seeds, initial state and numerics."""
    s = dict(zip(STRUCTURAL, key))
    mem = scene.members
    params = ParamTable({k: mem.params[k][sub] for k in SPECS})
    eff = Effects.from_names(s["effects"], geometry=s["geometry"], boundary=s["boundary"])
    ic, initial = s["ic_kind"], None
    if ic == "state":
        ic, initial = "given", state_initial(scene, sub, int(s["cells"]), s["boundary"], effects=eff,
                                             drive=s["drive"], device=device)
    return Ensemble(params, effects=eff, n_cells=int(s["cells"]), seeds=mem.seeds[sub], drive=s["drive"],
                    precision=s["precision"], device=device, safety=scene.numerics.safety,
                    strobe_phase=scene.record.strobe_phase, excite_threshold=scene.verdict.excite_threshold,
                    ic=ic, initial=initial, ball_seed=scene.model["ball_seed"], kernel=scene.numerics.kernel,
                    time_order=scene.numerics.time_order)


def _advance_all(scene, ens, progress=None) -> BatchResult:
    """Run one ensemble over the whole scene; arrays in member order."""

    m, P, n = ens.m, scene.periods, ens.n
    obs = np.full((m, P, NOBS), np.nan)
    S = scene.n_snapshots
    every = scene.record.snapshot_every if S else 0
    snap_h = np.full((m, S, n), np.nan, dtype=ens.np_dtype) if S else None
    snap_v = np.full((m, S, n), np.nan, dtype=ens.np_dtype) if S else None
    k_snap = 0
    level = 0
    status = np.zeros(m, dtype=np.int32)
    noise = float(ens.params["noise"][0]) if _reinjects(scene) else 0.0
    kernel_s = 0.0
    for p0, p1, lev in _segments(scene):
        if lev > level:
            ens.set_gamma(np.full(m, scene.ramp.gammas[lev]))
            if noise > 0:  # the same seeded noise again, a new draw per level (vibsand.scan.ramp)
                ens.perturb(noise, salt=lev)
            level = lev
        reported = [0]

        def tick(done, reported=reported):
            progress(m * (done - reported[0]) / P)
            reported[0] = done

        # the launches of _windows(scene) within this segment, one Window
        tk = time.perf_counter()
        win = ens.run(p1 - p0, periods_per_launch=scene.numerics.periods_per_launch, snapshot_every=every,
                      progress=None if progress is None else tick)
        kernel_s += time.perf_counter() - tk
        obs[:, p0:p1] = win.obs
        if S:
            ns = win.snap_h.shape[1]
            if ns:
                # a member frozen before the sample has no snapshot there: NaN, not zeros
                sp = win.snap_periods - p0
                dead = ~np.isfinite(win.obs[:, sp, OBS["t"]])
                hs, vs = win.snap_h.copy(), win.snap_v.copy()
                hs[dead] = np.nan
                vs[dead] = np.nan
                snap_h[:, k_snap:k_snap + ns] = hs
                snap_v[:, k_snap:k_snap + ns] = vs
                k_snap += ns
        status = win.status.astype(np.int32)
    h, v = ens.state()
    return BatchResult(obs=obs, status=status, steps=ens.total_steps.astype(np.int64), final_t=ens.time,
                       final_h=h, final_v=v, snap_h=snap_h, snap_v=snap_v, kernel_seconds=kernel_s)


def run_group(scene, key, sub: np.ndarray, device: str, progress=None) -> BatchResult:
    """Run one group of members (one ensemble) over the whole scene."""
    return _advance_all(scene, make_ensemble(scene, key, sub, device), progress)


def _shards(sub: np.ndarray, threads: int) -> list:
    k = max(1, min(threads, sub.size))
    return [a for a in np.array_split(sub, k) if a.size]


def run_batch(scene, idx: np.ndarray, device: str, threads: int = 1, progress=None) -> list:
    """[(sub, BatchResult)] for the members `idx` of one batch, split by group and into shards.

    With threads > 1 the shards' ensembles advance concurrently (Warp launches release the
    GIL; on the CPU each launch runs on one core). Members are independent, so the split does
    not change any result.
    """
    tasks = []
    for key, sub in _groups(scene, idx):
        for shard in _shards(sub, threads):
            tasks.append((shard, make_ensemble(scene, key, shard, device)))
    if threads <= 1 or len(tasks) == 1:
        return [(sub, _advance_all(scene, ens, progress)) for sub, ens in tasks]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=threads) as pool:
        futs = [(sub, pool.submit(_advance_all, scene, ens, progress)) for sub, ens in tasks]
        return [(sub, f.result()) for sub, f in futs]


def default_threads(device: str) -> int:
    """Ensembles advancing at once by default: one per CPU core on the CPU, one on CUDA."""
    if device != "cpu":
        return 1
    return machine.cpu_count()


def _merge(parts: list, idx: np.ndarray, nmax: int, kernel_seconds: float) -> BatchResult:
    """Gather group results back into batch order (padding narrower grids with NaN)."""
    pos = {int(i): k for k, i in enumerate(idx)}
    m = idx.size
    rows = [[pos[int(i)] for i in sub] for sub, _ in parts]

    def gather(name):
        vals = [getattr(res, name) for _, res in parts]
        a = vals[0]
        if a is None:  # no snapshots
            return None
        if name in BatchResult.PER_CELL:
            out = np.full((m,) + a.shape[1:-1] + (nmax,), np.nan, dtype=np.result_type(*[v.dtype for v in vals]))
            for r, val in zip(rows, vals):
                out[r, ..., : val.shape[-1]] = val
        else:
            out = np.empty((m,) + a.shape[1:], dtype=a.dtype)
            for r, val in zip(rows, vals):
                out[r] = val
        return out

    return BatchResult(**{name: gather(name) for name in BatchResult.ARRAYS}, kernel_seconds=kernel_seconds)


def compute_batch(scene, idx, device: str, threads: int = 1, progress=None) -> BatchResult:
    """The results of members `idx` (increasing; one aligned batch or a part of one), in `idx` order.

    Nothing is written: this is the compute half of a batch, for :class:`LocalBackend` and for
    backends that run batches elsewhere (``vibsand.scan.distributed``) and hand the results back.
    """
    idx = np.asarray(idx, dtype=np.int64)
    try:
        parts = run_batch(scene, idx, device, threads, progress)
        # shards on several threads run their launches side by side: their wall time, not their sum
        side_by_side = 1 if threads <= 1 else min(threads, len(parts))
        return _merge(parts, idx, scene.max_cells, sum(float(r.kernel_seconds) for _, r in parts) / side_by_side)
    except (MemoryError, InputError, KeyboardInterrupt):
        raise
    except Exception as e:  # noqa: BLE001 - only what Warp itself raised is turned into one line
        if not _raised_in_warp(e):
            raise
        raise WarpStartError(f"building or running the Warp kernels on {device} failed: {failure_line(e)}") from None


def _raised_in_warp(e) -> bool:
    """Was the exception raised from within a call into the warp package (a kernel build, a module load)?"""
    tb = e.__traceback__
    while tb is not None:
        if f"{os.sep}warp{os.sep}" in tb.tb_frame.f_code.co_filename:
            return True
        tb = tb.tb_next
    return False


class LocalBackend:
    """Where :func:`vibsand.scan.runner.run_scene` computes batches: here, one batch after the other (the default).

    A backend has ``check_device(device, field) -> name``, ``session_info() -> dict`` (added
    to the file's session record) and ``run(scene, batches, device, threads, progress)``, which
    yields ``(idx, result)`` once per piece of work, in any order, each piece a subset of one
    batch and its result a :class:`vibsand.io.batch.BatchResult`; ``progress(x)`` adds x members
    to the bar. ``vibsand.scan.distributed`` has a Dask one.
    """

    def check_device(self, device: str, field: str = "--device") -> str:
        """The device name normalised and checked on this machine (InputError if absent)."""
        return check_device(device, field)

    def session_info(self) -> dict:
        """Nothing to add to the session record for a run in this process."""
        return {}

    def run(self, scene, batches, device, threads, progress=None):
        """(batch indices, BatchResult) for each batch, computed in this process in turn."""
        for idx in batches:
            yield idx, compute_batch(scene, idx, device, threads, progress)
