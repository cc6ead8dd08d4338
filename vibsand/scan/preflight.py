"""The checks before a run: the device exists, one member's buffers fit in memory, no member needs an
absurd number of time steps per drive period; and the batch size that the memory allows.

:func:`check_device`, :func:`check_memory` and :func:`check_cost` raise :class:`vibsand.errors.InputError`
naming the field to change; :func:`vibsand.scan.runner.run_scene` calls them before it opens its output
(and the command line before it starts a cluster).
"""
from __future__ import annotations

import os

import numpy as np

from vibsand.errors import InputError
from vibsand.kernels.observe import NOBS
from vibsand.sim.warp_setup import warp as _warp  # Warp started once, quietly (vibsand.sim.warp_setup)
from vibsand.vocabulary import canonical_device

__all__ = ["check_device", "check_memory", "check_cost", "steps_per_period", "effective_batch_size", "BATCH_BYTES",
           "MAX_STEPS_PER_PERIOD", "FROZEN_STEPS"]

BATCH_BYTES = 512 << 20  # memory budget of one batch's buffers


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


def effective_batch_size(scene, batch_size: int | None) -> int:
    """The members per batch of a run: `batch_size` (else ``numerics.batch_size``), capped at as many as whose
    run buffers fit in BATCH_BYTES and in the memory this process may use (:func:`_memory_cap`); at least 1."""
    b = int(batch_size or scene.numerics.batch_size)
    cap = max(1, min(BATCH_BYTES, _memory_cap()) // _per_member_bytes(scene))
    return max(1, min(b, cap))
