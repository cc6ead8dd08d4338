"""The kernel forms: one registry from a form's name to how it is built, sized and launched.

A form is one way of laying a layer out on the device (``vibsand.kernels``): ``loop`` (one thread a
member, the state in rows of device memory), ``tiled`` (one block a member, the state in shared
tiles; on the CPU a one-lane block) and ``chunked`` (one block a member, each lane K cells in
registers). Every form runs the same scheme from the same ``KernelSpec``; they differ in what the
registry records here: the builder, whether a launch goes over blocks, whether it needs scratch rows,
whether the CPU needs cooperative blocks (chunked) or a copy per thread (tiled), and the form's own
options of the spec. ``choose_form`` is the one place that turns ``numerics.kernel`` ("auto" or a
name) into a form for a device and grid; ``check_form`` the one place that refuses a form a device
cannot run. No other module compares against a form's name.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass

from vibsand.errors import InputError, check_choice
from vibsand.kernels.chunked import build_chunked_kernel, chunk_lanes
from vibsand.kernels.loop import build_kernels
from vibsand.kernels.spec import KernelSpec
from vibsand.kernels.tiled import CPU_TILE_ARENA, build_tiled_kernel, cpu_launch_copy, tile_memory_bytes
from vibsand.sim.warp_setup import warp as _wp
from vibsand.vocabulary import KERNEL_CHOICES, KERNEL_FORMS, is_cuda

__all__ = ["KernelForm", "FORMS", "AUTO", "check_form", "choose_form", "default_cells_per_lane",
           "default_block_dim"]

#: numerics.kernel's automatic choice
AUTO = "auto"


@contextlib.contextmanager
def _no_copy(kernel, block_dim=None):
    """The kernel itself (CUDA launches, the loop kernel, and the chunked kernel's single-threaded CPU tests)."""
    yield kernel


def _launch_threads(wp, kernel, m: int, inputs: list, block_dim, device) -> None:
    wp.launch(kernel, dim=(m, 1), inputs=inputs, device=device)


def _launch_blocks(wp, kernel, m: int, inputs: list, block_dim, device) -> None:
    wp.launch_tiled(kernel, dim=[m], inputs=inputs, block_dim=block_dim, device=device)


@dataclass(frozen=True)
class KernelForm:
    """One kernel form of the registry.

    name         its numerics.kernel name (``vibsand.vocabulary.KERNEL_FORMS``)
    build        KernelSpec -> the advance kernel (cached on the spec)
    blocks       launched over blocks (``wp.launch_tiled``, a block a member), else one thread a member
    scratch      needs the (M, N_SCRATCH, N) scratch rows in device memory (the others keep theirs on chip)
    cpu_blocks   on the CPU it needs Warp's cooperative blocks (``config.enable_cpu_blocks``): only tests
    cpu_copies   concurrent CPU launches need a loaded copy each (``kernels.tiled.cpu_launch_copy``)
    shape_option the Ensemble option that shapes its launch ("block_dim", "cells_per_lane"; None: none)
    """

    name: str
    build: Callable
    blocks: bool
    scratch: bool
    cpu_blocks: bool
    cpu_copies: bool
    shape_option: str | None = None

    def default_shape(self, n_cells: int) -> int:
        """The default value of ``shape_option`` at N cells (0 for a form without one)."""
        if self.shape_option == "block_dim":
            return default_block_dim(n_cells)
        if self.shape_option == "cells_per_lane":
            return default_cells_per_lane(n_cells)
        return 0

    def spec(self, base: KernelSpec, *, on_cuda: bool, vector_math: bool = True, cells_per_lane: int = 0) -> KernelSpec:
        """`base` with this form's own options for a device: the tiled form's one-lane CPU layout (with vector
        math) and the chunked form's cells per lane (InputError naming numerics.cells_per_lane where K does not
        split the grid). On the CPU the CUDA-only options (fast math, the register cap) are dropped: the CPU
        build ignores them, and kept they would only compile the same binary again under another key."""
        if not on_cuda:
            base = base.but(fast_math=False, max_registers=0)
        if self.name == "tiled":
            return base.but(one_lane=not on_cuda, vector_math=not on_cuda and bool(vector_math))
        if self.name == "chunked":
            k = int(cells_per_lane) if cells_per_lane else default_cells_per_lane(base.n_cells)
            try:
                chunk_lanes(base.n_cells, k)
            except ValueError as e:
                raise InputError("numerics.cells_per_lane", k, str(e)) from None
            return base.but(cells_per_lane=k)
        return base

    def lanes(self, spec: KernelSpec, *, on_cuda: bool, block_dim: int) -> int:
        """Threads a launch gives each block: the chunked form's N / K lanes; the tiled form's block_dim on CUDA
        and 1 on the CPU (which runs a block as one lane; a wider block only makes Warp clear its tile arena);
        1 for the loop form (a thread a member)."""
        if self.name == "chunked":
            return chunk_lanes(spec.n_cells, spec.cells_per_lane)
        if self.blocks and on_cuda:
            return int(block_dim)
        return 1

    def copies(self, on_cuda: bool):
        """The context manager a launch takes its executable from: a copy per CPU thread where the form needs
        one, else the kernel itself."""
        return cpu_launch_copy if (self.cpu_copies and not on_cuda) else _no_copy

    def launch(self, kernel, m: int, inputs: list, *, block_dim: int, device) -> None:
        """One launch of `kernel` over m members with `inputs`."""
        (_launch_blocks if self.blocks else _launch_threads)(_wp(), kernel, m, inputs, block_dim, device)


#: every kernel form, by name
FORMS = {
    "loop": KernelForm("loop", build=lambda spec: build_kernels(spec)[0], blocks=False, scratch=True,
                       cpu_blocks=False, cpu_copies=False),
    "tiled": KernelForm("tiled", build=build_tiled_kernel, blocks=True, scratch=False, cpu_blocks=False,
                        cpu_copies=True, shape_option="block_dim"),
    "chunked": KernelForm("chunked", build=build_chunked_kernel, blocks=True, scratch=False, cpu_blocks=True,
                          cpu_copies=False, shape_option="cells_per_lane"),
}
assert tuple(FORMS) == KERNEL_FORMS


def check_form(kernel: str, device: str) -> str:
    """numerics.kernel against the device it is to run on (InputError naming numerics.kernel): one of
    KERNEL_CHOICES, and a form that needs cooperative CPU blocks only on CUDA or with Warp's
    config.enable_cpu_blocks (the tests' CPU form). The runner asks it before it opens an output, the
    ensemble again when it builds."""
    check_choice("numerics.kernel", kernel, KERNEL_CHOICES)
    if kernel != AUTO and FORMS[kernel].cpu_blocks and not is_cuda(device) and not _wp().config.enable_cpu_blocks:
        raise InputError("numerics.kernel", kernel, "runs on CUDA; on the CPU only with Warp's "
                         "config.enable_cpu_blocks (tests), use 'tiled' or 'auto'")
    return kernel


def choose_form(kernel: str, device: str, n_cells: int, itemsize: int, precision: str) -> KernelForm:
    """The form numerics.kernel = `kernel` runs on `device` at N cells of `itemsize`-byte values.

    "auto": chunked on CUDA where its cells per lane split the grid, else tiled where its tiles fit a
    block's shared memory (the CPU: Warp's tile arena), else loop. A named form is checked
    (``check_form``; the tiled form's tiles must fit: InputError naming numerics.kernel)."""
    check_form(kernel, device)
    on_cuda = is_cuda(device)
    wp = _wp()
    need = tile_memory_bytes(n_cells, itemsize, one_lane=not on_cuda)
    room = wp.get_device(device).max_shared_memory_per_block if on_cuda else CPU_TILE_ARENA
    if kernel == AUTO:
        if on_cuda and default_cells_per_lane(n_cells):
            return FORMS["chunked"]
        return FORMS["tiled"] if need <= room else FORMS["loop"]
    chosen = FORMS[kernel]
    if chosen.blocks and not chosen.cpu_blocks and need > room:
        raise InputError("numerics.kernel", kernel, f"the tiled kernel needs {need} bytes of tile memory per member "
                         f"at grid.cells = {n_cells} in {precision}, {device} has {room}: use 'loop' or fewer cells")
    return chosen


def default_cells_per_lane(n_cells: int) -> int:
    """Cells per lane K of the chunked kernel: the largest of 16, 8, 4, 2 that divides N and leaves
    at least 32 lanes (a whole warp per member), else the smallest that divides N; 0 where none
    does (N odd, or more than 1024 lanes). Measured at N = 512 in float32 on an H100 and an H200
    (docs/performance.md): K = 16 (one warp) fastest, then 8, then 4."""
    ks = [k for k in (16, 8, 4, 2) if n_cells % k == 0 and n_cells // k <= 1024]
    wide = [k for k in ks if n_cells // k >= 32]
    return wide[0] if wide else (ks[-1] if ks else 0)


def default_block_dim(n_cells: int) -> int:
    """Threads per block of the CUDA tiled kernel: the largest divisor of N up to 256, whole warps first."""
    for bd in range(256, 31, -32):
        if n_cells % bd == 0:
            return bd
    return max(d for d in range(1, min(n_cells, 256) + 1) if n_cells % d == 0)
