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
"""
from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from vibsand.errors import InputError
from vibsand.io.store import ScanFile
from vibsand.kernels.observe import NOBS, OBS
from vibsand.sim import compile_note, machine
from vibsand.sim.forms import check_form
from vibsand.sim.warp_setup import warp as _warp  # Warp started once, quietly (vibsand.sim.warp_setup)
from vibsand.vocabulary import canonical_device

__all__ = ["run_scene", "RunSummary", "check_device", "check_memory", "check_cost", "steps_per_period", "plan_batches",
           "compute_batch", "commit_batch", "LocalBackend", "TimeSplit"]

BATCH_BYTES = 512 << 20  # memory budget of one batch's buffers


@dataclass
class RunSummary:
    path: str
    n_members: int
    n_done_before: int
    n_run: int
    complete: bool
    seconds: float
    resumed: bool
    device: str
    verdict_counts: dict = field(default_factory=dict)
    ramp: dict | None = None
    refine: list | None = None  # lines about the refinement rounds
    notes: list = field(default_factory=list)  # a rebuild from the journal, members rerun after a failed check
    split: dict | None = None  # seconds of this run in kernel, host and HDF5 (:class:`TimeSplit`)

    def lines(self) -> list:
        """The lines `vibsand run` prints for the run: members, time, its split and the verdicts."""
        out = []
        rate = self.n_run / self.seconds if self.seconds > 0 else float("nan")
        state = "complete" if self.complete else "incomplete (rerun the same command to resume)"
        out.append(f"{self.path}: {self.n_members} members, {self.n_run} run now in {self.seconds:.1f} s "
                   f"({rate:.2f} members/s) on {self.device}; {state}")
        if self.resumed:
            out.append(f"resumed: {self.n_done_before} members were already done")
        if self.split:
            out.append("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.split.items()))
        if self.verdict_counts:
            out.append("verdicts: " + ", ".join(f"{k} {v}" for k, v in self.verdict_counts.items()))
        if self.ramp:
            for line in self.ramp.get("lines", []):
                out.append(line)
        out.extend(self.refine or [])
        out.extend(self.notes)
        return out


@dataclass
class TimeSplit:
    """Where a run's wall time went, in seconds.

    ``kernel``: inside the ensembles' launches, from the first launch of a window to its
    observables on the host (``Ensemble.run``; with several CPU threads, their sum divided by
    the number of threads); ``HDF5``: the journal, the file's writes and syncs, and the last
    pass that completes the file; ``host``: the rest (ensembles and initial states built,
    results gathered, verdicts).
    """

    kernel: float = 0.0
    io: float = 0.0

    def as_dict(self, wall: float) -> dict:
        """{kernel, host, HDF5} seconds, host being the wall time less the other two."""
        return {"kernel": self.kernel, "host": max(0.0, wall - self.kernel - self.io), "HDF5": self.io}


#: the key of a batch's result that carries its kernel seconds (summed over its shards; no array)
KERNEL_SECONDS = "_kernel_seconds"


def check_device(device: str, field: str = "--device") -> str:
    """Normalise and check a Warp device name (InputError if it does not exist)."""
    wp = _warp()
    name = canonical_device(device)
    try:
        wp.get_device(name)
    except Exception:
        avail = [str(d) for d in wp.get_devices()]
        why = "; Warp found no CUDA driver" if name.startswith("cuda") and not wp.get_cuda_driver_version() else ""
        raise InputError(field, device, "no such device here; available: " + ", ".join(avail) + why) from None
    return name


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


def _per_member_bytes(scene) -> int:

    n = scene.max_cells
    b = scene.periods * NOBS * 8 + 2 * scene.n_snapshots * n * 8 + 8 * n * 8
    return max(1, b)


def _memory_cap() -> int:
    """The most one member's run buffers may take: see :func:`_memory_limit`."""
    return _memory_limit()[0]


#: a batch's buffers exist several times over at the end of a batch (the results, their merge, the
#: journal's compressed copy, the read-back for the digests): a process limit is divided by this
_LIMIT_SHARE = 4


def _proc_status_bytes(field: str):
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _memory_limit() -> tuple:
    """(bytes, why): a quarter of this machine's memory, or less where RLIMIT_AS (``ulimit -v``, counted
    against the address space this process already maps) or RLIMIT_DATA (``ulimit -d``, against its data
    segment) leaves less: a share of what is left under the limit."""
    try:
        cap = int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")) // 4
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        cap = 4 << 30
    why = "a quarter of this machine's memory"
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return cap, why
    for lim, status, name in ((resource.RLIMIT_AS, "VmSize", "the address-space limit (ulimit -v)"),
                              (resource.RLIMIT_DATA, "VmData", "the data-segment limit (ulimit -d)")):
        soft = resource.getrlimit(lim)[0]
        if soft == resource.RLIM_INFINITY:
            continue
        used = _proc_status_bytes(status) or 0
        room = max(0, int(soft) - used) // _LIMIT_SHARE
        if room < cap:
            cap, why = room, f"what {name} of {soft / 1e6:.4g} MB leaves this process, shared by a batch's copies"
    return cap, why


def check_memory(scene) -> None:
    """InputError if one member's buffers cannot fit in memory (checked before anything runs).

    A member's whole run is held in memory until its batch is written: its observables (periods x
    NOBS float64), its snapshots and its state. A batch shrinks to fit BATCH_BYTES, but never below
    one member, so a scene of 10^8 periods or of snapshots of 2^20 cells every period would
    otherwise fail in the middle of the run (MemoryError, or the kernel's OOM killer).
    """

    need, (cap, why) = _per_member_bytes(scene), _memory_limit()
    if need <= cap:
        return
    obs = scene.periods * NOBS * 8
    snaps = 2 * scene.n_snapshots * scene.max_cells * 8
    if snaps > obs:
        field, value, fix = "record.snapshot_every", scene.record.snapshot_every, \
            "raise record.snapshot_every, or lower periods or model.cells"
    else:
        field, value, fix = "periods", scene.periods, "lower periods (or split the run into several scenes)"
    raise InputError(field, value, f"one member's results would take {need / 1e9:.3g} GB of memory during the run "
                     f"(observables of every period, snapshots, state), more than {cap / 1e9:.3g} GB "
                     f"({why}): {fix}")


#: a member whose initial state needs more time steps than this per drive period is refused (about a day per
#: period on one CPU core: a typo such as length = 0.001); members beyond FROZEN_STEPS are below the solver's
#: time-step floor (1e-12 of the period) and are frozen at their first step ("time step collapsed"), at no cost
MAX_STEPS_PER_PERIOD = 1e8
FROZEN_STEPS = 1e13


def _rate_terms(scene):
    """(diffusion, wave, friction) terms of each member's stability rate on its initial state, and T."""
    mem = scene.members
    p, st = mem.params, mem.structural
    eff = st["effects"]
    on = {e: np.array([e in x for x in eff]) for e in ("fluidization", "contact", "repose")}
    geo = np.where(np.array([g == "radial" for g in st["geometry"]]), 4.0 / 3.0, 1.0)
    v = np.where(np.array([k == "oscillon" for k in st["ic_kind"]]), p["ic_amp"], 0.0)
    if scene.state is not None:
        v = np.where(np.array([k == "state" for k in st["ic_kind"]]), float(np.max(np.abs(scene.state.v))), v)
    with np.errstate(all="ignore"):
        inv_dx = np.asarray(st["cells"], dtype=np.float64) / p["length"]
        d = np.maximum(p["D1"], p["D2"] * np.where(on["fluidization"], 1.0 + p["eta"], 1.0))
        wave = (v + np.where(on["contact"], np.sqrt(1.0 + p["gamma"]), 0.0)) * inv_dx
        b = p["B0"] * np.where(on["repose"], 1.0 + p["B1"], 1.0)
        return 2.0 * geo * d * inv_dx**2, wave, b, 2.0 * np.pi / p["omega"]


def steps_per_period(scene) -> np.ndarray:
    """(M,) time steps per drive period of each member at its initial state: the drive period over the
    solver's step safety / rate, rate = 2 c max(D1, D2 [1 + eta]) / dx^2 + (|v| [+ sqrt(gamma h)]) / dx +
    B0 [1 + B1] on the flat layer (kernels/step.py; brackets where fluidization, contact, repose are on)."""
    diff, wave, b, T = _rate_terms(scene)
    with np.errstate(all="ignore"):
        return T * (diff + wave + b) / scene.numerics.safety


def _param_field(scene, name: str) -> str:
    sp = scene.space
    for kind, axes in (("grid", sp.grid), ("table", sp.table)):
        if name in dict(axes):
            return f"parameters.{kind}.{name}"
    if any(a.name == name for a in sp.random):
        return f"parameters.random.{name}"
    return f"initial.{name}" if name.startswith("ic_") else f"parameters.{name}"


def check_cost(scene) -> None:
    """InputError for a member that would take more than MAX_STEPS_PER_PERIOD time steps per drive period
    (checked before anything runs; a member so stiff that the solver freezes it at once is let through)."""
    s = steps_per_period(scene)
    bad = np.flatnonzero((s > MAX_STEPS_PER_PERIOD) & (s < FROZEN_STEPS))
    if not bad.size:
        return
    i = int(bad[0])
    diff, wave, b, T = (float(x[i]) for x in _rate_terms(scene))
    p = {k: float(v[i]) for k, v in scene.members.params.items()}
    cells = int(scene.members.structural["cells"][i])
    # name the likeliest culprit: a long period, a stiff friction, a large diffusivity or a fine grid
    if s[i] * p["omega"] / (2.0 * np.pi) <= MAX_STEPS_PER_PERIOD:
        name = "omega"
    elif b >= max(diff, wave):
        name = "B0"
    elif diff >= wave and max(p["D1"], p["D2"]) > 1e2:
        name = "D1" if p["D1"] >= p["D2"] else "D2"
    else:
        name = "length"
    raise InputError(_param_field(scene, name), p[name], f"member {i} would take about {s[i]:.2g} time steps per "
                     f"drive period (cells = {cells}, length = {p['length']:g}, D1 = {p['D1']:g}, D2 = {p['D2']:g}, "
                     f"B0 = {p['B0']:g}, omega = {p['omega']:g}); at most {MAX_STEPS_PER_PERIOD:.0e} are allowed")


def _effective_batch(scene, batch_size: int | None) -> int:
    b = int(batch_size or scene.numerics.batch_size)
    cap = max(1, min(BATCH_BYTES, _memory_cap()) // _per_member_bytes(scene))
    return max(1, min(b, cap))


def _reinjects(scene) -> bool:
    return scene.ramp is not None and scene.ramp.reinject_noise


def _groups(scene, idx: np.ndarray) -> list:
    """[(key, sub-index)] of the members of a batch, in order of first appearance.

    Members are also split by ``has_unit_exponents`` and ``has_unit_metric`` (they select the kernel
    build, as the effect set does), and, for a ramp that re-injects noise, by the noise amplitude
    (``Ensemble.perturb`` takes one amplitude per ensemble); members are independent, so this
    changes no result, and no member's kernel depends on its batch companions.
    """
    from vibsand.sim.solver import has_unit_exponents, has_unit_metric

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


def _make_ensemble(scene, key, sub: np.ndarray, device: str):
    from vibsand.scan.space import STRUCTURAL
    from vibsand.sim.params import SPECS, ParamTable
    from vibsand.sim.solver import Effects, Ensemble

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


def state_initial(scene, sub: np.ndarray, cells: int, boundary: str, *, effects=None, drive: str = "ball",
                  device: str = "cpu"):
    """(h, v), each (len(sub), cells): the scene's stored state remapped to each member's grid
    (``vibsand.io.states.remap``: its cells and its domain length) and carried to the scene's strobe phase;
    the kernel adds the member's noise.

    A state stored at another drive phase (``StoredState.phase``: a file of states at mid-flight, or a run
    sampled at another ``record.strobe_phase``) is first advanced from its phase to the scene's under each
    member's own parameters (float64, no noise; one launch, :func:`carry_to_phase`), so that whatever the
    drive does in between (a landing, a take-off) happens at the member's own Gamma. `effects` and `drive`
    (the members' effect set and drive) are needed only then.
    """
    from vibsand.io.states import StateSet, remap

    st = scene.state
    lengths = scene.members.params["length"][sub]
    if isinstance(st, StateSet):      # select = "nearest": each member its nearest stored state
        states, pick = st.states, st.nearest({a: scene.members.params[a][sub] for a in st.axes}, m=sub.size)
    else:
        states, pick = (st,), np.zeros(sub.size, dtype=np.int64)
    cache = {}
    h = np.empty((sub.size, cells))
    v = np.empty((sub.size, cells))
    for j, (L, k) in enumerate(zip(lengths, pick)):
        key = (float(L), int(k))
        if key not in cache:
            s = states[int(k)]
            cache[key] = remap(s.h, s.v, length=s.length, geometry=s.geometry, boundary=boundary, cells=cells,
                               length_to=key[0], alpha=s.params.get("alpha", 1.0))
        h[j], v[j] = cache[key]
    phase = np.array([states[int(k)].phase for k in pick])
    to = float(scene.record.strobe_phase)
    for ph in np.unique(phase[phase != to]):
        rows = np.flatnonzero(phase == ph)
        if effects is None:
            raise ValueError("state_initial: a state stored at another phase needs the members' effects")
        h[rows], v[rows] = carry_to_phase(scene, sub[rows], h[rows], v[rows], float(ph), to, cells=cells,
                                          effects=effects, drive=drive, device=device)
    return h, v


def carry_to_phase(scene, sub: np.ndarray, h: np.ndarray, v: np.ndarray, phase: float, to: float, *, cells: int,
                   effects, drive: str, device: str):
    """(h, v) (K, cells) at the drive phase `phase` advanced to the next instant at phase `to` (fractions of a
    period), each row under the parameters of the scene's member sub[row] with its noise off: one launch of
    ``Ensemble.advance_fraction`` in float64 (as ``vibsand.orbit.shoot.Orbit.shift`` does for an orbit)."""
    from vibsand.sim.params import SPECS, ParamTable
    from vibsand.sim.solver import Ensemble

    cols = {k: np.asarray(scene.members.params[k][sub], dtype=np.float64).copy() for k in SPECS}
    cols["noise"] = np.zeros(len(sub))
    ens = Ensemble(ParamTable(cols), effects=effects, n_cells=cells, drive=drive, precision="float64",
                   device=device, safety=scene.numerics.safety, strobe_phase=phase, ic="given", initial=(h, v),
                   ball_seed=scene.model["ball_seed"])
    ens.advance_fraction((to - phase) % 1.0)
    return ens.state()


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


def _advance_all(scene, ens, progress=None) -> dict:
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
    res = {"obs": obs, "status": status, "steps": ens.total_steps.astype(np.int64),
           "final_h": h, "final_v": v, "final_t": ens.time, KERNEL_SECONDS: kernel_s}
    if S:
        res["snap_h"], res["snap_v"] = snap_h, snap_v
    return res


def run_group(scene, key, sub: np.ndarray, device: str, progress=None) -> dict:
    """Run one group of members (one ensemble) over the whole scene."""
    return _advance_all(scene, _make_ensemble(scene, key, sub, device), progress)


def _shards(sub: np.ndarray, threads: int) -> list:
    k = max(1, min(threads, sub.size))
    return [a for a in np.array_split(sub, k) if a.size]


def run_batch(scene, idx: np.ndarray, device: str, threads: int = 1, progress=None) -> list:
    """[(sub, result)] for the members `idx` of one batch, split by group and into shards.

    With threads > 1 the shards' ensembles advance concurrently (Warp launches release the
    GIL; on the CPU each launch runs on one core). Members are independent, so the split does
    not change any result.
    """
    tasks = []
    for key, sub in _groups(scene, idx):
        for shard in _shards(sub, threads):
            tasks.append((shard, _make_ensemble(scene, key, shard, device)))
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


def _merge(parts: list, idx: np.ndarray, nmax: int) -> dict:
    """Gather group results back into batch order (padding narrower grids with NaN)."""
    pos = {int(i): k for k, i in enumerate(idx)}
    m = idx.size
    out = {}
    first = parts[0][1]
    for name in ("obs", "status", "steps", "final_t"):
        a = first[name]
        out[name] = np.empty((m,) + a.shape[1:], dtype=a.dtype)
    for name in ("snap_h", "snap_v", "final_h", "final_v"):
        if name in first:
            a = first[name]
            dt = np.result_type(*[p[1][name].dtype for p in parts])
            out[name] = np.full((m,) + a.shape[1:-1] + (nmax,), np.nan, dtype=dt)
    for sub, res in parts:
        rows = [pos[int(i)] for i in sub]
        for name in out:
            val = res[name]
            if name in ("snap_h", "snap_v", "final_h", "final_v"):
                out[name][rows, ..., : val.shape[-1]] = val
            else:
                out[name][rows] = val
    return out


def compute_batch(scene, idx, device: str, threads: int = 1, progress=None) -> dict:
    """The results of members `idx` (increasing; one aligned batch or a part of one), in `idx` order.

    Nothing is written: this is the compute half of a batch, for :class:`LocalBackend` and for
    backends that run batches elsewhere (``vibsand.scan.distributed``) and hand the results back.
    """
    idx = np.asarray(idx, dtype=np.int64)
    try:
        parts = run_batch(scene, idx, device, threads, progress)
        out = _merge(parts, idx, scene.max_cells)
        # shards on several threads run their launches side by side: their wall time, not their sum
        side_by_side = 1 if threads <= 1 else min(threads, len(parts))
        out[KERNEL_SECONDS] = sum(float(r.get(KERNEL_SECONDS, 0.0)) for _, r in parts) / side_by_side
        return out
    except (MemoryError, InputError, KeyboardInterrupt):
        raise
    except Exception as e:  # noqa: BLE001 - only what Warp itself raised is turned into one line
        if not _raised_in_warp(e):
            raise
        from vibsand.sim.warp_setup import WarpStartError, _why

        raise WarpStartError(f"building or running the Warp kernels on {device} failed: {_why(e)}") from None


def _raised_in_warp(e) -> bool:
    """Was the exception raised from within a call into the warp package (a kernel build, a module load)?"""
    tb = e.__traceback__
    while tb is not None:
        if f"{os.sep}warp{os.sep}" in tb.tb_frame.f_code.co_filename:
            return True
        tb = tb.tb_next
    return False


def commit_batch(scene, store, idx, res, split: TimeSplit | None = None) -> None:
    """Make the results of members `idx` durable in the journal (their own file), then write them into the
    HDF5 file, make them durable there, add verdicts, and only then mark them done (vibsand.io.journal).
    The seconds spent writing are added to `split.io`, the batch's kernel seconds to `split.kernel`."""
    idx = np.asarray(idx, dtype=np.int64)
    kernel_s = float(res.pop(KERNEL_SECONDS, 0.0))
    if split is not None:
        split.kernel += kernel_s
    code, metrics = _verdicts(scene, store, idx, res)
    ramp = _ramp_results(scene, res) if scene.ramp is not None else None
    t_io = time.perf_counter()
    try:
        _durable(scene, store, idx, res, code, metrics, ramp)
    finally:
        if split is not None:
            split.io += time.perf_counter() - t_io


def _durable(scene, store, idx, res, code, metrics, ramp) -> None:
    if getattr(store, "journal", None) is not None:
        from vibsand.io.store import StoreError

        try:
            store.journal.write(scene, idx, res, code, metrics, ramp)
        except OSError as e:
            from vibsand.io.store import _reason

            raise StoreError(f"writing the journal {store.journal.dir} failed: {_reason(e)}") from None
    _write(store, idx, res, code, metrics, ramp)


def _write(store, idx, res, code, metrics, ramp) -> None:
    store.write_batch(idx, res)
    store.sync()
    store.write_results(idx, code, metrics, ramp)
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
        idx, res, code, metrics, ramp = got
        keep = np.array([int(i) in pos and left[pos[int(i)]] for i in idx])
        if not keep.any():
            continue
        sel = lambda d, keep=keep: None if d is None else {k: np.asarray(v)[keep] for k, v in d.items()}  # noqa: E731
        _write(store, idx[keep], sel(res), np.asarray(code)[keep], sel(metrics), sel(ramp))
        for i in idx[keep]:
            left[pos[int(i)]] = False
        n += int(keep.sum())
    if n:
        store.notes.append(f"{n} member(s) taken from the journal {j.dir.name}")
    return todo[left]


class LocalBackend:
    """Where :func:`run_scene` computes batches: here, one batch after the other (the default).

    A backend has ``check_device(device, field) -> name``, ``session_info() -> dict`` (added
    to the file's session record) and ``run(scene, batches, device, threads, progress)``, which
    yields ``(idx, result)`` once per piece of work, in any order, each piece a subset of one
    batch; ``progress(x)`` adds x members to the bar. ``vibsand.scan.distributed`` has a Dask one.
    """

    def check_device(self, device: str, field: str = "--device") -> str:
        """The device name normalised and checked on this machine (InputError if absent)."""
        return check_device(device, field)

    def session_info(self) -> dict:
        """Nothing to add to the session record for a run in this process."""
        return {}

    def run(self, scene, batches, device, threads, progress=None):
        """(batch indices, result) for each batch, computed in this process in turn."""
        for idx in batches:
            yield idx, compute_batch(scene, idx, device, threads, progress)


def _verdicts(scene, store, idx, res):
    from vibsand.scan.verdict import classify

    P, K = scene.periods, scene.verdict.last
    last = np.asarray(res["obs"])[:, P - K:P]  # float64 as stored: the same bits the file holds
    mem = scene.members
    domain = mem.params["length"][idx]
    with np.errstate(all="ignore"):
        hm = res["obs"][:, :, OBS["hmin"]]
        hmin_all = np.min(np.where(np.isfinite(hm), hm, np.inf), axis=1)
        mass = res["obs"][:, :, OBS["mass"]]
        m0 = mass[:, :1]
        dev = np.abs(mass - m0) / np.abs(m0)
        drift = np.max(np.where(np.isfinite(dev), dev, -np.inf), axis=1)
        drift = np.where(np.isfinite(drift), drift, np.nan)
    radial = np.array([g == "radial" for g in mem.structural["geometry"][idx]], dtype=bool)
    code, metrics = classify(last, res["status"], domain, scene.verdict, hmin_all=hmin_all, radial=radial)
    metrics["hmin_min"] = np.where(np.isfinite(hmin_all), hmin_all, np.nan)
    metrics["mass_drift"] = drift
    return code, metrics


def _ramp_results(scene, res):
    from vibsand.scan.ramp import onset_decay, onset_decay_valid, step_summary

    r = scene.ramp
    amp = res["obs"][:, :, OBS["amp"]]
    amp_lev, flat_lev = step_summary(amp, r, scene.verdict.last, scene.verdict.flat_amp)
    onset, decay = onset_decay(flat_lev, r.gammas, r.direction)
    onset, decay = onset_decay_valid(onset, decay, res["status"])
    return {"amp": amp_lev, "flat": flat_lev.astype(np.uint8), "onset": onset, "decay": decay}


def _finish(scene, store):
    """Whole-file results once every member is done: verdict counts, ramp statistics."""
    from vibsand.scan.verdict import VERDICTS

    f = ScanFile(store.f)
    v = f.verdicts()
    counts = {name: int((v == k).sum()) for k, name in enumerate(VERDICTS)}
    attrs = {"verdict_counts": json.dumps(counts)}
    ramp = None
    stats = None
    if scene.ramp is not None:
        from vibsand.scan.ramp import seed_stats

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


def _progress_bar(scene, n_before: int):
    """The run's bar: the fraction of the work done (member-periods) with its ETA, and the whole
    members finished so far (written to the file), e.g. ``default:  40%|####  | 2/6 members done [00:12<00:18]``."""
    from tqdm import tqdm

    class _Bar(tqdm):
        done = 0

        @property
        def format_dict(self):
            d = super().format_dict
            d["done"] = self.done
            return d

    bar = _Bar(total=scene.size, initial=n_before, unit="member", file=sys.stderr, dynamic_ncols=True,
               smoothing=0.1, desc=scene.name,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {done}/{total_fmt} members done "
                          "[{elapsed}<{remaining}]")
    bar.done = n_before
    bar.refresh()
    return bar


def _note(line: str) -> None:
    """A line above the progress bar (compile notes)."""
    from tqdm import tqdm

    tqdm.write(f"vibsand: {line}", file=sys.stderr)


def run_scene(scene, out, *, device: str | None = None, overwrite: bool = False, batch_size: int | None = None,
              progress: bool = True, max_batches: int | None = None, threads: int | None = None,
              command: str = "", backend=None) -> RunSummary:
    """Run (or resume) a scene into the HDF5 file `out`.

    `backend` computes the batches (default :class:`LocalBackend`: in this process); whatever
    it is, only this process writes the file.
    """
    from vibsand.io.store import open_output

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
            from vibsand.scan.refine import Refiner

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
        B = _effective_batch(scene, batch_size)
        bar = None
        lock = threading.Lock()
        if progress and (todo.size or (ref is not None and not store.complete)):
            bar = _progress_bar(scene, n_before)
        def upd(x):
            with lock:
                bar.update(x)

        upd = upd if bar is not None else None
        quiet_before = compile_note.listen(_note if bar is not None else None)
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
