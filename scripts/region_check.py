#!/usr/bin/env python3
"""Does an existence map's boundary follow the fold curve? Row by row, the distance between them.

A thin example over vibsand.io (docs/scans.md, "Maps seeded from a whole branch"): for a map over
(Gamma, X) (`vibsand run radial-region`) and the fold curve in that plane (a fold file), each row
of constant X is cut where the verdict changes from not-oscillon to oscillon going up in Gamma,
and the fold curve's Gamma at that X (interpolated along the curve where it runs across the rows)
is compared with the cut: they should differ by at most one grid step (and the fold lie between
the last member below and the first above; the curve is interpolated linearly between its
points, which limits that finer test). Rows above the curve's largest X (where the curve runs up in Gamma at
constant X) are compared in X instead: each column's last oscillon below X_max and first other
member above it.

    python scripts/region_check.py region.h5 radial-oscillon-folds --json docs/region_check.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vibsand.cli import argtypes
from vibsand.io.orbit_io import read_fold
from vibsand.io.states import resolve
from vibsand.io.store import ScanFile


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("map", help="a map over (gamma, X)")
    ap.add_argument("folds", help="the fold file of the curve in (gamma, X), or a built-in state name")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    path = resolve(args.folds, "folds")
    fold = read_fold(path)
    x = fold["param2"]
    with ScanFile.open(args.map) as f:
        g = np.asarray(f.param("gamma"))
        xs = np.asarray(f.param(x))
        osc = f.verdicts() == f.verdict_names.index("oscillon")
    G, X = np.unique(g), np.unique(xs)
    dg, dx = float(np.diff(G).min()), float(np.diff(X).min())
    grid = np.zeros((X.size, G.size), dtype=bool)
    grid[np.searchsorted(X, xs), np.searchsorted(G, g)] = osc
    cg, cx = fold["values"], fold["values2"]
    xmax = float(cx.max())
    slope = cx < xmax - 1e-3           # the part of the curve that runs across the rows
    order = np.argsort(cx[slope])
    rows = []
    for i, xv in enumerate(X):
        if not (cx[slope].min() <= xv <= cx[slope].max()):
            continue
        gf = float(np.interp(xv, cx[slope][order], cg[slope][order]))
        on = np.flatnonzero(grid[i])
        first = float(G[on[0]]) if on.size else None
        rows.append(dict(x=float(xv), gamma_fold=gf, first_oscillon=first,
                         differs_by=None if first is None else first - gf,
                         within_one_step=first is not None and abs(first - gf) <= dg + 1e-9,
                         brackets=first is not None and first - dg - 1e-9 <= gf <= first + 1e-9))
    cols = []
    for j, gv in enumerate(G):
        if gv < cg[~slope].min() if (~slope).any() else True:
            continue
        on = np.flatnonzero(grid[:, j])
        last = float(X[on[-1]]) if on.size else None
        cols.append(dict(gamma=float(gv), x_fold=xmax, last_oscillon=last,
                         within_one_step=last is not None and last - 1e-9 <= xmax <= last + dx + 1e-9))
    out = dict(map=args.map, folds=str(path), param2=x, grid_step=[dg, dx], rows=rows, columns=cols,
               rows_within=sum(r["within_one_step"] for r in rows), rows_bracketed=sum(r["brackets"] for r in rows),
               columns_within=sum(c["within_one_step"] for c in cols))
    for r in rows:
        print(f"{x} = {r['x']:.4g}: fold at gamma {r['gamma_fold']:.4f}, first oscillon {r['first_oscillon']:.3f}"
              f" ({r['differs_by']:+.4f}){'' if r['brackets'] else ': the fold is not between the two members'}"
              f"{'' if r['within_one_step'] else ' OFF BY MORE THAN ONE STEP'}")
    for c in cols:
        print(f"gamma = {c['gamma']:.3f}: fold at {x} {c['x_fold']:.4f}, last oscillon {c['last_oscillon']}"
              f"  {'ok' if c['within_one_step'] else 'OFF'}")
    print(f"rows within one grid step: {out['rows_within']}/{len(rows)} (the fold between the last member below and "
          f"the first above: {out['rows_bracketed']}); columns: {out['columns_within']}/{len(cols)}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(argtypes.run_script(main))
