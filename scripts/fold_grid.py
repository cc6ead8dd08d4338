#!/usr/bin/env python3
"""The fold's position against the grid: a table, a fit and a figure over fold_curves.py's JSON files.

A thin example over scripts/fold_curves.py's output (docs/oscillons.md, "Converged in the grid"): each
file holds one fold (`fold_curves.py --planes "" --cells N [--safety S] --json F`), the state it started
from, its cell count and time-step safety. Per state, the folds at one safety are listed by cells with the
change from the previous one, and where three or more lie at N >= --fit-from, the extrapolation
F(N) = F_inf + a (N0 / N)^p is fitted (scipy's least squares; its standard errors come with it). The
figure draws F against N, the fit and F_inf.

    python scripts/fold_grid.py docs/gpu/fold_grid/*.json --json grid.json --figure grid.png [--fit-from 256]
"""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from vibsand.cli import argtypes


def load(paths) -> list:
    rows = []
    for p in paths:
        try:
            d = json.loads(Path(p).read_text())
            rows.append(dict(state=str(d["state"]), cells=int(d["cells"]), safety=float(d["safety"]),
                             fold=float(d["fold"]), file=Path(p).name,
                             device=(d.get("machine") or {}).get("device_name", d.get("device", "?"))))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{p}: not a fold file of scripts/fold_curves.py ({e})") from None
    return rows


def fit(cells, folds, n0: float):
    """(F_inf, a, p) and their standard errors for F = F_inf + a (n0 / N)^p, or None (fewer than 3 points,
    or the fit does not converge)."""
    from scipy.optimize import OptimizeWarning, curve_fit

    if len(cells) < 3:
        return None
    f = lambda n, finf, a, p: finf + a * (n0 / n) ** p  # noqa: E731
    d = folds[0] - folds[-1]
    try:
        with warnings.catch_warnings():   # three points determine the fit exactly: no covariance, said as nan
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, pcov = curve_fit(f, cells, folds, p0=[folds[-1] - 0.3 * d, d, 2.0], maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    err = np.sqrt(np.diag(pcov)) if len(cells) > 3 else np.full(3, np.nan)
    return dict(F_inf=float(popt[0]), a=float(popt[1]), p=float(popt[2]), errors=[float(e) for e in err],
                n0=n0, points=len(cells))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+", help="fold_curves.py JSON files, one fold each")
    ap.add_argument("--fit-from", type=argtypes.int_at_least(1), default=256,
                    help="fit the extrapolation to the folds at this many cells and more (default 256)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--figure", default=None)
    args = ap.parse_args(argv)
    try:
        rows = load(args.files)
    except ValueError as e:
        ap.error(str(e))
    out = {"fit_from": args.fit_from, "series": []}
    for key in sorted({(r["state"], r["safety"]) for r in rows}):
        pts = sorted((r for r in rows if (r["state"], r["safety"]) == key), key=lambda r: r["cells"])
        cells = np.array([r["cells"] for r in pts], dtype=float)
        folds = np.array([r["fold"] for r in pts])
        sel = cells >= args.fit_from
        ft = fit(cells[sel], folds[sel], float(args.fit_from))
        print(f"{key[0]}, safety {key[1]:g}:")
        for k, r in enumerate(pts):
            step = "" if k == 0 else f"  change {r['fold'] - pts[k - 1]['fold']:+.6f}"
            off = f"  from F_inf {r['fold'] - ft['F_inf']:+.6f}" if ft else ""
            print(f"  {r['cells']:5d} cells  fold {r['fold']:.6f}{step}{off}  ({r['device']})")
        if ft:
            print(f"  fit over {ft['points']} points (N >= {args.fit_from}): F_inf = {ft['F_inf']:.6f} "
                  f"+- {ft['errors'][0]:.2g}, order p = {ft['p']:.2f} +- {ft['errors'][2]:.2g}")
        out["series"].append(dict(state=key[0], safety=key[1], points=pts, fit=ft))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        series = out["series"]
        fig, axes = plt.subplots(1, len(series), figsize=(4.6 * len(series), 3.8), squeeze=False)
        for ax, s in zip(axes[0], series):
            n = np.array([p["cells"] for p in s["points"]])
            f = np.array([p["fold"] for p in s["points"]])
            ax.plot(n, f, "o-", color="k", label="fold")
            if s["fit"]:
                ft = s["fit"]
                nn = np.geomspace(args.fit_from, max(n.max(), args.fit_from) * 2, 60)
                ax.plot(nn, ft["F_inf"] + ft["a"] * (ft["n0"] / nn) ** ft["p"], "--", color="C0",
                        label=f"fit, p = {ft['p']:.2f}")
                ax.axhline(ft["F_inf"], color="C0", lw=0.8, label=f"F_inf = {ft['F_inf']:.5f}")
            ax.set_xscale("log", base=2)
            ax.set_xlabel("cells")
            ax.set_ylabel("Gamma at the fold")
            ax.set_title(f"{s['state']}, safety {s['safety']:g}", fontsize=9)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=120)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(argtypes.run_script(main))
