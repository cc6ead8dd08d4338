"""Block-per-member kernel: the same scheme as ``step.py`` with each layer kept on chip.

One thread block advances one member for a whole launch window: h, v and the stage and
flux buffers live in shared-memory tiles, each thread owns the cells lane, lane + B, ...
(B = block size), and the stencil reads neighbours from shared memory, so device memory is
touched only at the window's start and end and at the stroboscopic samples. The per-cell
and per-face arithmetic comes from ``step.build_terms`` (identical to the loop kernel); only
the data movement differs. The stages (``integrator.py``, from ``vibsand.sim.tableau``) work
in place on the stage tiles; for Heun:

    h1 <- h;  h1 <- h1 + dt L(h1)  (stage 1);  h1 <- h1 + dt L(h1)  (stage 2);  h <- (h + h1)/2

On the CPU a block has one lane, which walks all N cells. The CPU build is the one-lane form
of the same kernel (``one_lane=True``): each phase is a loop with compile-time bounds over the
interior cells, with the boundary cells (whose neighbours wrap or are absent) peeled off, so
the CPU compiler can vectorise it across cells; with ``vector_math`` the exponentials and
powers in those loops go to glibc's vector math library (libmvec). The arithmetic per cell is
the same ``wp.func`` in both forms; only the loop structure differs, and without
``vector_math`` the one-lane form gives the block form's results bit for bit.
"""
import contextlib
import ctypes
import ctypes.util
import functools
import platform
import threading

import warp as wp

from vibsand.sim.warp_setup import cpu_replica

from .integrator import build_advance
from .spec import KernelSpec
from .walk import build_walk_form

N_TILES = 9                 # h, v, h1, v1, flux, rhs_v, theta, sigma, D2 (the one-lane form adds the face rates)
CPU_TILE_ARENA = 256 * 1024  # Warp's fixed CPU shared-memory arena per block (WP_MAX_CPU_SHARED)
TILE_SCRATCH = 4096          # the block reductions' scratch and alignment, with room to spare


def tile_memory_bytes(n_cells: int, itemsize: int, *, one_lane: bool) -> int:
    """Shared (tile) memory one block of ``advance_tiled`` needs for N cells of `itemsize` bytes."""
    per_tile = -(-n_cells * itemsize // 16) * 16
    return (N_TILES + int(one_lane)) * per_tile + TILE_SCRATCH


@functools.cache
def cpu_vector_math_flags():
    """CPU compiler flags that map exp/pow/... in vectorised loops to glibc's libmvec, or None.

    libmvec is loaded into the process (its symbols must resolve when Warp links the kernel);
    where it does not exist (not glibc, not x86-64) the CPU build stays scalar for those calls.
    """
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return None
    try:
        ctypes.CDLL(ctypes.util.find_library("mvec") or "libmvec.so.1", mode=ctypes.RTLD_GLOBAL)
    except OSError:
        return None
    base = wp.config.cpu_compiler_flags
    return ("-march=native" if base is None else base) + " -fveclib=libmvec"


@functools.cache
def build_tiled_kernel(spec: KernelSpec):
    """The block-per-member ``advance`` kernel for one ``KernelSpec``: its effect set, precision, grid size N,
    time scheme and these options (``cells_per_lane`` is not read):

    unit_exponents: build the height law without pow() (every member has p1 = p2 = 1; see
    ``step.build_terms``).

    fast_math: approximate division, sqrt and exp in the CUDA build (--use_fast_math).
    phase_barriers: each thread writes its cells of a shared tile without a barrier and the
    block synchronises once per phase (stress, faces, limiter, update, average); False puts a
    barrier after every element write (``tile_scatter_masked``), as the first version did.
    Either way a phase only writes cells its thread owns and reads neighbours written in an
    earlier phase, so the two give the same results.
    max_registers: cap on the registers per thread of the CUDA build (``__maxnreg__``; 0: the
    compiler's choice). Fewer registers let more blocks share a multiprocessor, at the price
    of spills; the CPU build ignores it.
    one_lane: the form for a block of one lane (the CPU): constant-bound loops over the
    interior cells with the boundary cells peeled, which the CPU compiler vectorises. Launch
    it with block_dim 1 (on the CPU any block_dim runs one lane). Needs N >= 2.
    vector_math: with one_lane, build the CPU code against libmvec (``cpu_vector_math_flags``)
    so the vectorised loops call vector exp/pow; its results differ from the scalar libm
    calls in the last bits (within a few ulp).

    Warp's x86-64 CPU build keeps a tile module's shared-memory pointer in a static variable
    (warp/native/tile.h: LLVM's JIT has no thread-local storage), so two threads must not run
    the same loaded tiled module at once; ``cpu_launch_copy`` hands each concurrent CPU launch
    its own executable of the one compiled module (the same code, so the same bits).

    Launch with ``wp.launch_tiled(kernel, dim=[M], block_dim=B, ...)``, N % B == 0.
    """
    form = build_walk_form(flags=spec.flags, dtype=spec.dtype, n_cells=spec.n_cells, storage="tiles",
                           one_lane=spec.one_lane, phase_barriers=spec.phase_barriers)
    options = {"fast_math": spec.fast_math}
    vflags = cpu_vector_math_flags() if (spec.one_lane and spec.vector_math) else None
    if vflags:
        options["cpu_compiler_flags"] = vflags
    kernel = build_advance(form, flags=spec.flags, dtype=spec.dtype, time_order=spec.time_order, module_options=options,
                           max_registers=spec.max_registers, name="advance_tiled")
    kernel.vibsand_build = spec          # what the kernel was built for
    return kernel


_COPIES_GUARD = threading.Lock()
_COPIES: dict = {}      # kernel -> its copies, the kernel itself first (replica r at index r)
_FREE: dict = {}        # kernel -> the indices of its copies no launch is using
_LOADS: dict = {}       # kernel -> [the lock its first load runs under, whether it is loaded]


def _load_once(kernel, block_dim: int) -> None:
    """The kernel's CPU module loaded, and compiled where Warp's cache lacks it, once, before any copy of it
    launches: threads that start together wait for the one build. (Before, the first thread's launch compiled
    the module while a second thread, loading its replica, compiled it again: two builds of one kernel.)"""
    with _COPIES_GUARD:
        entry = _LOADS.setdefault((kernel, block_dim), [threading.Lock(), False])
    if entry[1]:
        return
    with entry[0]:
        if not entry[1]:
            kernel.module.load(wp.get_device("cpu"), block_dim)
            entry[1] = True


@contextlib.contextmanager
def cpu_launch_copy(kernel, block_dim: int = 1):
    """An executable of a tiled kernel (from ``build_tiled_kernel``) that no other thread is launching.

    Concurrent CPU launches of one loaded tiled module would share its tile memory (see
    ``build_tiled_kernel``); each caller here gets an executable to itself for the launch, the
    lowest free one (a lone caller always gets the kernel itself), and a new one is loaded when all
    are busy: the same compiled object loaded again (``vibsand.sim.warp_setup.cpu_replica``), so n
    threads load the module n times but compile it once (``_load_once``).
    """
    _load_once(kernel, block_dim)
    with _COPIES_GUARD:
        copies = _COPIES.setdefault((kernel, block_dim), [kernel])
        free = _FREE.setdefault((kernel, block_dim), {0})
        if free:
            r = min(free)
            free.remove(r)
        else:          # loading a Warp module is not thread-safe: it stays under the lock
            r = len(copies)
            copies.append(cpu_replica(kernel, r, block_dim))
        copy = copies[r]
    try:
        yield copy
    finally:
        with _COPIES_GUARD:
            free.add(r)
