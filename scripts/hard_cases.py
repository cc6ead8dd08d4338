#!/usr/bin/env python3
"""The hard-case suite of the batched solver (issue 7, item 1): run it and print the table.

    python3 scripts/hard_cases.py                      # the fast set (what CI runs), on the CPU
    python3 scripts/hard_cases.py --slow               # the full set (also what --runslow runs)
    python3 scripts/hard_cases.py --only slope --device cuda:0 --markdown

Every case is a small batch of layers pushed to an extreme (steep slopes, nearly emptied
layers, strong and period-doubled drives, exaggerated repose/fluidization, very sharp
repose, long float32 runs, fine grids). For each member it records the outcome:

* ``ok``: no NaN/Inf in h or v, h >= 0 everywhere, and the relative mass drift
  max_k |M_k - M_0| / M_0 over all stroboscopic samples below the case's stated bound
  (M_0 is the mass of the initial state, summed in float64);
* or a clean per-member ``invalid`` status (non-finite, negative h, time step collapsed):
  the member is frozen, and every other member of the same batch is bit for bit what the
  same batch without the invalid members computes (checked by rerunning it).

The catalogue and its runner are vibsand.sim.hard_cases; ``tests/test_hard_cases.py`` runs the same
catalogue under pytest (fast set in CI, the full set with --runslow).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from vibsand.cli import argtypes
from vibsand.sim.hard_cases import cases, run_case, table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu", help="Warp device: cpu (default) or cuda:0")
    ap.add_argument("--slow", action="store_true", help="the full set (10^4 periods, 4096 cells, ...): minutes")
    ap.add_argument("--only", default=None, metavar="TEXT", help="only the cases whose name contains TEXT")
    ap.add_argument("--kernel", default=None, choices=("auto", "loop", "tiled"), help="override each case's kernel (default: auto)")
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the outcomes to FILE as JSON")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    a = ap.parse_args(argv)
    sel = cases(slow=a.slow, only=a.only)
    if a.list:
        for c in sel:
            print(f"{c.name:28s} {'slow' if c.slow else 'fast'}  {c.what}")
        return 0
    a.device = argtypes.require_device(ap, a.device)
    outs = []
    for c in sel:
        if a.kernel:
            c = dataclasses.replace(c, kernel=a.kernel)
        o, _ = run_case(c, a.device)
        outs += o
        print(table(o), file=sys.stderr, flush=True)
    print(table(outs, markdown=a.markdown))
    if a.json:
        with open(a.json, "w") as f:
            json.dump([dataclasses.asdict(o) for o in outs], f, indent=1)
    return 0 if all(o.passed for o in outs) else 1


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
