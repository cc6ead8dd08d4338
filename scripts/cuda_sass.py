#!/usr/bin/env python3
"""Machine instructions per cell and stage in the compiled CUDA code, and the bound they set.

No GPU is needed. The chunked kernel unrolls each lane's K cells and its time-stepping
stages, so the code of one stage at one cell can be isolated by compiling four variants,
K1 < K2 cells per lane times forward Euler (one stage) or Heun (two), disassembling the
CUBINs (NVIDIA's nvdisasm, from the ``nvidia-cuda-nvdisasm`` wheel: ``pip install
vibsand[sass]``) and taking the mixed difference

    per cell and stage = [n(K2, Heun) - n(K1, Heun) - n(K2, Euler) + n(K1, Euler)] / (K2 - K1)

Everything that does not scale with both K and the stage count cancels: the time
bookkeeping, the per-cell code of the events (kick, samples, window loads and stores) and
the observables. The count is static: it includes the compare-and-branch around the slow
paths of IEEE division and square root, not the slow paths themselves (they are out of
line), so it is what one cell costs on the fast path.

From it, an upper bound on the throughput: a multiprocessor issues at most one instruction
per cycle per scheduler for 32 lanes, so

    cell-updates/s <= SMs x schedulers x 32 x clock / (2 x instructions per cell and stage)

with the card's specification (H100 SXM: 132 SMs, 4 schedulers each, 1.98 GHz boost), as if
every slot were used and the Heun average and the per-step work were free; the second bound
counts only the floating-point instructions (and the special-function unit's), every
integer, move and branch instruction free. The integer and move counts move with the pair of
K (the compiler arranges the unrolled cells differently); the floating-point count is the
arithmetic of the scheme and barely does. A rate above these bounds needs fewer
instructions per cell, not a better kernel.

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

from vibsand.cli import argtypes
from vibsand.sim import machine
from vibsand.sim.cuda_build import compile_variant
from vibsand.sim.warp_setup import nvrtc_archs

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
    ap.add_argument("--k-pair", type=argtypes.ints_in(2, 64, empty=False, increasing=True), default="2,4",
                    help="the two cells-per-lane counts K1,K2 to difference (default 2,4: no spills in either precision)")
    ap.add_argument("--precisions", type=argtypes.names_of("float32", "float64", empty=False), default="float32,float64")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if len(args.k_pair) != 2 or any(args.cells % k for k in args.k_pair):
        ap.error(f"argument --k-pair: give two counts that divide --cells {args.cells}")
    nvdisasm = find_nvdisasm()
    if nvdisasm is None:
        print("error: nvdisasm not found (pip install 'vibsand[sass]' or nvidia-cuda-nvdisasm, or put the CUDA toolkit's on PATH)",
              file=sys.stderr)
        return 2
    if 90 not in nvrtc_archs():
        print("error: this Warp build's NVRTC cannot compile for sm_90", file=sys.stderr)
        return 2
    k1, k2 = args.k_pair
    rows = []
    slots = H100_SXM["sms"] * H100_SXM["schedulers"] * H100_SXM["lanes"] * H100_SXM["clock_hz"]
    print(f"{'precision':>9} {'fast_math':>9} {'all/cell-stage':>14} {'float/cell-stage':>16} {'MUFU':>5} "
          f"{'bound, all':>11} {'bound, float only':>17}")
    for prec in args.precisions:
        for fm in (False, True):
            n = {}
            for k in (k1, k2):
                for order in (1, 2):
                    rec = compile_variant(precision=prec, cells=args.cells, block_dim=k, max_registers=0, fast_math=fm,
                                          time_order=order, arch=90, kernel="chunked", keep_cubin=True)
                    n[k, order] = opcode_counts(nvdisasm, rec["cubin"])
            ops = set().union(*n.values())
            per = {op: (n[k2, 2][op] - n[k1, 2][op] - n[k2, 1][op] + n[k1, 1][op]) / (k2 - k1) for op in ops}
            per = {op: round(x, 3) for op, x in sorted(per.items()) if x}
            total = sum(per.values())
            # floating point: the FP32 and FP64 pipes' opcodes and the special-function unit (MUFU)
            fp = sum(x for op, x in per.items() if (op[0] in "FD" or op.startswith("HF")) and op != "FCHK") + \
                per.get("MUFU", 0.0)
            rows.append(dict(precision=prec, fast_math=fm, cells=args.cells, k_pair=[k1, k2],
                             instructions_per_cell_stage=round(total, 2), float_per_cell_stage=round(fp, 2),
                             mufu=per.get("MUFU", 0.0), by_opcode=per,
                             issue_bound_cell_updates_per_s=slots / (2 * total),
                             float_issue_bound_cell_updates_per_s=slots / (2 * fp)))
            print(f"{prec:>9} {str(fm):>9} {total:14.1f} {fp:16.1f} {per.get('MUFU', 0.0):5.1f} "
                  f"{slots / (2 * total):11.3g} {slots / (2 * fp):17.3g}", flush=True)
    print(f"bound: {H100_SXM['sms']} SMs x {H100_SXM['schedulers']} schedulers x 32 lanes x "
          f"{H100_SXM['clock_hz'] / 1e9:.2f} GHz (H100 SXM specification) / (2 stages x instructions per cell and "
          f"stage); 'float only' counts every integer, move and branch instruction as free")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(machine=machine.describe(argv=argv), card=H100_SXM, rows=rows),
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
