"""The CUDA build of the kernels, checked without a GPU.

Warp ships NVRTC, so the CUDA source of every kernel variant the GPU path launches can be
generated and compiled to PTX for Hopper (sm_90) on a machine with no driver, as in CI. A
codegen or compile error in a CUDA-only branch (tile code, barriers, fast-math) is then caught
before a device is ever lent, and the PTX shows where the tiled kernel keeps its state.
"""
from __future__ import annotations

import re

import pytest

wp = pytest.importorskip("warp")

from vibsand.kernels.loop import build_kernels  # noqa: E402
from vibsand.kernels.spec import KernelSpec  # noqa: E402
from vibsand.kernels.tiled import build_tiled_kernel  # noqa: E402
from vibsand.sim.cuda_build import compile_variant, occupancy  # noqa: E402
from vibsand.sim.solver import Effects  # noqa: E402
from vibsand.sim.warp_setup import nvrtc_archs  # noqa: E402

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"


@pytest.fixture(scope="module")
def hopper():
    if 90 not in nvrtc_archs():
        pytest.skip("this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
    return 90


def _ptx(kernel, tmp_path, arch, block_dim=None) -> str:
    if block_dim is not None:
        kernel.module.options["block_dim"] = block_dim
    paths = wp.compile_aot_module(kernel.module, arch=arch, module_dir=tmp_path, use_ptx=True)
    ptx = [p for p in paths if str(p).endswith(".ptx")]
    assert ptx, f"no PTX among {paths}"
    return ptx[0].read_text()


def _local_bytes(ptx: str) -> int:
    """Bytes of per-thread local memory the PTX declares (stack frames, spilled arrays)."""
    return sum(int(n) for n in re.findall(r"\.local \.align \d+ \.b8\s+\w+\[(\d+)\]", ptx))


@pytest.mark.parametrize("geometry,boundary,dtype,n,fast_math", [
    ("planar", "periodic", wp.float32, 512, False),    # the benchmark's headline case
    ("planar", "periodic", wp.float32, 512, True),
    ("planar", "wall", wp.float64, 256, False),
    ("radial", "wall", wp.float32, 1024, False),
])
def test_tiled_kernel_compiles_for_hopper_with_its_state_in_shared_memory(hopper, tmp_path, geometry, boundary,
                                                                          dtype, n, fast_math):
    k = build_tiled_kernel(KernelSpec(Effects.oscillon(geometry=geometry, boundary=boundary).kernel_flags(),
                                      dtype=dtype, n_cells=n, fast_math=fast_math))
    ptx = _ptx(k, tmp_path, hopper, block_dim=min(n, 256))
    assert ".entry" in ptx
    word = "f32" if dtype == wp.float32 else "f64"
    # the layer's h, v and scratch tiles are read and written in shared memory ...
    assert f"st.shared.{word}" in ptx and f"ld.shared.{word}" in ptx
    assert "bar.sync" in ptx
    # ... and nothing of size N lives in per-thread local memory
    assert _local_bytes(ptx) < n * (4 if dtype == wp.float32 else 8)


@pytest.mark.parametrize("dtype", [wp.float32, wp.float64])
def test_loop_kernel_compiles_for_hopper(hopper, tmp_path, dtype):
    advance, _init = build_kernels(KernelSpec(Effects.oscillon().kernel_flags(), dtype=dtype))
    ptx = _ptx(advance, tmp_path, hopper)
    assert ".entry" in ptx and "ld.global" in ptx


def test_register_cap_reaches_the_cuda_build_and_costs_stack(hopper):
    free = compile_variant(precision="float32", cells=64, block_dim=64, max_registers=0, fast_math=False,
                              time_order=2, arch=hopper, kernel="tiled")
    capped = compile_variant(precision="float32", cells=64, block_dim=64, max_registers=96, fast_math=False,
                                time_order=2, arch=hopper, kernel="tiled")
    assert free["registers"] > 96 >= capped["registers"] > 0
    assert capped["frame_bytes"] > free["frame_bytes"]           # what the cap spills
    assert capped["warps_per_sm"] > free["warps_per_sm"]         # what it buys
    assert 9 * 64 * 4 <= free["tile_shared_bytes"] < 9 * 64 * 4 + 256   # nine float32 tiles of N cells


def test_occupancy_is_set_by_the_binding_limit():
    occ = occupancy
    assert occ(244, 20640, 256) == dict(blocks_per_sm=1, warps_per_sm=8, limited_by="registers")
    assert occ(32, 0, 1024) == dict(blocks_per_sm=2, warps_per_sm=64, limited_by="registers")
    assert occ(32, 100000, 32) == dict(blocks_per_sm=2, warps_per_sm=2, limited_by="shared")
    assert occ(16, 0, 32)["blocks_per_sm"] == 32                # at most 32 resident blocks


@pytest.mark.parametrize("dtype,n,one_lane", [(wp.float32, 512, False), (wp.float64, 1024, False),
                                              (wp.float32, 512, True)])
def test_tile_memory_estimate_bounds_what_the_kernel_allocates(hopper, tmp_path, dtype, n, one_lane):
    """The solver refuses (or, for auto, avoids) a tiled grid from tile_memory_bytes before any
    build: it must cover the compiled kernel's tiles, with at most its scratch margin to spare."""
    from vibsand.kernels.tiled import TILE_SCRATCH, tile_memory_bytes

    k = build_tiled_kernel(KernelSpec(Effects.oscillon().kernel_flags(), dtype=dtype, n_cells=n, one_lane=one_lane))
    _ptx(k, tmp_path, hopper, block_dim=1 if one_lane else min(n, 256))
    used = int(k.adj.get_total_required_shared())
    est = tile_memory_bytes(n, wp.types.type_size_in_bytes(dtype), one_lane=one_lane)
    assert used <= est <= used + TILE_SCRATCH
