#!/usr/bin/env python3
"""How far CUDA and CPU results of the same scene drift apart (issues 3 and 7: the documented
CPU-vs-CUDA tolerance).

    python3 scripts/cuda_agreement.py --device cuda:0 --json agreement.json
    python3 scripts/cuda_agreement.py --device cpu --periods 2 --cells 32   # smoke: CPU vs CPU

(CPU against CPU the loop rows are exactly 0; the tiled rows differ by an ulp or so, the CPU
tiled kernel's vector exp/pow, docs/accuracy.md.)

The same members (the paper's oscillon physics at several Gamma, planar and radial, with a
seeded noisy initial condition) run on the CPU with the loop kernel and on ``--device`` with
both the tiled and the loop kernel, in float64 and float32. For every combination it prints
the largest |h_dev - h_cpu| over members and cells after each of the requested numbers of
periods, the largest relative mass difference, and the largest difference of the
stroboscopic amplitude. The two devices run the same discrete scheme; they differ only in
the order of a few floating-point operations (FMA contraction) and in libm vs CUDA math for
exp/sqrt, so the differences start at round-off and grow only where the dynamics itself
amplifies them (a chaotic or unstable member).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from vibsand.cli import argtypes
from vibsand.kernels.observe import OBS
from vibsand.sim import machine
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble

__all__ = ["agreement", "main"]

GAMMAS = (2.2, 2.5, 3.0, 3.9)


def _params(m: int) -> ParamTable:
    g = np.resize(np.array(GAMMAS), m)
    return ParamTable(dict(PAPER_OSCILLON, gamma=g, length=np.full(m, 20.0),
                           ic_amp=np.resize(np.array([0.5, 1.0, 2.0]), m), noise=np.full(m, 0.01)))


def _run(pt, geometry, precision, device, kernel, n_cells, checkpoints):
    fast = kernel.endswith("-fastmath")
    kernel = kernel.removesuffix("-fastmath")
    eff = Effects.oscillon(geometry=geometry, boundary="wall" if geometry == "radial" else "periodic")
    ens = Ensemble(pt, effects=eff, n_cells=n_cells, ic="oscillon", precision=precision, device=device,
                   kernel=kernel, fast_math=fast, seeds=np.arange(pt.size) + 5)
    out, done = [], 0
    for p in checkpoints:
        w = ens.advance(p - done)
        done = p
        h = ens.state()[0].astype(np.float64)
        out.append((h, w.obs[:, -1, OBS["amp"]].astype(np.float64), w.obs[:, -1, OBS["mass"]].astype(np.float64)))
    return out


def agreement(device: str, *, members: int = 8, n_cells: int = 128, checkpoints=(5, 50),
              precisions=("float64", "float32"), geometries=("planar", "radial"), fast_math=False, log=print):
    """Rows of {geometry, precision, kernel, periods, max_abs_h, max_rel_mass, max_abs_amp, h_scale}."""
    pt = _params(members)
    rows = []
    for geometry in geometries:
        for precision in precisions:
            t0 = time.perf_counter()
            ref = _run(pt, geometry, precision, "cpu", "loop", n_cells, checkpoints)
            t_cpu = time.perf_counter() - t0
            kernels = ["tiled", "loop"] + (["tiled-fastmath"] if fast_math and precision == "float32" else [])
            for kernel in kernels:
                t0 = time.perf_counter()
                got = _run(pt, geometry, precision, device, kernel, n_cells, checkpoints)
                t_dev = time.perf_counter() - t0
                for p, (hr, ar, mr), (hg, ag, mg) in zip(checkpoints, ref, got):
                    per_member = np.max(np.abs(hg - hr), axis=1)
                    row = dict(geometry=geometry, precision=precision, kernel=kernel, periods=int(p),
                               max_abs_h=float(per_member.max()),
                               per_member_abs_h=[float(x) for x in per_member],
                               max_rel_mass=float(np.max(np.abs(mg - mr) / np.abs(mr))),
                               max_abs_amp=float(np.max(np.abs(ag - ar))),
                               h_scale=float(np.max(np.abs(hr))), cpu_s=t_cpu, device_s=t_dev)
                    rows.append(row)
                    log(f"{geometry:7s} {precision:8s} {kernel:14s} {p:5d} {row['max_abs_h']:11.3e} "
                        f"{row['max_rel_mass']:12.3e} {row['max_abs_amp']:11.3e}   "
                        + " ".join(f"{x:.0e}" for x in per_member))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cuda:0", help="the device compared with the CPU (cpu: a self-check)")
    ap.add_argument("--members", type=argtypes.int_at_least(1), default=8)
    ap.add_argument("--cells", type=argtypes.int_at_least(8), default=128)
    ap.add_argument("--periods", type=argtypes.ints_in(1, empty=False, increasing=True), default="5,50",
                    help="comma list of increasing checkpoints in drive periods")
    ap.add_argument("--fast-math", action="store_true", help="also the float32 tiled kernel built with --use_fast_math")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    checkpoints = tuple(a.periods)
    a.device = argtypes.require_device(ap, a.device)
    print(f"{'geometry':7s} {'prec':8s} {'kernel':14s} {'per':>5s} {'max|dh|':>11s} {'max rel dM':>12s} "
          f"{'max|d amp|':>11s}   per member max|dh|")
    rows = agreement(a.device, members=a.members, n_cells=a.cells, checkpoints=checkpoints, fast_math=a.fast_math)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(dict(machine=machine.describe(a.device, argv=argv), members=a.members, cells=a.cells,
                           gammas=list(GAMMAS), rows=rows), fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
