"""Say so when a launch is about to compile Warp kernels, and how long it took.

Warp compiles a kernel module at its first launch on a device (about half a minute each on
a CPU) and caches the result on disk, so a fresh machine's first run sits silent for a
minute unless someone says why. :func:`compiling` wraps a launch: where a listener is set
(:func:`listen`; the run command sets one unless its progress output is off) and the
module is neither loaded nor in Warp's kernel cache, it reports what is being compiled and
where the cache is before the launch, and the time it took after it. Without a listener it
does nothing, so library use and quiet runs stay quiet.
"""
from __future__ import annotations

import contextlib
import threading
import time

from vibsand.sim.warp_setup import needs_compile, warp

__all__ = ["listen", "compiling", "cache_dir"]

_lock = threading.Lock()
_listener = None
_seen: set = set()


def listen(fn):
    """Set the listener (a callable taking one line, or None for silence); returns the previous one."""
    global _listener
    with _lock:
        old, _listener = _listener, fn
    return old


def cache_dir() -> str:
    """Warp's kernel cache folder, as the compile note names it."""
    return str(warp().config.kernel_cache_dir)


def _needs_compile(kernel, device, block_dim) -> bool:
    """Whether launching `kernel` on `device` will compile (asked of Warp's internals by warp_setup)."""
    return needs_compile(kernel, device, block_dim)


@contextlib.contextmanager
def compiling(kernel, device, what: str, block_dim=None):
    """Context manager around the launch of `kernel`: announce a compilation it will do."""
    fn = _listener
    if fn is None:
        yield
        return
    key = (id(getattr(kernel, "module", kernel)), str(device))
    with _lock:
        first = key not in _seen
        _seen.add(key)
    if not first or not _needs_compile(kernel, device, block_dim):
        yield
        return
    fn(f"compiling Warp kernels: {what} on {device} (first run only; cached in {cache_dir()})")
    t0 = time.perf_counter()
    yield
    fn(f"compiled in {time.perf_counter() - t0:.0f} s: {what}")
