"""Scans sharded over processes, GPUs and hosts with Dask distributed (``pip install 'vibsand[dist]'``).

``vibsand run SCENE --workers [N]`` starts a local cluster (one worker process per CPU core, or
one per GPU with a CUDA device, one thread each); ``--scheduler ADDRESS`` uses a running one.
docs/scale-out.md has the commands and the measurements. How it works:

* **Chunks.** The members still to run are cut into the runner's fixed, aligned batches
  (:func:`vibsand.scan.batch.plan_batches`), and the batches into chunks: on CPUs guided ones
  (:func:`guided_chunks`: big first, about one member at the end, so that the workers finish
  together), on GPUs even ones, 2 per worker (:func:`make_chunks`). A chunk is always a
  subset of one batch, and its id is its first member index. Every member
  computes the same alone or in any ensemble (the solver's guarantee), so the results do not
  depend on the chunking, the worker or the order: a sharded scan equals a single-process one
  bit for bit on the same kind of device.
* **Only the client writes.** A worker runs :func:`vibsand.scan.batch.compute_batch` for its chunk
  and returns its :class:`vibsand.io.batch.BatchResult` (in a :class:`~vibsand.scan.dask_worker.ChunkReport`);
  the client commits each chunk exactly once (keyed by chunk id) with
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

The pure planning is :mod:`vibsand.scan.workplan`, the worker side (slots, kernel caches, the plugin,
the chunk task) :mod:`vibsand.scan.dask_worker`; this module is the client side: the cluster, the
backend that submits the chunks and hands their results to the runner, and the command line's half.
"""
from __future__ import annotations

import os
import sys
import threading
import time
import uuid
from contextlib import contextmanager

import numpy as np

from vibsand.errors import InputError
from vibsand.io.store import StoreError
from vibsand.scan import runner  # runner.run_scene is looked up at the call: a stand-in set there takes effect
from vibsand.scan.dask_worker import (
    PLUGIN_NAME,
    TOPIC,
    DistributedError,
    VibsandWorker,
    claim_slot,
    run_chunk,
    scene_task,
    worker_cache_root,
    worker_info,
)
from vibsand.scan.dask_worker import seed_cache as seed_cache  # tests/test_distributed.py imports it from here
from vibsand.scan.workplan import default_workers, device_for_slot, guided_chunks, make_chunks, plan_local_devices
from vibsand.sim.machine import cpu_count
from vibsand.sim.warp_setup import warp as _warp
from vibsand.vocabulary import is_cuda, normalize_device

__all__ = ["DaskBackend", "VibsandWorker", "DistributedError", "dask_backend", "run_scene_distributed",
           "make_chunks", "guided_chunks", "device_for_slot", "plan_local_devices", "default_workers", "claim_slot",
           "worker_cache_root", "require_dask", "cuda_devices_here"]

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


def require_dask(field: str = "--workers", value=None):
    """Import dask.distributed, or an InputError naming the option that needs it."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError(field, value, "needs dask.distributed, which is not installed: "
                         "pip install 'vibsand[dist]' (or pip install 'dask[distributed]')") from None
    return distributed


def cuda_devices_here() -> list:
    """The CUDA devices of this process's machine ("cuda:0", ...); [] without any."""
    wp = _warp()
    return [str(d) for d in wp.get_cuda_devices()]


# --------------------------------------------------------------------------- client side
class DaskBackend:
    """A :class:`vibsand.scan.batch.LocalBackend` look-alike that computes chunks on a Dask cluster.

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
        return dict(self.client.run(worker_info))

    def chunks(self, batches, device: str, n_workers: int) -> list:
        """CPU: guided chunks (big first, about a member at the end); CUDA, or chunks_per_worker
        given: the batches split evenly into at least that many chunks per worker (a GPU chunk
        is one launch, and a small launch takes about as long as a big one)."""
        if self.chunks_per_worker is None and not is_cuda(device):
            return guided_chunks(batches, n_workers)
        per = self.chunks_per_worker or CHUNKS_PER_WORKER["cuda"]
        return make_chunks(batches, max(1, int(per) * max(1, int(n_workers))))

    def run(self, scene, batches, device, threads=1, progress=None):
        """Yield (idx, BatchResult) per chunk as chunks finish; each chunk is yielded exactly once."""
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
            ref = client.submit(scene_task, scene, key=f"vibsand-scene-{run_id}", pure=False)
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
            return client.submit(run_chunk, ref, run_id, cid, c, key=key, pure=False)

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
                if out.chunk != cid or not np.array_equal(out.idx, c):
                    raise DistributedError(f"chunk {cid}: the worker returned members of another chunk")
                with lock:
                    rest = sizes[cid] - seen[cid]
                    written.add(cid)
                if progress is not None and rest > 0:
                    progress(rest)
                self.stats["chunks"] += 1
                pw = self.stats["per_worker"].setdefault(out.worker, {"chunks": 0, "members": 0, "seconds": 0.0,
                                                                    "cpu_seconds": 0.0, "device": out.device})
                pw["chunks"] += 1
                pw["members"] += int(c.size)
                pw["seconds"] += float(out.seconds)
                pw["cpu_seconds"] += float(out.cpu_seconds)
                yield c, out.result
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
    dev = device or scene.numerics.device
    with dask_backend(dev, workers=workers, scheduler=scheduler, chunks_per_worker=chunks_per_worker,
                      cuda_devices=cuda_devices, cache_root=cache_root) as backend:
        summary = runner.run_scene(scene, out, device=device, backend=backend, **kw)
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
    if args.threads is not None:
        raise InputError("--threads", args.threads, "applies to a single-process run; with --workers or "
                         "--scheduler every worker process runs one thread")
    workers = args.workers
    if isinstance(workers, str) and workers != "auto":
        workers = parse_workers(workers)
    if args.scheduler is not None and workers not in (None, "auto", 0):  # a usage error, with or without dask
        raise InputError("--workers", workers, "give either --workers (a local cluster) or --scheduler (a running one)")
    require_dask("--scheduler" if args.scheduler else "--workers", args.scheduler or workers)
    dev = args.device or scene.numerics.device
    try:
        with dask_backend(dev, workers=workers, scheduler=args.scheduler) as backend:
            summary = runner.run_scene(scene, out, device=args.device, overwrite=args.overwrite,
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
