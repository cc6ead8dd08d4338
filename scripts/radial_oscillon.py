#!/usr/bin/env python3
"""The radial oscillon found by the ensemble search, and the Gamma range where it survives.

The Latin-hypercube search (scripts/oscillon_search.py --vary-hysteresis --members 512
--periods 150 --cells 128, seed 0) found localized, period-2, steady radial states at
weaker hysteresis than the paper's 1D oscillon (B1 ~ 11-14 instead of 19, eta ~ 3-6
instead of 6, kappa ~ 0.12-0.18 instead of 0.2) and Gamma ~ 3.1. This script

1. grows the oscillon from its search member's initial condition (inward velocity, thinned
   centre, seeded noise) for P periods, at two resolutions and both precisions, and carries
   the grown state to 2N and 4N cells to check that the solution itself converges;
2. continues the grown state at every Gamma of a scan at omega = 1.6 (same B1, eta, kappa)
   and records where it survives (localized, period-2, steady) and where it decays;
3. draws the two phases (profiles and surfaces of revolution) and the space-time diagram in r.

"Oscillon" (JSON ``alive`` and ``survives``) is the verdict of `vibsand.scan.verdict.classify` for
radial layers over the last 20 periods (default `Thresholds` otherwise: localized with the
``localized_amp`` guard, period 2, steady, at most two excited regions). The metrics next to it
are `vibsand.scan.verdict.METRIC_NAMES` (amp_mean, amp_max, extent_frac, n_regions, p2_ratio,
d1_median, steadiness). Before, the script had its own criteria (amp > 0.1, extent < R/2,
d2 < 0.2 d1, spread of the one-phase amplitude < 5%) and wrote amp, d1, d2, extent, spread.

    python scripts/radial_oscillon.py --device cpu --out docs/img --json docs/radial_oscillon.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from vibsand.cli import argtypes
from vibsand.scan import verdict
from vibsand.scan.verdict import Thresholds
from vibsand.sim import machine
from vibsand.sim.params import PAPER_OSCILLON, RADIAL_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble

#: search member 368 (seed 368) of the run described above (vibsand.sim.params.RADIAL_OSCILLON)
FOUND = {k: RADIAL_OSCILLON[k] for k in ("gamma", "B1", "eta", "kappa", "ic_amp", "ic_width", "ic_depth")}
RADIUS = RADIAL_OSCILLON["length"]
#: periods per launch (the launch windows are part of the result's bits)
LAUNCH = 25


def table(m, **over):
    cols = {k: np.full(m, v) for k, v in PAPER_OSCILLON.items()}
    cols.update({k: np.full(m, v) for k, v in FOUND.items()})
    cols.update(length=np.full(m, RADIUS), noise=np.full(m, RADIAL_OSCILLON["noise"]))
    cols.update({k: np.asarray(v, dtype=float) * np.ones(m) for k, v in over.items()})
    return ParamTable(cols)


def classify(obs, status, k=20):
    """(alive (M,) bool, metrics) of `vibsand.scan.verdict.classify` over the last k periods of radial
    members: alive where the verdict is "oscillon" (localized, period 2, steady)."""
    thr = Thresholds(last=k)
    code, metrics = verdict.classify(obs[:, -min(k, obs.shape[1]):], status, RADIUS, thr, radial=True)
    return code == verdict.OSCILLON, metrics


def run(pt, n, periods, device, precision="float32", initial=None, snapshot_last=0, seeds=None):
    """(ensemble, obs, snap_h or None, status): `periods` periods in launches of 25, snapshots
    every period in the launches that reach the last `snapshot_last` periods."""
    eff = Effects.oscillon(geometry="radial", boundary="wall")
    kw = dict(ic="given", initial=initial) if initial is not None else dict(ic="oscillon")
    ens = Ensemble(pt, effects=eff, n_cells=n, device=device, precision=precision,
                   seeds=seeds if seeds is not None else np.full(pt.size, 368), **kw)
    # launches of 25 from period 0; the first one ending after periods - snapshot_last starts at q
    q = LAUNCH * (max(periods - snapshot_last, 0) // LAUNCH) if snapshot_last > 0 else periods
    obs, snaps = [], None
    if q > 0:
        w = ens.run(q, periods_per_launch=LAUNCH)
        obs.append(w.obs)
    if q < periods:
        w = ens.run(periods - q, periods_per_launch=LAUNCH, snapshot_every=1)
        obs.append(w.obs)
        snaps = w.snap_h
    return ens, np.concatenate(obs, axis=1), snaps, w.status


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--periods", type=argtypes.int_at_least(2), default=300,
                    help="periods to grow the oscillon (at least 2: its last two phases are compared)")
    ap.add_argument("--cells", type=argtypes.int_at_least(8), default=128)
    ap.add_argument("--gamma-scan", type=argtypes.scan(0), default="2.9,3.9,0.05", help="start,stop,step of the continuation scan")
    ap.add_argument("--scan-periods", type=argtypes.int_at_least(1), default=200)
    ap.add_argument("--no-resolution-check", action="store_true")
    ap.add_argument("--out", default=".")
    ap.add_argument("--json", default="radial_oscillon.json")
    args = ap.parse_args(argv)
    args.device = argtypes.require_device(ap, args.device)
    t0 = time.perf_counter()
    result = dict(machine=machine.describe(args.device, argv=argv), found=FOUND, radius=RADIUS,
                  omega=PAPER_OSCILLON["omega"])
    # 1. grow it, at two resolutions and both precisions
    variants = [(args.cells, "float32")]
    if not args.no_resolution_check:
        variants += [(args.cells, "float64"), (2 * args.cells, "float32")]
    grown = {}
    for n, prec in variants:
        ens, obs, snaps, status = run(table(1), n, args.periods, args.device, prec, snapshot_last=60)
        alive, st = classify(obs, status)
        grown[(n, prec)] = (ens, obs, snaps)
        result[f"grow_N{n}_{prec}"] = dict(alive=bool(alive[0]), **{k: float(v[0]) for k, v in st.items()},
                                         centre_h_phases=[float(snaps[0, -2, 0]), float(snaps[0, -1, 0])])
        print(f"grown N={n} {prec}: oscillon={bool(alive[0])} " + " ".join(f"{k}={float(v[0]):.3g}" for k, v in st.items()),
              flush=True)
    ens, obs, snaps = grown[(args.cells, "float32")]
    h, v = ens.state()
    # 1b. the grown state, carried to finer grids (mass-preserving interpolation): does the
    # solution itself converge? (growing from the IC at 2N may miss its basin)
    if not args.no_resolution_check:
        n0 = args.cells
        r0 = (np.arange(n0) + 0.5) * RADIUS / n0
        rf0 = np.concatenate([[0.0], (np.arange(n0) + 1.0) * RADIUS / n0])
        for n in (2 * n0, 4 * n0):
            r1 = (np.arange(n) + 0.5) * RADIUS / n
            rf1 = (np.arange(n) + 1.0) * RADIUS / n
            h1 = np.interp(r1, r0, h[0])
            h1 *= np.sum(h[0] * r0) * (RADIUS / n0) / (np.sum(h1 * r1) * (RADIUS / n))
            v1 = np.interp(rf1, rf0, np.concatenate([[0.0], v[0]]))
            _, o1, s1, status1 = run(table(1), n, 150, args.device, initial=(h1[None], v1[None]), snapshot_last=2)
            al, st1 = classify(o1, status1)
            result[f"continued_N{n}"] = dict(alive=bool(al[0]), **{k: float(x[0]) for k, x in st1.items()},
                                            centre_h_phases=[float(s1[0, -2, 0]), float(s1[0, -1, 0])])
            print(f"continued at N={n}: oscillon={bool(al[0])} " + " ".join(f"{k}={float(x[0]):.4g}" for k, x in st1.items())
                  + f" axis h {s1[0, -2, 0]:.4f}/{s1[0, -1, 0]:.4f}", flush=True)
    # 2. continuation in Gamma at omega = 1.6
    a, b, s = args.gamma_scan
    gam = np.round(np.arange(a, b + 0.5 * s, s), 4)
    m = gam.size
    ens2, obs2, _, status2 = run(table(m, gamma=gam), args.cells, args.scan_periods, args.device,
                                 initial=(np.repeat(h, m, 0), np.repeat(v, m, 0)))
    alive, st = classify(obs2, status2)
    result["scan"] = [dict(gamma=float(g), survives=bool(al), **{k: float(x[i]) for k, x in st.items()})
                      for i, (g, al) in enumerate(zip(gam, alive))]
    surv = gam[alive]
    result["survives_gamma"] = [float(surv.min()), float(surv.max())] if surv.size else None
    for r in result["scan"]:
        print(f"Gamma {r['gamma']:.3f}: {'survives' if r['survives'] else 'decays/changes'} amp={r['amp_mean']:.3g} "
              f"extent/R={r['extent_frac']:.3g} d2/d1={r['p2_ratio']:.2g}", flush=True)
    print(f"survives for Gamma in {result['survives_gamma']} (scan step {s})", flush=True)
    result["wall_s"] = time.perf_counter() - t0
    # 3. pictures
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vibsand.viz.radial import radial_pair

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n = args.cells
    r = (np.arange(n) + 0.5) * RADIUS / n
    sh = snaps[0]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    axes[0].plot(r, sh[-2], label=f"period {args.periods - 1}: peak")
    axes[0].plot(r, sh[-1], label=f"period {args.periods}: crater with a rim")
    axes[0].plot(r, 0.5 * (sh[-1] + sh[-2]), "k--", lw=0.8, label="two-period mean")
    axes[0].set_xlabel("r / h0")
    axes[0].set_ylabel("h / h0")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"radial oscillon, its two phases (Gamma = {FOUND['gamma']:.3f}, omega = 1.6)", fontsize=9)
    im = axes[1].imshow(sh[-40:], aspect="auto", origin="lower", cmap="viridis",
                        extent=[0, RADIUS, args.periods - 40, args.periods])
    axes[1].set_xlabel("r / h0")
    axes[1].set_ylabel("t / T (stroboscopic)")
    axes[1].set_title("space-time diagram in r, last 40 periods", fontsize=9)
    fig.colorbar(im, ax=axes[1], label="h / h0")
    fig.tight_layout()
    fig.savefig(out / "radial_oscillon.png", dpi=110)
    plt.close(fig)
    radial_pair(r, sh[-2], sh[-1], out / "radial_oscillon_surface.png", labels=("peak phase", "crater phase"),
                title="radial oscillon as a surface of revolution")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(gam, st["amp_mean"], "o-")
    ax.plot(gam[alive], st["amp_mean"][alive], "o", color="C3", label="survives: localized, period 2, steady")
    ax.set_xlabel("Gamma (omega = 1.6)")
    ax.set_ylabel("amplitude after continuation")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.legend(fontsize=8)
    ax.set_title(f"continuation of the radial oscillon ({args.scan_periods} periods per Gamma)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "radial_oscillon_range.png", dpi=110)
    plt.close(fig)
    with open(args.json, "w") as fh:
        json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
