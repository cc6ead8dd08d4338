"""Registers, stack and shared memory of a compiled CUDA kernel variant, and the occupancy they
allow (scripts/cuda_resources.py and scripts/cuda_sass.py print them).

No GPU is needed: Warp's NVRTC compiles a kernel variant to a CUBIN for the chosen
architecture (`compile_variant`), and the CUBIN's own attributes (EIATTR_REGCOUNT,
EIATTR_FRAME_SIZE; `cubin_attributes`) give the registers per thread and the per-thread stack
frame. `occupancy` is the number of blocks resident on one multiprocessor under the sm_90
limits `SM90`.
"""
from __future__ import annotations

import math
import struct
import tempfile
import time
from pathlib import Path

from vibsand.kernels.spec import KernelSpec
from vibsand.sim.forms import FORMS
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, kernel_flags

__all__ = ["SM90", "elf_sections", "cubin_attributes", "occupancy", "compile_variant"]

# sm_90 (H100) per-multiprocessor limits (CUDA C++ Programming Guide, compute capability 9.0)
SM90 = dict(regs=65536, smem=233472, smem_block_reserved=1024, warps=64, blocks=32, reg_unit=256)
EIATTR_FRAME_SIZE = 0x11
EIATTR_REGCOUNT = 0x2F
EIFMT_NVAL, EIFMT_HVAL, EIFMT_SVAL = 0x01, 0x03, 0x04


def elf_sections(blob: bytes):
    """[(name, offset, size)] of a little-endian ELF64 file (a CUBIN)."""
    if blob[:4] != b"\x7fELF" or blob[4] != 2:
        raise ValueError("not an ELF64 file")
    shoff = struct.unpack_from("<Q", blob, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", blob, 0x3A)
    raw = [struct.unpack_from("<IIQQQQIIQQ", blob, shoff + i * shentsize) for i in range(shnum)]
    names = raw[shstrndx][4]
    out = []
    for name, _typ, _flags, _addr, off, size, *_ in raw:
        end = blob.index(b"\0", names + name)
        out.append((blob[names + name:end].decode(), off, size))
    return out


def cubin_attributes(blob: bytes) -> dict:
    """Registers per thread, stack frame bytes and static shared bytes of a one-kernel CUBIN."""
    res = dict(registers=None, frame_bytes=None, static_shared_bytes=0)
    for name, off, size in elf_sections(blob):
        if name.startswith(".nv.shared."):
            res["static_shared_bytes"] += size
        if not name.startswith(".nv.info"):
            continue
        i = off
        while i < off + size:
            fmt, attr = blob[i], blob[i + 1]
            if fmt == EIFMT_SVAL:
                n = struct.unpack_from("<H", blob, i + 2)[0]
                if n == 8 and attr in (EIATTR_REGCOUNT, EIATTR_FRAME_SIZE):
                    value = struct.unpack_from("<I", blob, i + 8)[0]
                    res["registers" if attr == EIATTR_REGCOUNT else "frame_bytes"] = value
                i += 4 + n
            elif fmt == EIFMT_HVAL:
                i += 4
            else:
                i += 2
    return res


def occupancy(registers: int, shared_bytes: int, block_dim: int, lim=SM90) -> dict:
    """Blocks and warps resident on one multiprocessor, and which limit binds."""
    warps_per_block = math.ceil(block_dim / 32)
    regs_per_warp = math.ceil(max(registers, 1) * 32 / lim["reg_unit"]) * lim["reg_unit"]
    by = dict(registers=lim["regs"] // (regs_per_warp * warps_per_block),
              shared=lim["smem"] // (shared_bytes + lim["smem_block_reserved"]),
              warps=lim["warps"] // warps_per_block, blocks=lim["blocks"])
    blocks = min(by.values())
    return dict(blocks_per_sm=blocks, warps_per_sm=blocks * warps_per_block,
                limited_by=min(by, key=lambda k: by[k]))


def compile_variant(*, precision: str, cells: int, block_dim: int, max_registers: int, fast_math: bool,
                    time_order: int, arch: int, kernel: str, keep_cubin: bool = False) -> dict:
    """Compile one kernel variant for `arch` and read its resources; keep_cubin: add the CUBIN's path."""
    import warp as wp

    # the benchmark's case: planar, periodic, all six effects, the paper's parameters (p1 = p2 = 1)
    flags = kernel_flags(Effects.oscillon(), ParamTable(dict(PAPER_OSCILLON)))
    dtype = wp.float32 if precision == "float32" else wp.float64
    form = FORMS[kernel]
    # block_dim is the threads per block of the tiled form and the cells per lane K of the chunked one
    spec = form.spec(KernelSpec(flags, dtype=dtype, n_cells=cells, time_order=time_order, fast_math=fast_math,
                                max_registers=max_registers), on_cuda=True, cells_per_lane=block_dim)
    k = form.build(spec)
    lanes = form.lanes(spec, on_cuda=True, block_dim=block_dim) if form.blocks else 128
    if form.blocks:
        k.module.options["block_dim"] = lanes
    t0 = time.perf_counter()
    paths = wp.compile_aot_module(k.module, arch=arch, module_dir=tempfile.mkdtemp(prefix="vibsand-cubin-"),
                                  use_ptx=False)
    compile_s = time.perf_counter() - t0
    cubin = [p for p in paths if Path(p).suffix == ".cubin"] or list(paths)
    attrs = cubin_attributes(Path(cubin[0]).read_bytes())
    tiles = int(k.adj.get_total_required_shared()) if form.blocks else 0
    shared = tiles + attrs["static_shared_bytes"]
    rec = dict(kernel=kernel, precision=precision, cells=cells, block_dim=lanes,
               max_registers=max_registers, fast_math=fast_math, time_order=time_order, arch=arch,
               registers=attrs["registers"], frame_bytes=attrs["frame_bytes"], tile_shared_bytes=tiles,
               shared_bytes=shared, compile_s=round(compile_s, 2))
    if spec.cells_per_lane:
        rec["cells_per_lane"] = spec.cells_per_lane
    if keep_cubin:
        rec["cubin"] = str(cubin[0])
    if arch == 90:
        rec.update(occupancy(attrs["registers"], shared, rec["block_dim"]))
    return rec
