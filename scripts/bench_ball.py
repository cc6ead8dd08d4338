#!/usr/bin/env python3
"""Benchmark: the ball's attractor for 10,000 Gammas on one CPU core (target: under 1 s).

    python3 scripts/bench_ball.py [N] [GAMMA_MIN GAMMA_MAX]

Prints the best of three timings for uniformly random Gammas, plus impact_speed (period-1 f).
"""
import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from vibsand import ball  # noqa: E402


def best_of(fn, k=3):
    t = []
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t)


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10000
    ranges = [(float(sys.argv[2]), float(sys.argv[3]))] if len(sys.argv) > 3 else [(0.0, 8.0), (2.0, 4.0), (3.3, 4.0), (6.0, 8.0)]
    ball.attractor(np.linspace(0.5, 8, 50))          # warm-up (envelope table)
    for lo, hi in ranges:
        g = np.random.default_rng(0).uniform(lo, hi, n)
        t = best_of(lambda: ball.attractor(g))
        at = ball.attractor(g)
        print(f"attractor     {n} Gammas in [{lo:g}, {hi:g}]: {t:.3f} s  "
              f"(periods up to {at.period.max()}, {int(at.chaotic.sum())} without a cycle <= 64 periods)")
    g = np.random.default_rng(0).uniform(0.0, 8.0, n)
    print(f"impact_speed  {n} Gammas in [0, 8]: {best_of(lambda: ball.impact_speed(g)):.3f} s")


if __name__ == "__main__":
    main()
