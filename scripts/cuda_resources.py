#!/usr/bin/env python3
"""Registers, stack and shared memory of the CUDA kernels, and the occupancy they allow.

No GPU is needed: Warp's NVRTC compiles each kernel variant to a CUBIN for the chosen
architecture, and the CUBIN's own attributes (EIATTR_REGCOUNT, EIATTR_FRAME_SIZE) give the
registers per thread and the per-thread stack frame (locals and register spills). Shared
memory is Warp's count of the kernel's tiles plus the CUBIN's static shared section. From
those, the number of blocks (layers) resident on one multiprocessor follows from the limits
of the architecture (H100 / sm_90: 65,536 registers, 228 KB shared memory, 64 warps and 32
blocks per multiprocessor). These are facts about the compiled code, not timings: which
variant is fastest is what bench_throughput.py measures on the card. The CUBIN reader and the
occupancy arithmetic are vibsand.sim.cuda_build's.

Examples:
    python scripts/cuda_resources.py
    python scripts/cuda_resources.py --cells 512 --precisions float32 --max-registers 0,128,96 --json res.json
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vibsand.cli import argtypes
from vibsand.sim import machine
from vibsand.sim.cuda_build import SM90, compile_variant
from vibsand.sim.warp_setup import nvrtc_archs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", type=argtypes.int_at_least(10), default=90, help="CUDA compute capability x10 (default 90: H100/H200)")
    ap.add_argument("--cells", type=argtypes.ints_in(8, 1 << 20, empty=False), default="256,512,1024", help="comma list of grid sizes N")
    ap.add_argument("--precisions", type=argtypes.names_of("float32", "float64", empty=False), default="float32,float64")
    ap.add_argument("--block-dims", type=argtypes.ints_in(0, 1024, empty=False), default="0", help="comma list (0: the solver's default, min(N, 256))")
    ap.add_argument("--max-registers", type=argtypes.ints_in(0, 255, empty=False), default="0,128", help="comma list of register caps (0: none)")
    ap.add_argument("--fast-math", action="store_true", help="also compile each variant with --use_fast_math")
    ap.add_argument("--euler", action="store_true", help="also compile forward Euler (time_order 1)")
    ap.add_argument("--loop", action="store_true", help="also compile the loop kernel (one thread per member)")
    ap.add_argument("--chunked", type=argtypes.ints_in(2, 1024), default="",
                    help="also compile the chunked kernel with these cells per lane K (comma list; N / K lanes)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from vibsand.sim.forms import default_block_dim

    archs = nvrtc_archs()
    if args.arch not in archs:
        ap.error(f"argument --arch: this Warp build cannot compile CUDA for sm_{args.arch} "
                 f"(NVRTC targets: {sorted(archs) or 'none'})")
    records = []
    cols = ("kernel", "precision", "cells", "block_dim", "cells_per_lane", "max_registers", "fast_math", "time_order", "registers",
            "frame_bytes", "shared_bytes", "blocks_per_sm", "warps_per_sm", "limited_by")
    print(" ".join(f"{c:>13}" for c in cols))
    for prec in args.precisions:
        jobs = []
        for n in args.cells:
            for bd in args.block_dims:
                bd = bd or default_block_dim(n)
                if bd > n or n % bd:
                    continue
                for cap in args.max_registers:
                    for fm in ([False, True] if args.fast_math else [False]):
                        for order in ([2, 1] if args.euler else [2]):
                            jobs.append(dict(kernel="tiled", cells=n, block_dim=bd, max_registers=cap, fast_math=fm,
                                             time_order=order))
        for n in args.cells:
            for k in args.chunked:
                if n % k == 0 and n // k <= 1024:
                    jobs += [dict(kernel="chunked", cells=n, block_dim=k, max_registers=cap, fast_math=False,
                                  time_order=2) for cap in args.max_registers]
        if args.loop:
            jobs.append(dict(kernel="loop", cells=0, block_dim=0, max_registers=0, fast_math=False, time_order=2))
        for job in jobs:
            rec = compile_variant(precision=prec, arch=args.arch, **job)
            records.append(rec)
            print(" ".join(f"{str(rec.get(c, '')):>13}" for c in cols), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(machine=machine.describe(argv=argv), arch=args.arch,
                                                   limits=SM90 if args.arch == 90 else None, records=records),
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
