#!/usr/bin/env python3
"""Search for oscillons: many seeded initial conditions and parameter points at once.

Latin-hypercube samples over Gamma, the initial condition (inward velocity amplitude,
width, central thinning) and, optionally, the hysteresis parameters (B1, eta, kappa) as
factors around the paper's Fig. 5 values; planar and/or radial layers; the full physics
with the inelastic-ball drive. Each member is classified by `vibsand.scan.verdict.classify` (the
scenes' verdict, default `Thresholds`, radial layers with ``radial=True``) from its in-kernel
observables over the last K = 10 periods: invalid, flat, oscillon, several or extended (see
vibsand/scan/verdict.py). The samples are `vibsand.scan.space.latin_hypercube`'s, the scenes'
``method = "lhs"``.

Changed meanings: before, the script had its own classifier (amp > 0.05, mean d2 < 0.2 mean d1,
one region, extent < L/2, std/mean of amp < 0.1; no ``localized_amp`` guard, no "several") and
its own Latin hypercube, so a seed's samples and verdicts differ from runs made before. The
per-member metrics in the JSON are now `vibsand.scan.verdict.METRIC_NAMES` (amp_mean, amp_max,
extent_frac, n_regions, p2_ratio, d1_median, steadiness) instead of amp, d1, d2, extent,
regions, spread; ``counts`` has one key per verdict, and ``amp_final_quantiles`` are quantiles
of amp_mean.

Writes a JSON summary (counts per class and the parameters of every non-flat member) and,
for the best candidates, their final stroboscopic profiles as .npz.

    python scripts/oscillon_search.py --device cuda:0 --members 16384 --periods 150
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from vibsand.cli import argtypes
from vibsand.scan import verdict
from vibsand.scan.space import latin_hypercube
from vibsand.scan.verdict import Thresholds
from vibsand.sim import machine
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble

#: periods at the end of the run the verdict looks at
K = 10


def classify(obs, status, length, radial):
    """Verdict names (M,) and metrics of `vibsand.scan.verdict.classify` over the last K periods."""
    thr = Thresholds(last=K)
    code, metrics = verdict.classify(obs[:, -min(K, obs.shape[1]):], status, length, thr, radial=radial)
    return np.array(verdict.VERDICTS, dtype=object)[code], metrics


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--members", type=argtypes.int_at_least(1), default=64)
    ap.add_argument("--periods", type=argtypes.int_at_least(1), default=40)
    ap.add_argument("--cells", type=argtypes.int_at_least(8), default=256)
    ap.add_argument("--geometry", type=argtypes.names_of("planar", "radial", empty=False), default="planar,radial")
    ap.add_argument("--length", type=argtypes.number_in(0, lo_open=True), default=40.0, help="planar L; the radial disk has radius L/2")
    ap.add_argument("--gamma-range", type=argtypes.interval(0), default="1.8,3.6", help="lo,hi of the sampled Gamma")
    ap.add_argument("--vary-hysteresis", action="store_true", help="also sample B1, eta, kappa over [0.5, 2] x paper")
    ap.add_argument("--seed", type=argtypes.int_at_least(0), default=0)
    ap.add_argument("--json", default="oscillon_search.json")
    ap.add_argument("--npz", default="oscillon_candidates.npz")
    args = ap.parse_args(argv)
    args.device = argtypes.require_device(ap, args.device)
    g_lo, g_hi = args.gamma_range
    rng = np.random.default_rng(args.seed)
    summary = dict(machine=machine.describe(args.device, argv=argv), args=vars(args), groups={})
    keep = {}
    for geo in args.geometry:
        m = args.members
        d = 7 if args.vary_hysteresis else 4
        u = latin_hypercube(rng, m, d)
        length = args.length if geo == "planar" else args.length / 2
        cols = {k: np.full(m, v) for k, v in PAPER_OSCILLON.items()}
        cols["gamma"] = g_lo + (g_hi - g_lo) * u[:, 0]
        cols["ic_amp"] = 0.2 + 4.8 * u[:, 1]
        cols["ic_width"] = 0.5 + 3.5 * u[:, 2]
        cols["ic_depth"] = 0.9 * u[:, 3]
        if args.vary_hysteresis:
            for j, name in enumerate(("B1", "eta", "kappa")):
                cols[name] = PAPER_OSCILLON[name] * 2.0 ** (2 * u[:, 4 + j] - 1)
        cols.update(length=np.full(m, length), noise=np.full(m, 0.01))
        pt = ParamTable(cols)
        eff = Effects.oscillon(geometry=geo, boundary="wall" if geo == "radial" else "periodic")
        t0 = time.perf_counter()
        ens = Ensemble(pt, effects=eff, n_cells=args.cells, device=args.device, ic="oscillon",
                       seeds=np.arange(m) + 1000 * args.seed)
        w = ens.run(args.periods, periods_per_launch=25)
        obs = w.obs
        wall = time.perf_counter() - t0
        names, stats = classify(obs, w.status, length, radial=geo == "radial")
        counts = {v: int(np.sum(names == v)) for v in verdict.VERDICTS}
        nonflat = np.flatnonzero(names != "flat")
        members = []
        for i in nonflat:
            members.append(dict(index=int(i), verdict=str(names[i]),
                                **{k: float(pt[k][i]) for k in ("gamma", "ic_amp", "ic_width", "ic_depth", "B1", "eta", "kappa")},
                                **{k: float(v[i]) for k, v in stats.items()}))
        summary["groups"][geo] = dict(counts=counts, wall_s=wall, steps=int(ens.total_steps.sum()),
                                      cells=args.cells, members=members[:2000],
                                      amp_final_quantiles=np.quantile(stats["amp_mean"], [0.5, 0.9, 0.99, 1.0]).tolist())
        h, v = ens.state()
        best = nonflat[np.argsort(-stats["amp_mean"][nonflat])][:16] if nonflat.size else np.array([], dtype=int)
        keep[f"{geo}_index"] = best
        keep[f"{geo}_h"] = h[best]
        keep[f"{geo}_obs"] = obs[best]
        print(f"{geo}: {counts} in {wall:.1f} s ({ens.total_steps.sum() * args.cells / wall:.3g} cell-updates/s)", flush=True)
    with open(args.json, "w") as fh:
        json.dump(summary, fh, indent=1)
    np.savez_compressed(args.npz, **keep)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
