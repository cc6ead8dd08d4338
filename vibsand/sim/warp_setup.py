"""Warp, imported and initialised once the way vibsand wants it: :func:`warp`.

* quiet (no module-load chatter) and warnings only;
* on a machine without an NVIDIA driver, Warp's native library prints
  ``Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not be
  available.`` to file descriptor 2 on every start, CPU runs included. That line, and only that
  line, is dropped: everything else the native start-up writes is passed on unchanged. fd 2 is
  caught only where the driver library cannot be loaded (a GPU machine's start is untouched),
  and only during the start. Asking for a CUDA device on such a machine is refused with the
  reason instead (:func:`vibsand.scan.runner.check_device`: "no such device here; available: cpu;
  Warp found no CUDA driver").

Call :func:`warp` before any other Warp call (the device checks of every entry point do); a
process that initialised Warp itself keeps whatever Warp printed.

This is also the one module that reads Warp's private API (:func:`initialized`,
:func:`default_cache_dir`, :func:`needs_compile`, :func:`cpu_replica`, :func:`nvrtc_archs`); tests/test_imports.py
keeps it so.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading

__all__ = ["NO_DRIVER_LINE", "warp", "WarpStartError", "failure_line"]


class WarpStartError(OSError):
    """Warp could not be imported or started (a missing library, too little memory under ulimit -v, ...):
    the command line ends with one line naming the cause, exit 1."""

#: the start of the native line dropped on machines without a CUDA driver
NO_DRIVER_LINE = b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"

_lock = threading.Lock()
_done = False


def _cuda_driver_loadable() -> bool:
    """Whether Warp's native start will find the driver library (the same names it tries on Linux).

    Elsewhere this answers True, so that nothing is filtered where the line's wording may differ."""
    if not sys.platform.startswith("linux"):
        return True
    import ctypes

    for name in ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            pass
    return False


def _start(wp) -> None:
    """``wp.init()``; filtered only where the driver is missing, so a GPU machine's start is untouched."""
    if _cuda_driver_loadable():
        wp.init()
    else:
        _init_without_the_no_driver_line(wp)


def _init_without_the_no_driver_line(wp) -> None:
    """``wp.init()`` with fd 2 caught in a temporary file, then replayed less NO_DRIVER_LINE."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # pragma: no cover - no usable fd 2: nothing to filter
        wp.init()
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            try:
                sys.stderr.flush()
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            tmp.seek(0)
            kept = b"".join(ln for ln in tmp.read().splitlines(keepends=True) if not ln.startswith(NO_DRIVER_LINE))
            if kept:
                os.write(2, kept)


def warp():
    """The ``warp`` module, initialised (once per process; thread-safe)."""
    global _done
    try:
        import warp as wp
    except MemoryError:
        raise WarpStartError("Warp could not be loaded: out of memory") from None
    except Exception as e:  # noqa: BLE001 - an import that fails inside Warp's native start
        raise WarpStartError(f"Warp could not be loaded: {failure_line(e)}") from None

    if _done:
        return wp
    with _lock:
        if not _done:
            wp.config.quiet = True
            if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):
                wp.config.log_level = wp.LOG_WARNING
            try:
                _start(wp)
            except MemoryError:
                raise WarpStartError("Warp could not be started: out of memory") from None
            except Exception as e:  # noqa: BLE001
                raise WarpStartError(f"Warp could not be started: {failure_line(e)}") from None
            _done = True
    return wp


def failure_line(e) -> str:
    """The exception in one line, and the process's memory limits where there are any (a library that does not
    load under ``ulimit -v`` says only that it failed)."""
    out = f"{type(e).__name__}: " + " ".join(str(e).split())
    try:
        import resource

        lims = [f"{name} = {soft // 1024} KiB" for lim, name in ((resource.RLIMIT_AS, "ulimit -v"),
                                                                  (resource.RLIMIT_DATA, "ulimit -d"))
                for soft in (resource.getrlimit(lim)[0],) if soft != resource.RLIM_INFINITY]
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        lims = []
    return out + (f" (process limit {', '.join(lims)}: too little memory to load it?)" if lims else "")


# --------------------------------------------------------------------------- Warp's internals
# Everything below reads Warp's private API (``warp._src``, a module's loaded executables, its
# cache identifier); this is the one module of vibsand that does, so a Warp upgrade that moves
# them is one module to fix. Each answers a safe default where the internals are not there.
def initialized() -> bool:
    """Whether Warp's runtime is started in this process (without starting it)."""
    try:
        import warp._src.context as ctx

        return getattr(ctx, "runtime", None) is not None
    except Exception:  # pragma: no cover
        return False


def default_cache_dir(version: str) -> str | None:
    """Warp's default kernel cache for Warp `version` (no WARP_CACHE_PATH), or None if it cannot be asked."""
    try:
        from warp._src.thirdparty import appdirs

        return appdirs.user_cache_dir(appname="warp", appauthor="NVIDIA", version=version)
    except Exception:  # pragma: no cover - another Warp layout: no seeding
        return None


def needs_compile(kernel, device, block_dim) -> bool:
    """Whether launching `kernel` on `device` will compile: not loaded there, and no binary in the cache.

    Uses Warp's module identifier (the cache folder's name); where that cannot be asked, answers
    False (say nothing rather than something wrong)."""
    import glob

    wp = warp()
    try:
        mod = kernel.module
        dev = wp.get_device(device)
        if any(key[0] == dev.context for key in getattr(mod, "execs", {})):
            return False
        ext = ("*.o",) if dev.is_cpu else ("*.cubin", "*.ptx")
        root = str(wp.config.kernel_cache_dir)
        for bd in {None, 1, block_dim}:
            folder = os.path.join(root, mod.get_module_identifier(bd))
            if any(glob.glob(os.path.join(folder, e)) for e in ext):
                return False
        return True
    except Exception:  # pragma: no cover - another Warp version's internals: stay silent
        return False


def cpu_replica(kernel, index: int, block_dim: int = 1):
    """A second executable of `kernel`'s compiled CPU module: the same object file, loaded again under a
    name of its own, so that it has its own statics (the tile memory pointer of a tiled kernel, which
    Warp's x86-64 CPU build keeps in a static), without a second compile. The kernel is loaded first
    (compiled if its binary is not cached). Returns a kernel object that launches that executable: a
    copy of `kernel` whose module is a copy of `kernel`'s with only the new executable in it.

    Warp has no public call for this; it uses Module.load's binary_path, which loads a given binary
    without compiling, and ModuleExec's symbol table (Warp 1.19)."""
    import copy

    wp = warp()
    dev = wp.get_device("cpu")
    mod = kernel.module
    primary = mod.load(dev, block_dim)
    meta = os.path.join(os.path.dirname(primary.binary_path), mod._get_meta_name(block_dim=block_dim))
    twin = copy.copy(mod)
    twin.execs = {}
    twin.name = f"{mod.name}_replica{int(index)}"    # the loaded object's handle is named after the module
    twin_kernel = copy.copy(kernel)
    twin_kernel.module = twin
    ex = twin.load(dev, block_dim, binary_path=primary.binary_path, meta_path=meta)
    ex.kernel_names[twin_kernel] = primary.get_kernel_mangled_name(kernel)   # the same symbols as the kernel's
    twin_kernel.vibsand_replica = int(index)
    return twin_kernel


def generated_source(kernel, block_dim: int | None = None) -> str:
    """The C++ source Warp generates for `kernel`'s module on the CPU, without compiling or loading it: what the
    kernel cache's ``.cpp`` file would hold (the generated code, for tests that check what a build holds).

    Warp has no public call for this; it uses Module.resolve_options and Module._run_codegen (Warp 1.19)."""
    wp = warp()
    mod = kernel.module
    options = mod.resolve_options(wp.config, block_dim=block_dim) | {"output_arch": None}
    return mod._run_codegen(options, True)[0]


def nvrtc_archs() -> set:
    """The CUDA architectures this Warp build's NVRTC can compile for (empty without NVRTC)."""
    warp()
    try:
        from warp._src.context import runtime  # Warp 1.19 keeps this internal

        return set(runtime.nvrtc_supported_archs)
    except Exception:
        return set()
