"""The work split of a sharded scan, pure (no Dask, no Warp): how many workers, which device each
worker's host slot gets, and how the runner's batches are cut into chunks (guided ones on CPUs, even
ones on GPUs); see :mod:`vibsand.scan.distributed`.
"""
from __future__ import annotations

import math

import numpy as np

from vibsand.errors import InputError
from vibsand.vocabulary import is_cuda

__all__ = ["default_workers", "device_for_slot", "plan_local_devices", "make_chunks", "guided_chunks"]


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
