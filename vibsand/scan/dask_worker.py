"""The worker side of a sharded scan: what runs inside a Dask worker process.

Each worker claims a per-host slot (:func:`claim_slot`, an flock held for the life of the process), gets
a Warp kernel cache of its own for that slot (seeded from the single-process cache, :func:`seed_cache`),
starts Warp and picks its device (:class:`VibsandWorker`, the plugin that prepares it); a chunk is
computed by the task :func:`run_chunk` with :func:`vibsand.scan.batch.compute_batch` and handed back to the
client (:mod:`vibsand.scan.distributed`), which alone writes the file, as a :class:`ChunkReport`: its
:class:`vibsand.io.batch.BatchResult` and where and how long it was computed.
"""
from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass

import numpy as np

from vibsand.errors import InputError
from vibsand.io.batch import BatchResult
from vibsand.scan.batch import compute_batch
from vibsand.scan.workplan import device_for_slot
from vibsand.sim.machine import device_name
from vibsand.sim.warp_setup import default_cache_dir, initialized
from vibsand.sim.warp_setup import warp as _warp
from vibsand.vocabulary import is_cuda, normalize_device

__all__ = ["VibsandWorker", "DistributedError", "ChunkReport", "claim_slot", "worker_cache_root", "seed_cache",
           "main_cache_dir", "worker_info", "scene_task", "run_chunk", "PLUGIN_NAME", "TOPIC"]

PLUGIN_NAME = "vibsand-worker"
TOPIC = "vibsand-progress"


class DistributedError(RuntimeError):
    """A chunk could not be computed on the cluster (finished members are kept: rerun to resume)."""


@dataclass(frozen=True, eq=False)
class ChunkReport:
    """What a worker hands back for one chunk (:func:`run_chunk`).

    chunk        the chunk's id: its first member index
    idx          (m,) int64: the chunk's member indices, increasing
    result       the members' :class:`vibsand.io.batch.BatchResult`, in `idx` order (not classified)
    worker       the worker's address
    device       the device it ran on ("cpu", "cuda:0", ...)
    seconds      wall seconds of the task
    cpu_seconds  CPU seconds of the task's thread
    """

    chunk: int
    idx: np.ndarray
    result: BatchResult
    worker: str
    device: str
    seconds: float
    cpu_seconds: float


# --------------------------------------------------------------------------- worker side
def worker_cache_root() -> str:
    """Where per-worker Warp kernel caches live: $VIBSAND_WORKER_CACHE, else ~/.cache/vibsand/warp-workers."""
    root = os.environ.get("VIBSAND_WORKER_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "vibsand", "warp-workers")
    return root


_SLOT = None  # (root, slot, fd) claimed by this process; held until it exits
_MAIN_CACHE_ENV = os.environ.get("WARP_CACHE_PATH")  # before a worker points it at its slot


def claim_slot(lock_dir: str, max_slots: int = 4096):
    """(slot, fd): the lowest k whose ``slot-k.lock`` in `lock_dir` no live process holds.

    The flock is released by the kernel when the process dies, so a restarted worker gets
    a free slot (usually the one its predecessor held, with its warm kernel cache).
    """
    import fcntl

    os.makedirs(lock_dir, exist_ok=True)
    for k in range(max_slots):
        fd = os.open(os.path.join(lock_dir, f"slot-{k}.lock"), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        return k, fd
    raise RuntimeError(f"no free worker slot in {lock_dir} (more than {max_slots} workers on one host?)")


def _process_slot(root: str) -> int:
    global _SLOT
    if _SLOT is None or _SLOT[0] != root:
        host = socket.gethostname() or "host"
        slot, fd = claim_slot(os.path.join(root, host))
        _SLOT = (root, slot, fd)
    return _SLOT[1]


def main_cache_dir() -> str | None:
    """The Warp kernel cache a single-process run uses (WARP_CACHE_PATH or Warp's default)."""
    ver = _warp_version()
    if _MAIN_CACHE_ENV:
        return os.path.join(os.path.realpath(_MAIN_CACHE_ENV), ver)
    return default_cache_dir(ver)


def seed_cache(dst: str, src: str | None) -> int:
    """Hard-link (else copy) the finished kernel modules of `src` that `dst` lacks; returns how many.

    Warp builds a module in a private directory and renames it into place, and replaces files
    rather than rewriting them, so a ``wp_*`` directory of the main cache is complete and a
    link to its files is never changed under the worker. A new worker slot thus starts with
    whatever single-process runs compiled, instead of compiling it again.
    """
    import re
    import shutil

    if not src or not os.path.isdir(src) or os.path.realpath(src) == os.path.realpath(dst):
        return 0
    os.makedirs(dst, exist_ok=True)
    temp = re.compile(r"_p\d+_t\d+$")
    n = 0
    for name in os.listdir(src):
        s, d = os.path.join(src, name), os.path.join(dst, name)
        if not name.startswith("wp_") or temp.search(name) or os.path.exists(d) or not os.path.isdir(s):
            continue
        tmp = f"{d}_p{os.getpid()}_t0"
        try:
            def link(a, b):
                try:
                    os.link(a, b)
                except OSError:
                    shutil.copy2(a, b)

            shutil.copytree(s, tmp, copy_function=link)
            os.rename(tmp, d)
            n += 1
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
    return n


def _warp_version() -> str:
    try:
        from importlib.metadata import version

        return version("warp-lang")
    except Exception:  # pragma: no cover
        return "unknown"


try:  # the plugin base class, when dask is there (this module imports without it)
    from distributed import WorkerPlugin as _PluginBase
except ImportError:  # pragma: no cover - exercised only without dask
    _PluginBase = object


class VibsandWorker(_PluginBase):
    """Prepares a Dask worker for vibsand chunks: slot, own Warp kernel cache, Warp, device.

    requested     the run's device kind: "cpu", or "cuda"/"cuda:N" (every GPU of the host)
    cuda_devices  the host's GPUs as names; None: ask Warp. Given (tests), it is trusted
    cache_root    root of the per-slot kernel caches (default :func:`worker_cache_root`)
    """

    name = PLUGIN_NAME

    def __init__(self, requested: str = "cpu", cuda_devices=None, cache_root: str | None = None):
        self.requested = requested
        self.cuda_devices = None if cuda_devices is None else [str(d) for d in cuda_devices]
        self.cache_root = cache_root
        self.device = None
        self.device_name = None
        self.slot = None
        self.cache_dir = None
        self.error = None
        self.seeded = 0

    def setup(self, worker=None):
        """On a worker's start: its slot on the host and a kernel cache of its own, then Warp started on its device."""
        try:
            root = self.cache_root or worker_cache_root()
            self.slot = _process_slot(root)
            host = socket.gethostname() or "host"
            slot_dir = os.path.join(root, host, f"slot-{self.slot}")
            os.makedirs(slot_dir, exist_ok=True)
            self.seeded = seed_cache(os.path.join(slot_dir, _warp_version()), main_cache_dir())
            os.environ["WARP_CACHE_PATH"] = slot_dir   # for anything this process starts
            import warp as wp

            if not _warp_initialized():
                wp.config.kernel_cache_dir = slot_dir   # Warp adds its version directory
            else:  # Warp already runs here: switch its cache (it is read at every module load)
                wp.config.kernel_cache_dir = os.path.join(slot_dir, _warp_version())
                os.makedirs(wp.config.kernel_cache_dir, exist_ok=True)
            wp = _warp()
            self.cache_dir = str(wp.config.kernel_cache_dir)
            pinned = os.environ.get("VIBSAND_DEVICE") if is_cuda(self.requested) else None
            if pinned:
                dev = normalize_device(pinned, "VIBSAND_DEVICE")
            else:
                devs = self.cuda_devices if self.cuda_devices is not None else \
                    [str(d) for d in wp.get_cuda_devices()]
                dev = device_for_slot(self.requested, self.slot, devs)
            if self.cuda_devices is None or pinned:
                wp.get_device(dev)  # raises where it does not exist
            if dev != "cpu" and self.cuda_devices is None:
                wp.set_device(dev)
            self.device = dev
            self.device_name = device_name(dev)
            self.error = None
        except Exception as e:  # reported to the client by check_device, never a dead worker
            self.error = f"{type(e).__name__}: {e}"

    def info(self) -> dict:
        """What the worker reports to the session record: device, slot, cache, host, pid, error."""
        return {"device": self.device, "device_name": self.device_name,
                "slot": self.slot, "cache_dir": self.cache_dir, "error": self.error, "seeded_modules": self.seeded,
                "pid": os.getpid(), "host": socket.gethostname()}


def _warp_initialized() -> bool:
    return initialized()


def worker_info(dask_worker=None) -> dict:
    """What this worker's plugin reports (:meth:`VibsandWorker.info`), or an error where it was not set up; run on
    every worker by the client (``client.run``)."""
    plug = dask_worker.plugins.get(PLUGIN_NAME) if dask_worker is not None else None
    if plug is None:
        return {"device": None, "error": "vibsand worker plugin not set up", "pid": os.getpid(),
                "host": socket.gethostname()}
    return plug.info()


def scene_task(scene):
    """A task whose result is the scene: every chunk depends on it, so each worker fetches it once,
    and a scheduler that loses every copy recomputes it from the graph (unlike scattered data)."""
    return scene


def run_chunk(scene, run_id: str, chunk_id: int, idx) -> ChunkReport:
    """The task: compute one chunk on this worker's device and hand its result back."""
    from distributed import get_worker

    w = get_worker()
    plug = w.plugins.get(PLUGIN_NAME)
    if plug is None or plug.error or plug.device is None:
        raise DistributedError(f"worker {w.address} is not set up for vibsand: "
                               f"{plug.error if plug is not None else 'no plugin'}")
    state = {"members": 0.0, "sent": 0.0}

    def progress(x):
        state["members"] += x
        now = time.monotonic()
        if now - state["sent"] >= 0.25:
            state["sent"] = now
            try:
                w.log_event(TOPIC, {"run": run_id, "chunk": int(chunk_id), "members": float(state["members"])})
            except Exception:  # progress is best effort
                pass

    t0, c0 = time.perf_counter(), time.thread_time()
    try:
        res = compute_batch(scene, np.asarray(idx, dtype=np.int64), plug.device, 1, progress)
    except InputError as e:  # not picklable as is; the client turns it into a clean error
        raise DistributedError(f"on worker {w.address}: {e}") from None
    return ChunkReport(chunk=int(chunk_id), idx=np.asarray(idx, dtype=np.int64), result=res, worker=w.address,
                       device=plug.device, seconds=time.perf_counter() - t0, cpu_seconds=time.thread_time() - c0)
