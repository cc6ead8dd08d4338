"""What a run or a benchmark ran on: one description for every script's JSON.

A timing means something only next to the machine that gave it (an absolute time holds on a
named GPU, a ratio within one run), so every benchmark script writes the same block,
:func:`describe`, under ``"machine"`` in its JSON:

=========== ================================================================================
key         value
=========== ================================================================================
host        the host name
platform    :func:`platform.platform` (kernel, libc)
python      the interpreter version, e.g. ``"3.11.9"``
cpu_model   the CPU's model name from ``/proc/cpuinfo`` (or :func:`platform.processor`)
cpu_count   the cores this process may run on (its affinity mask, not the machine's total)
device      the Warp device asked for (``"cpu"``, ``"cuda:0"``), or ``None``
device_name the CUDA card's name (``"NVIDIA H100 80GB HBM3"``; None if absent), or ``cpu_model``
time        local time of the run, ISO 8601 with the offset
argv        the script's arguments
versions    ``{package: version}`` of the packages installed (absent ones are left out)
=========== ================================================================================

The same device name goes into every HDF5 output's ``sessions`` record (docs/hdf5.md).
Nothing here initialises Warp unless a CUDA device is named (its name needs the driver).
"""

from __future__ import annotations

import functools
import json
import os
import platform
import socket
import sys
import time

from vibsand.sim.warp_setup import warp

__all__ = ["PACKAGES", "best_of", "cpu_count", "cpu_model", "describe", "device_name", "versions", "write_result"]

#: the packages a description lists when installed: the solver's own and every peer's
PACKAGES = ("vibsand", "warp-lang", "numpy", "h5py", "dask", "distributed", "torch", "jax", "scipy")


def cpu_count() -> int:
    """The cores this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else :func:`platform.processor`, else the arch."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:  # pragma: no cover - not Linux
        pass
    return platform.processor() or platform.machine() or "cpu"


def device_name(device: str | None) -> str | None:
    """The CUDA card's name for a ``cuda:N`` device (initialises Warp), None if Warp has no such
    device; the CPU model otherwise. Never raises: it only describes."""
    if device is None or not str(device).startswith("cuda"):
        return cpu_model()
    try:
        return str(warp().get_device(device).name)
    except Exception:
        return None


def versions(packages=PACKAGES) -> dict:
    """``{package: version}`` for those of ``packages`` that are installed (by distribution name)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for p in packages:
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            pass
    return out


def describe(device: str | None = None, *, argv=None, packages=PACKAGES) -> dict:
    """The machine block of a benchmark's JSON (keys in the module docstring).

    ``argv`` defaults to ``sys.argv[1:]``; pass the list a script's ``main(argv)`` was given.
    """
    return {
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_model": cpu_model(),
        "cpu_count": cpu_count(),
        "device": device,
        "device_name": device_name(device),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "argv": list(sys.argv[1:] if argv is None else argv),
        "versions": versions(packages),
    }


def best_of(fn, repeats: int) -> float:
    """The shortest of `repeats` wall times of fn() [s] (the benchmarks' timing rule)."""
    import time as _time

    best = float("inf")
    for _ in range(int(repeats)):
        t0 = _time.perf_counter()
        fn()
        best = min(best, _time.perf_counter() - t0)
    return best


def write_result(path, doc: dict, t0: float) -> None:
    """A script's JSON document `doc` written to `path` (indent 1), its ``wall_s`` first set to the seconds since
    t0 (``time.perf_counter()``): the last step of a script that reports one run."""
    doc["wall_s"] = time.perf_counter() - t0
    with open(path, "w") as fh:
        json.dump(doc, fh, indent=1)
