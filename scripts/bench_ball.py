#!/usr/bin/env python3
"""Benchmark: the inelastic ball's attractor (vibsand.theory.ball) for many Gammas on one CPU core.

Times ``ball.attractor`` (every flight of the attracting cycle, landings solved to rounding)
and ``ball.impact_speed`` (the period-1 f) for uniformly random Gammas, the best of
``--repeats`` timings; the target is 10,000 Gammas in under 1 s. The ball model is NumPy
code on the host, so ``--device`` takes only ``cpu``; BLAS and OpenMP are held to one thread.
Prints a table and writes JSON.

Examples:
    python3 scripts/bench_ball.py
    python3 scripts/bench_ball.py --gammas 100000 --gamma-range 3.3,4 --json ball.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from vibsand.cli import argtypes
from vibsand.sim import machine  # noqa: E402
from vibsand.theory import ball

DEFAULT_RANGES = [(0.0, 8.0), (2.0, 4.0), (3.3, 4.0), (6.0, 8.0)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu", choices=("cpu",), help="cpu only: the ball model is NumPy code")
    ap.add_argument("--gammas", type=argtypes.int_at_least(1), default=10000, help="Gammas per timing (default 10000)")
    ap.add_argument("--gamma-range", type=argtypes.interval(0.0, ball.GAMMA_MAX), default=None, metavar="LO,HI",
                    help=f"one range within [0, {ball.GAMMA_MAX:g}] (default: 0-8, 2-4, 3.3-4 and 6-8)")
    ap.add_argument("--repeats", type=argtypes.int_at_least(1), default=3, help="timings per row, the best kept (default 3)")
    ap.add_argument("--json", default="bench_ball.json", help="write the rows here (default bench_ball.json)")
    args = ap.parse_args(argv)
    n = args.gammas
    ranges = [args.gamma_range] if args.gamma_range else DEFAULT_RANGES
    ball.attractor(np.linspace(0.5, 8, 50))          # warm-up (envelope table)
    rows = []
    print(f"{'function':13s} {'Gammas':>8s} {'range':>10s} {'best s':>8s} {'Gammas/s':>10s} {'max period':>10s} "
          f"{'no cycle':>8s}")
    for lo, hi in ranges:
        g = np.random.default_rng(0).uniform(lo, hi, n)
        t = machine.best_of(lambda g=g: ball.attractor(g), args.repeats)
        at = ball.attractor(g)
        rows.append(dict(function="attractor", gammas=n, lo=lo, hi=hi, best_s=t, max_period=int(at.period.max()),
                         no_cycle=int(at.chaotic.sum())))
    g = np.random.default_rng(0).uniform(0.0, ball.GAMMA_MAX, n)
    rows.append(dict(function="impact_speed", gammas=n, lo=0.0, hi=ball.GAMMA_MAX,
                     best_s=machine.best_of(lambda: ball.impact_speed(g), args.repeats), max_period=1, no_cycle=0))
    for r in rows:
        print(f"{r['function']:13s} {r['gammas']:8d} {r['lo']:>4g}-{r['hi']:<5g} {r['best_s']:8.3f} "
              f"{r['gammas'] / r['best_s']:10.3g} {r['max_period']:10d} {r['no_cycle']:8d}")
    with open(args.json, "w") as f:
        json.dump(dict(machine=machine.describe(argv=argv), repeats=args.repeats, rows=rows), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
