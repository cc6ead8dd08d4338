"""Scans sharded over processes, GPUs and hosts with Dask distributed (``pip install 'vibsand[dist]'``).

``vibsand run SCENE --workers [N]`` starts a local cluster (one worker process per CPU core, or
one per GPU with a CUDA device, one thread each); ``--scheduler ADDRESS`` uses a running one.
docs/scale-out.md has the commands and the measurements. How it works:

* **Chunks.** The members still to run are cut into the runner's fixed, aligned batches
  (:func:`vibsand.scan.runner.plan_batches`), and the batches into chunks: on CPUs guided ones
  (:func:`guided_chunks`: big first, about one member at the end, so that the workers finish
  together), on GPUs even ones, 2 per worker (:func:`make_chunks`). A chunk is always a
  subset of one batch, and its id is its first member index. Every member
  computes the same alone or in any ensemble (the solver's guarantee), so the results do not
  depend on the chunking, the worker or the order: a sharded scan equals a single-process one
  bit for bit on the same kind of device.
* **Only the client writes.** A worker runs :func:`vibsand.scan.runner.compute_batch` for its chunk
  and returns the arrays; the client commits each chunk exactly once (keyed by chunk id) with
  :func:`vibsand.scan.runner.commit_batch`, the same write / fsync / verdict / done sequence as a
  single-process run, in the order the chunks finish. Resume is the runner's: members marked
  done are never submitted again.
* **Workers.** A :class:`VibsandWorker` plugin prepares every worker, including ones that join
  or are restarted later: it claims a per-host slot k (an flock held for the life of the
  process), points Warp's kernel cache at its own directory for that slot (no two live
  processes compile into one directory; a restarted worker reuses the slot's warm cache),
  initialises Warp and picks the device: ``cpu``, or GPU ``cuda:(k mod G)`` of the G GPUs of
  its host when the run asks for CUDA. ``VIBSAND_DEVICE=cuda:3`` in a worker's environment
  pins it to that GPU instead (for CUDA runs).
* **Failures.** A worker that dies loses its chunk; the scheduler reruns it on another worker
  (and a finished result held by a dead worker is recomputed). After the scheduler gives up on
  a chunk (``distributed.scheduler.allowed-failures`` deaths, KilledWorker), the client
  resubmits it up to ``max_resubmits`` times. Progress events from the workers are aggregated
  per chunk (the most members any attempt reported), so a rerun never counts twice.
"""
from __future__ import annotations

import math
import os
import socket
import sys
import threading
import time
import uuid
from contextlib import contextmanager

import numpy as np

from vibsand.errors import InputError
from vibsand.sim.machine import cpu_count, device_name
from vibsand.vocabulary import is_cuda, normalize_device

__all__ = ["DaskBackend", "VibsandWorker", "DistributedError", "dask_backend", "run_scene_distributed",
           "make_chunks", "guided_chunks", "device_for_slot", "plan_local_devices", "default_workers", "claim_slot",
           "worker_cache_root", "require_dask", "cuda_devices_here"]

PLUGIN_NAME = "vibsand-worker"
TOPIC = "vibsand-progress"
CHUNKS_PER_WORKER = {"cuda": 2}
# A local cluster runs lean: no statistical profiler (a stack sample of the running task every
# 10 ms), no GIL monitor, and slower system / memory / event-loop monitors. On a machine whose
# every core runs a worker, their CPU is taken from the chunks (measured on 2 cores: idle
# overhead 0.07 -> 0.03 cores, scheduler included). A cluster named by --scheduler keeps its own.
LEAN_CONFIG = {"distributed.worker.profile.enabled": False,
               "distributed.admin.system-monitor.gil.enabled": False,
               "distributed.admin.system-monitor.interval": "2s",
               "distributed.admin.tick.interval": "100ms",
               "distributed.worker.memory.monitor-interval": "1s"}


class DistributedError(RuntimeError):
    """A chunk could not be computed on the cluster (finished members are kept: rerun to resume)."""


def require_dask(field: str = "--workers", value=None):
    """Import dask.distributed, or an InputError naming the option that needs it."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError(field, value, "needs dask.distributed, which is not installed: "
                         "pip install 'vibsand[dist]' (or pip install 'dask[distributed]')") from None
    return distributed


# --------------------------------------------------------------------------- planning (pure)
def default_workers(device: str, n_cpus: int, cuda_devices) -> int:
    """Workers of a local cluster when --workers gives no number: one per core, or one per GPU."""
    if is_cuda(device):
        if not cuda_devices:
            raise InputError("--device", device, "no CUDA device here; use --device cpu")
        return len(cuda_devices)
    return max(1, int(n_cpus))


def device_for_slot(requested: str, slot: int, cuda_devices) -> str:
    """The device of the worker in host slot `slot`: cpu, or the slot's GPU (round robin)."""
    if not is_cuda(requested):
        return "cpu"
    devs = list(cuda_devices)
    if not devs:
        raise InputError("--device", requested, "this worker's host has no CUDA device")
    return str(devs[int(slot) % len(devs)])


def plan_local_devices(requested: str, n_workers: int, cuda_devices) -> list:
    """The devices of a local cluster's workers: slots 0..n-1 (each worker claims one)."""
    return [device_for_slot(requested, k, cuda_devices) for k in range(int(n_workers))]


def make_chunks(batches, n_target: int) -> list:
    """Split the runner's batches into at least `n_target` chunks where the members allow it.

    Every chunk is a consecutive piece of one batch (so of one aligned block), in member order;
    the chunks of a batch have sizes differing by at most one. Batches are kept whole when
    there are already `n_target` of them.
    """
    batches = [np.asarray(b, dtype=np.int64) for b in batches if np.asarray(b).size]
    total = sum(b.size for b in batches)
    if not batches or len(batches) >= n_target:
        return batches
    size = max(1, math.ceil(total / max(1, int(n_target))))
    out = []
    for b in batches:
        out.extend(np.array_split(b, math.ceil(b.size / size)))
    return out


def guided_chunks(batches, n_workers: int, min_size: int = 1) -> list:
    """Chunks that shrink towards the end of the scan (guided self-scheduling), inside batches.

    Each chunk takes ceil(R / (2 n_workers)) of the R members still unassigned (at least
    `min_size`), cut again at batch boundaries. The first chunks are big (few commits, little
    per-chunk overhead), the last ones a member or so, so that no worker is left computing a
    big chunk while the others idle: the tail of the scan is at most about one member long.
    Dask hands out tasks in submission order, so the big chunks go first.
    """
    batches = [np.asarray(b, dtype=np.int64) for b in batches if np.asarray(b).size]
    left = sum(b.size for b in batches)
    k = 2 * max(1, int(n_workers))
    out = []
    for b in batches:
        i = 0
        while i < b.size:
            size = min(b.size - i, max(int(min_size), math.ceil(left / k)))
            out.append(b[i:i + size])
            i += size
            left -= size
    return out


def cuda_devices_here() -> list:
    """The CUDA devices of this process's machine ("cuda:0", ...); [] without any."""
    from vibsand.sim.warp_setup import warp as _warp

    wp = _warp()
    return [str(d) for d in wp.get_cuda_devices()]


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
    from vibsand.sim.warp_setup import default_cache_dir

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
            from vibsand.sim.warp_setup import warp as _warp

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
    from vibsand.sim.warp_setup import initialized

    return initialized()


def _worker_info(dask_worker=None) -> dict:
    plug = dask_worker.plugins.get(PLUGIN_NAME) if dask_worker is not None else None
    if plug is None:
        return {"device": None, "error": "vibsand worker plugin not set up", "pid": os.getpid(),
                "host": socket.gethostname()}
    return plug.info()


def _scene_task(scene):
    """A task whose result is the scene: every chunk depends on it, so each worker fetches it once,
    and a scheduler that loses every copy recomputes it from the graph (unlike scattered data)."""
    return scene


def _run_chunk(scene, run_id: str, chunk_id: int, idx):
    """The task: compute one chunk on this worker's device and hand the arrays back."""
    from distributed import get_worker

    from vibsand.scan.runner import compute_batch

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
    return {"chunk": int(chunk_id), "idx": np.asarray(idx, dtype=np.int64), "res": res, "worker": w.address,
            "device": plug.device, "seconds": time.perf_counter() - t0, "cpu_seconds": time.thread_time() - c0}


# --------------------------------------------------------------------------- client side
class DaskBackend:
    """A :class:`vibsand.scan.runner.LocalBackend` look-alike that computes chunks on a Dask cluster.

    client             a connected ``distributed.Client``
    chunks_per_worker  even chunks, at least this many per worker (default: guided chunks on CPU,
                       2 per worker on CUDA)
    cuda_devices       fake GPU names for the workers (tests); None: each worker asks Warp
    max_resubmits      resubmissions of a chunk after the scheduler gave up on it (KilledWorker)
    """

    def __init__(self, client, *, chunks_per_worker: int | None = None, cuda_devices=None,
                 cache_root: str | None = None, max_resubmits: int = 2, log=None):
        self.client = client
        self.chunks_per_worker = chunks_per_worker
        self.cuda_devices = cuda_devices
        self.cache_root = cache_root
        self.max_resubmits = int(max_resubmits)
        self.workers: dict = {}
        self.requested = None
        self.stats = {"chunks": 0, "resubmitted": 0, "per_worker": {}}
        self.log = log or (lambda msg: print(f"vibsand: {msg}", file=sys.stderr))

    # -- the backend protocol ------------------------------------------------------------
    def check_device(self, device: str, field: str = "--device") -> str:
        """The device name normalised, and the worker plugin registered for it (each worker checks it there)."""
        name = normalize_device(device, field)
        if self.requested != name:
            plugin = VibsandWorker(name, cuda_devices=self.cuda_devices, cache_root=self.cache_root)
            self.client.register_plugin(plugin, name=PLUGIN_NAME)
            self.requested = name
        self.workers = self._collect()
        if not self.workers:
            raise InputError("--scheduler", self.address, "the cluster has no workers")
        bad = {a: i["error"] for a, i in self.workers.items() if i.get("error")}
        if bad:
            a, err = next(iter(sorted(bad.items())))
            raise InputError(field, device, f"worker {a} cannot run it ({len(bad)} of {len(self.workers)} "
                             f"workers failed): {err}")
        return name

    def session_info(self) -> dict:
        """The session record's backend entry: the scheduler and each worker's host, pid and device."""
        return {"backend": "dask", "scheduler": self.address,
                "workers": [{"address": a, "host": i.get("host"), "pid": i.get("pid"), "device": i.get("device"),
                             "device_name": i.get("device_name")} for a, i in sorted(self.workers.items())]}

    @property
    def address(self) -> str:
        """The scheduler's address ("?" where it cannot be asked)."""
        try:
            return str(self.client.scheduler.address)
        except Exception:  # pragma: no cover
            return "?"

    def _collect(self) -> dict:
        return dict(self.client.run(_worker_info))

    def chunks(self, batches, device: str, n_workers: int) -> list:
        """CPU: guided chunks (big first, about a member at the end); CUDA, or chunks_per_worker
        given: the batches split evenly into at least that many chunks per worker (a GPU chunk
        is one launch, and a small launch takes about as long as a big one)."""
        if self.chunks_per_worker is None and not is_cuda(device):
            return guided_chunks(batches, n_workers)
        per = self.chunks_per_worker or CHUNKS_PER_WORKER["cuda"]
        return make_chunks(batches, max(1, int(per) * max(1, int(n_workers))))

    def run(self, scene, batches, device, threads=1, progress=None):
        """Yield (idx, result) per chunk as chunks finish; each chunk is yielded exactly once."""
        from distributed import as_completed

        try:
            from distributed import KilledWorker
        except ImportError:  # pragma: no cover
            from distributed.scheduler import KilledWorker

        client = self.client
        n_workers = max(1, len(client.nthreads()))
        chunks = self.chunks(batches, device, n_workers)
        if not chunks:
            return
        run_id = uuid.uuid4().hex[:12]
        # the Scene itself (a refined scene has members its text does not list), sent once
        import warnings

        with warnings.catch_warnings():  # a big scan's member table is big, and sent once on purpose
            warnings.filterwarnings("ignore", message=".*[Ll]arge object.*")
            ref = client.submit(_scene_task, scene, key=f"vibsand-scene-{run_id}", pure=False)
        sizes = {int(c[0]): int(c.size) for c in chunks}
        lock = threading.Lock()
        seen = {cid: 0.0 for cid in sizes}
        written = set()

        def bump(cid, members):
            with lock:
                if cid not in seen or cid in written:
                    return
                new = min(float(members), float(sizes[cid]))
                if new > seen[cid]:
                    d = new - seen[cid]
                    seen[cid] = new
                    if progress is not None:
                        progress(d)

        def on_event(event):
            try:
                msg = event[1]
                if msg.get("run") == run_id:
                    bump(int(msg["chunk"]), msg["members"])
            except Exception:  # pragma: no cover - a malformed event must not stop the run
                pass

        subscribed = False
        if progress is not None:
            try:
                client.subscribe_topic(TOPIC, on_event)
                subscribed = True
            except Exception:  # pragma: no cover - progress per chunk only
                pass
        attempts = {cid: 0 for cid in sizes}

        def submit(c, attempt):
            cid = int(c[0])
            key = f"vibsand-chunk-{run_id}-{cid}" + (f"-r{attempt}" if attempt else "")
            return client.submit(_run_chunk, ref, run_id, cid, c, key=key, pure=False)

        by_key = {}
        futs = []
        for c in chunks:
            f = submit(c, 0)
            by_key[f.key] = c
            futs.append(f)
        ac = as_completed(futs)
        pending = set(futs)
        try:
            for fut in ac:
                pending.discard(fut)
                c = by_key.pop(fut.key)
                cid = int(c[0])
                if fut.status == "error":
                    exc = fut.exception()
                    if isinstance(exc, KilledWorker) and attempts[cid] < self.max_resubmits:
                        attempts[cid] += 1
                        self.stats["resubmitted"] += 1
                        self.log(f"chunk {cid} ({c.size} members) lost its workers; resubmitting "
                                 f"({attempts[cid]}/{self.max_resubmits})")
                        nf = submit(c, attempts[cid])
                        by_key[nf.key] = c
                        pending.add(nf)
                        ac.add(nf)
                        fut.release()
                        continue
                    if isinstance(exc, InputError):
                        raise exc
                    raise DistributedError(f"chunk {cid} (members {int(c[0])}..{int(c[-1])}) failed on the "
                                           f"cluster: {type(exc).__name__}: {exc}") from exc
                if fut.status == "cancelled":
                    raise DistributedError(f"chunk {cid} was cancelled on the cluster")
                out = fut.result()
                fut.release()
                if cid in written:  # pragma: no cover - a key is computed once; never write twice
                    continue
                if out["chunk"] != cid or not np.array_equal(out["idx"], c):
                    raise DistributedError(f"chunk {cid}: the worker returned members of another chunk")
                with lock:
                    rest = sizes[cid] - seen[cid]
                    written.add(cid)
                if progress is not None and rest > 0:
                    progress(rest)
                self.stats["chunks"] += 1
                pw = self.stats["per_worker"].setdefault(out["worker"], {"chunks": 0, "members": 0, "seconds": 0.0,
                                                                       "cpu_seconds": 0.0, "device": out["device"]})
                pw["chunks"] += 1
                pw["members"] += int(c.size)
                pw["seconds"] += float(out["seconds"])
                pw["cpu_seconds"] += float(out.get("cpu_seconds", 0.0))
                yield c, out["res"]
            missing = set(sizes) - written
            if missing:  # pragma: no cover - as_completed returns every future
                raise DistributedError(f"{len(missing)} chunks never came back")
        finally:
            for f in list(pending) + [ref]:
                try:
                    f.cancel()
                except Exception:  # pragma: no cover
                    pass
            if subscribed:
                try:
                    client.unsubscribe_topic(TOPIC)
                except Exception:  # pragma: no cover
                    pass


@contextmanager
def dask_backend(device: str = "cpu", *, workers=None, scheduler: str | None = None, chunks_per_worker=None,
                 cuda_devices=None, cache_root: str | None = None, log=None, timeout: float = 60.0):
    """A :class:`DaskBackend` on a local cluster of `workers` processes, or on `scheduler`.

    workers    None / "auto" / 0: one per CPU core (cpu) or one per GPU (cuda), else a count
    scheduler  an address (tcp://host:8786) or a scheduler file written by
               ``dask scheduler --scheduler-file``; the cluster is used, not started or stopped
    """
    require_dask("--scheduler" if scheduler else "--workers", scheduler or workers)
    import logging

    from distributed import Client, LocalCluster

    cluster = None
    t0 = time.perf_counter()
    if scheduler is not None and workers not in (None, "auto", 0):
        raise InputError("--workers", workers, "give either --workers (a local cluster) or --scheduler (a running one)")
    if scheduler is not None:
        try:
            if os.path.isfile(scheduler):
                client = Client(scheduler_file=scheduler, timeout=timeout)
            else:
                client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as e:
            raise InputError("--scheduler", scheduler, f"cannot connect: {e}") from None
        try:
            client.wait_for_workers(1, timeout=timeout)
        except Exception:
            client.close()
            raise InputError("--scheduler", scheduler, f"no worker joined within {timeout:g} s") from None
    else:
        dev = normalize_device(device)
        gpus = (cuda_devices if cuda_devices is not None else cuda_devices_here()) if is_cuda(dev) else []
        if workers in (None, "auto", 0):
            n = default_workers(dev, cpu_count(), gpus)
        else:
            n = int(workers)
            if not 1 <= n <= 1024:
                raise InputError("--workers", workers, "allowed range is [1, 1024]")
            if is_cuda(dev) and not gpus:
                raise InputError("--device", device, "no CUDA device here; use --device cpu")
        # no dashboard; the scheduler's small HTTP server (health, metrics) on a free port
        import dask

        with dask.config.set(LEAN_CONFIG):  # the nannies hand it to their workers
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                   silence_logs=logging.ERROR)
        client = Client(cluster)
    backend = DaskBackend(client, chunks_per_worker=chunks_per_worker, cuda_devices=cuda_devices,
                          cache_root=cache_root, log=log)
    backend.started_seconds = time.perf_counter() - t0
    try:
        yield backend
    finally:
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()


def run_scene_distributed(scene, out, *, workers=None, scheduler=None, device=None, chunks_per_worker=None,
                          cuda_devices=None, cache_root=None, **kw):
    """:func:`vibsand.scan.runner.run_scene` on a Dask cluster; returns (summary, backend stats)."""
    from vibsand.scan.runner import run_scene

    dev = device or scene.numerics.device
    with dask_backend(dev, workers=workers, scheduler=scheduler, chunks_per_worker=chunks_per_worker,
                      cuda_devices=cuda_devices, cache_root=cache_root) as backend:
        summary = run_scene(scene, out, device=device, backend=backend, **kw)
        stats = dict(backend.stats, started_seconds=backend.started_seconds, workers=backend.session_info()["workers"])
    return summary, stats


def parse_workers(text: str):
    """argparse type of --workers: a count in [1, 1024] or 'auto'."""
    if text == "auto":
        return "auto"
    try:
        n = int(text)
    except ValueError:
        raise InputError("--workers", text, "a worker count in [1, 1024] or 'auto'") from None
    if not 1 <= n <= 1024:
        raise InputError("--workers", text, "allowed range is [1, 1024]")
    return n


def cli_run(args, scene, out: str, command: str) -> int:
    """`vibsand run ... --workers/--scheduler`: the distributed half of the run command."""
    from vibsand.io.store import StoreError

    if args.threads is not None:
        raise InputError("--threads", args.threads, "applies to a single-process run; with --workers or "
                         "--scheduler every worker process runs one thread")
    workers = args.workers
    if isinstance(workers, str) and workers != "auto":
        workers = parse_workers(workers)
    if args.scheduler is not None and workers not in (None, "auto", 0):  # a usage error, with or without dask
        raise InputError("--workers", workers, "give either --workers (a local cluster) or --scheduler (a running one)")
    require_dask("--scheduler" if args.scheduler else "--workers", args.scheduler or workers)
    from vibsand.scan.runner import run_scene

    dev = args.device or scene.numerics.device
    try:
        with dask_backend(dev, workers=workers, scheduler=args.scheduler) as backend:
            summary = run_scene(scene, out, device=args.device, overwrite=args.overwrite,
                                batch_size=args.batch_size, progress=not args.no_progress,
                                max_batches=args.max_batches, command=command, backend=backend)
            st = backend.stats
            info = backend.session_info()
    except StoreError as e:
        print(f"vibsand: error: {e}; members finished so far are kept: rerun to resume", file=sys.stderr)
        return 1
    except DistributedError as e:
        print(f"vibsand: error: {e}; members finished so far are kept: rerun to resume", file=sys.stderr)
        return 1
    for line in summary.lines():
        print(line)
    devs = sorted({w["device"] for w in info["workers"]})
    print(f"dask: {len(info['workers'])} workers ({', '.join(devs)}) at {info['scheduler']}, started in "
          f"{backend.started_seconds:.1f} s; {st['chunks']} chunks" +
          (f", {st['resubmitted']} resubmitted" if st["resubmitted"] else ""))
    return 0
