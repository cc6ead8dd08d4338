#!/usr/bin/env python3
"""Machine instructions per cell and stage in the compiled CUDA code, and the bound they set.

No GPU is needed. The chunked kernel unrolls each lane's K cells, so compiling it at two
values of K (K1 < K2) and disassembling both CUBINs (NVIDIA's nvdisasm, from the
``nvidia-cuda-nvdisasm`` wheel: ``pip install vibsand[sass]``) gives, by difference, the
instructions one more cell adds to the code of one time step: the per-cell work of both
Heun stages divided by 2 is the count per cell and stage. Everything that does not scale
with K (the time bookkeeping, the events, the observables) cancels. The count is static:
it includes the compare-and-branch around the slow paths of IEEE division and square root,
not the slow paths themselves (they are out of line), so it is close to what one cell costs
on the fast path.

From it, an upper bound on the throughput: a multiprocessor issues at most one instruction
per cycle per scheduler for 32 lanes, so

    cell-updates/s <= SMs x schedulers x 32 x clock / (instructions per cell-update)

with the card's specification (H100 SXM: 132 SMs, 4 schedulers each, 1.98 GHz boost), as if
every slot were used. A rate above it needs fewer instructions per cell, not a better kernel.

Example:
    python scripts/cuda_sass.py --json docs/cuda_sass.json
"""
from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from vibsand import argtypes, machine

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cuda_resources import compile_variant, nvrtc_archs  # noqa: E402

H100_SXM = dict(sms=132, schedulers=4, lanes=32, clock_hz=1.98e9)   # NVIDIA's specification
OPCODE = re.compile(r"/\*[0-9a-f]{4,}\*/\s+(?:@!?U?P\w+\s+)?([A-Z][A-Z0-9_]*)")


def find_nvdisasm():
    """Path of nvdisasm: on PATH, or in the nvidia-cuda-nvdisasm wheel; None if neither."""
    exe = shutil.which("nvdisasm")
    if exe:
        return exe
    try:
        import nvidia
    except ImportError:
        return None
    for root in nvidia.__path__:
        for exe in sorted(glob.glob(os.path.join(root, "cu*", "bin", "nvdisasm"))):
            return exe
    return None


def opcode_counts(nvdisasm: str, cubin: str) -> collections.Counter:
    """How often each opcode (without modifiers) appears in the CUBIN's code."""
    out = subprocess.run([nvdisasm, "-c", cubin], capture_output=True, text=True, check=True).stdout
    return collections.Counter(OPCODE.findall(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=argtypes.int_at_least(16), default=512, help="grid size N (default 512)")
    ap.add_argument("--k-pair", type=argtypes.ints_in(2, 64, empty=False, increasing=True), default="4,8",
                    help="the two cells-per-lane counts K1,K2 to difference (default 4,8)")
    ap.add_argument("--precisions", type=argtypes.names_of("float32", "float64", empty=False), default="float32,float64")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if len(args.k_pair) != 2 or any(args.cells % k for k in args.k_pair):
        ap.error(f"argument --k-pair: give two counts that divide --cells {args.cells}")
    nvdisasm = find_nvdisasm()
    if nvdisasm is None:
        print("error: nvdisasm not found (pip install nvidia-cuda-nvdisasm, or put the CUDA toolkit's on PATH)",
              file=sys.stderr)
        return 2
    if 90 not in nvrtc_archs():
        print("error: this Warp build's NVRTC cannot compile for sm_90", file=sys.stderr)
        return 2
    k1, k2 = args.k_pair
    rows = []
    print(f"{'precision':>9} {'fast_math':>9} {'instr/cell-stage':>16} {'FP32':>6} {'FP64':>6} {'MUFU':>5} "
          f"{'bound (cell-updates/s)':>22}")
    for prec in args.precisions:
        for fm in (False, True):
            counts = {}
            for k in (k1, k2):
                rec = compile_variant(precision=prec, cells=args.cells, block_dim=k, max_registers=0, fast_math=fm,
                                      time_order=2, arch=90, kernel="chunked", keep_cubin=True)
                counts[k] = opcode_counts(nvdisasm, rec["cubin"])
            per = {op: (counts[k2][op] - counts[k1][op]) / ((k2 - k1) * 2) for op in set(counts[k1]) | set(counts[k2])}
            per = {op: round(x, 3) for op, x in sorted(per.items()) if x}
            total = sum(per.values())
            fp32 = sum(x for op, x in per.items() if op[0] == "F" and op not in ("FCHK",) or op.startswith("HF"))
            fp64 = sum(x for op, x in per.items() if op.startswith("D"))
            mufu = per.get("MUFU", 0.0)
            slots = H100_SXM["sms"] * H100_SXM["schedulers"] * H100_SXM["lanes"] * H100_SXM["clock_hz"]
            bound = slots / (2 * total) if total > 0 else float("nan")
            rows.append(dict(precision=prec, fast_math=fm, cells=args.cells, k_pair=[k1, k2],
                             instructions_per_cell_stage=round(total, 2), fp32=round(fp32, 2), fp64=round(fp64, 2),
                             mufu=mufu, by_opcode=per, issue_bound_cell_updates_per_s=bound))
            print(f"{prec:>9} {str(fm):>9} {total:16.1f} {fp32:6.1f} {fp64:6.1f} {mufu:5.1f} {bound:22.3g}", flush=True)
    print(f"bound: {H100_SXM['sms']} SMs x {H100_SXM['schedulers']} schedulers x 32 lanes x "
          f"{H100_SXM['clock_hz'] / 1e9:.2f} GHz (H100 SXM specification) / (2 stages x instructions per cell-stage)")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(machine=machine.describe(argv=argv), card=H100_SXM, rows=rows),
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
