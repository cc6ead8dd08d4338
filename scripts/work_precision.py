#!/usr/bin/env python3
"""Work-precision: error against wall time for every numerical choice the user has.

Choices: resolution (cells), the time-step safety factor, the time scheme (``--orders``:
forward Euler = 1, Heun = 2, SSP-RK3 = 3; vibsand.sim.tableau) and the precision (float32 /
float64). Two measures of error:

* floquet: the dominant Floquet multiplier of one planar mode against eq13 (exact);
* oscillon: h after P periods (default 50) of the paper's oscillon parameters and initial
  condition (planar, L = 40, all effects, ball drive) against a fine float64 reference,
  compared on the coarse grid by cell averages (the scheme is a finite-volume one); the
  error is ||h - h_ref||_2 / ||h_ref - mean||_2.

Wall times are for one launch after a warm-up launch (compile and load excluded), on the
named device, in this process. Writes a JSON file and a PNG plot; prints a table.

    python scripts/work_precision.py --device cpu --out docs/img/work_precision.png
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from vibsand.cli import argtypes
from vibsand.sim import machine
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble
from vibsand.sim.validate import monodromy

CASE = dict(q=0.9, v0=2.05, B=0.14, D1=0.37, D2=0.37, omega=1.6)   # near-neutral mode


def analytic_dominant(q, v0, B, D1, D2, omega):
    from vibsand.theory.linear import multipliers

    T = 2 * np.pi / omega
    s = np.asarray(multipliers(q, v0, B, D1, D2, T), dtype=complex).ravel()
    return s[np.argmax(np.abs(s))]


def floquet_point(n, safety, order, precision, device):
    eps = 1e-7 if precision == "float64" else 1e-3
    kw = dict(CASE, n_cells=n, safety=safety, time_order=order, precision=precision, device=device, eps=eps)
    monodromy(**kw)                                   # warm-up (compile, load)
    t0 = time.perf_counter()
    mat = monodromy(**kw)
    wall = time.perf_counter() - t0
    s = np.linalg.eigvals(mat)
    s = s[np.argmax(np.abs(s))]
    exact = analytic_dominant(**CASE)
    return dict(measure="floquet", cells=n, safety=safety, order=order, precision=precision,
                wall_s=wall, error=float(abs(s - exact) / abs(exact)))


def oscillon_run(n, safety, order, precision, device, periods):
    pt = ParamTable(dict(PAPER_OSCILLON, length=[40.0], ic_amp=[1.0], ic_width=[2.0], ic_depth=[0.5]))
    ens = Ensemble(pt, effects=Effects.oscillon(), n_cells=n, precision=precision, safety=safety,
                   time_order=order, device=device, ic="oscillon")
    warm = Ensemble(pt, effects=Effects.oscillon(), n_cells=n, precision=precision, safety=safety,
                    time_order=order, device=device, ic="oscillon")
    warm.advance(1)                                   # compile and load outside the timing
    t0 = time.perf_counter()
    win = ens.advance(periods)
    wall = time.perf_counter() - t0
    return ens.state()[0][0].astype(np.float64), wall, int(win.status[0])


def coarsen(h, n):
    return h.reshape(n, -1).mean(axis=1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--periods", type=argtypes.int_at_least(1), default=50)
    ap.add_argument("--ref-cells", type=argtypes.int_at_least(1024, multiple_of=512), default=1024,
                    help="cells of the float64 reference, a multiple of the finest grid (512)")
    ap.add_argument("--orders", type=argtypes.ints_in(1, 3, empty=False), default=[1, 2, 3],
                    help="time orders to sweep (1 Euler, 2 Heun, 3 SSP-RK3)")
    ap.add_argument("--quick", action="store_true", help="tiny sweep (CI smoke test)")
    ap.add_argument("--json", default="work_precision.json")
    ap.add_argument("--out", default="work_precision.png")
    args = ap.parse_args(argv)
    args.device = argtypes.require_device(ap, args.device)
    rows = []
    if args.quick:
        cells, safeties, orders, precs, osc_cells, periods, ref_n = [32, 64], [0.5], [2], ["float64"], [32], 2, 64
    else:
        cells, safeties, orders, precs = [32, 64, 128, 256], [0.9, 0.5, 0.25], args.orders, ["float32", "float64"]
        osc_cells, periods, ref_n = [64, 128, 256, 512], args.periods, args.ref_cells
    for prec in precs:
        for order in orders:
            for sf in safeties:
                for n in cells:
                    r = floquet_point(n, sf, order, prec, args.device)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    href, wref, _ = oscillon_run(ref_n, 0.25 if not args.quick else 0.5, 2, "float64", args.device, periods)
    scale = None
    for prec in precs:
        for order in orders:
            for sf in safeties:
                for n in osc_cells:
                    h, wall, st = oscillon_run(n, sf, order, prec, args.device, periods)
                    ref = coarsen(href, n)
                    scale = np.linalg.norm(ref - ref.mean())
                    err = float(np.linalg.norm(h - ref) / scale) if st == 0 else float("nan")
                    r = dict(measure="oscillon", cells=n, safety=sf, order=order, precision=prec, wall_s=wall,
                             error=err, periods=periods, status=st)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    meta = dict(device=args.device, periods=periods, ref_cells=ref_n, ref_wall_s=wref, case=CASE,
                ref_deviation_l2=float(scale) if scale is not None else None)
    with open(args.json, "w") as fh:
        json.dump(dict(machine=machine.describe(args.device, argv=argv), meta=meta, rows=rows), fh, indent=1)
    plot(rows, args.out, meta)
    print(f"\n{'measure':<9}{'prec':<9}{'order':>6}{'safety':>7}{'cells':>6}{'wall_s':>10}{'error':>11}")
    for r in rows:
        print(f"{r['measure']:<9}{r['precision']:<9}{r['order']:>6}{r['safety']:>7}{r['cells']:>6}{r['wall_s']:>10.4f}{r['error']:>11.3e}")
    return 0


def plot(rows, path, meta):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    markers = {0.9: "o", 0.5: "s", 0.25: "^"}
    colors = {("float64", 2): "C0", ("float64", 1): "C1", ("float64", 3): "C4",
              ("float32", 2): "C2", ("float32", 1): "C3", ("float32", 3): "C5"}
    for ax, measure, title in ((axes[0], "floquet", "Floquet multiplier (rel. error vs eq13)"),
                               (axes[1], "oscillon", f"oscillon h after {meta['periods']} periods (vs {meta['ref_cells']}-cell float64)")):
        for (prec, order), col in colors.items():
            for sf, mk in markers.items():
                pts = sorted((r["wall_s"], r["error"]) for r in rows if r["measure"] == measure and r["precision"] == prec
                             and r["order"] == order and r["safety"] == sf and np.isfinite(r["error"]))
                if pts:
                    x, y = zip(*pts)
                    ax.loglog(x, y, marker=mk, color=col, lw=1, label=f"{prec} order {order} safety {sf}")
        ax.set_xlabel(f"wall time per run [s] ({meta['device']})")
        ax.set_ylabel("error")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
