#!/usr/bin/env python3
"""Benchmark: one Jacobian of the p-period map as one ensemble launch (vibsand.orbit.shoot.jacobian).

For the shipped radial oscillon (R = 20, N = 128 cells, n = 2N - 1 = 255 unknowns, float64,
p = 2 periods, every effect), times, best of --repeats, in one process:

    launch      the Jacobian as ONE launch of n + 1 = 256 members (what `vibsand shoot` does)
    separate    the same columns as n + 1 launches of one member each (no batching): --sample of
                them timed, scaled to n + 1
    numpy       the NumPy reference of the same discrete scheme (vibsand.sim.reference), --sample
                members timed, scaled to n + 1 (its members run one after another)

and prints a table and writes JSON. BLAS and OpenMP are held to one thread; the CPU kernels
run on one thread, so the numbers are for one core.

    python3 scripts/bench_shoot.py --json docs/bench_shoot.json [--device cuda:0]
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
from vibsand.io.states import load_state  # noqa: E402
from vibsand.orbit.shoot import Orbit, jacobian  # noqa: E402
from vibsand.sim import machine  # noqa: E402
from vibsand.sim.params import ParamTable  # noqa: E402
from vibsand.sim.reference import run_reference  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--repeats", type=argtypes.int_at_least(1), default=3)
    ap.add_argument("--sample", type=argtypes.int_at_least(1), default=4, help="members timed for the scaled rows")
    ap.add_argument("--json", default="bench_shoot.json")
    args = ap.parse_args(argv)
    args.device = argtypes.require_device(ap, args.device)
    st = load_state("radial-oscillon")
    orb = Orbit(st.params, st.effects, st.cells, periods=2, device=args.device)
    u = orb.pack(st.h, st.v)
    n = orb.size
    jacobian(orb, u)                                   # compile and warm up
    t_launch = machine.best_of(lambda: jacobian(orb, u), args.repeats)
    k = min(args.sample, n + 1)
    t_sep = machine.best_of(lambda: [orb.flow(u[None]) for _ in range(k)], args.repeats) * (n + 1) / k
    prm = ParamTable({name: np.full(k, x) for name, x in orb.params.items()})
    h, v = orb.unpack(np.repeat(u[None], k, 0))
    t_np = machine.best_of(lambda: run_reference(prm, effects=orb.effects, n_cells=orb.cells, initial=(h, v), periods=2),
                   1) * (n + 1) / k
    rows = [("launch", "one launch of n + 1 members", t_launch), ("separate", f"n + 1 one-member launches ({k} timed)", t_sep),
            ("numpy", f"NumPy reference, n + 1 members ({k} timed)", t_np)]
    mach = machine.describe(args.device, argv=argv)
    print(f"one Jacobian of the radial oscillon's 2-period map: N = {orb.cells}, n = {n}, float64, {args.device}")
    print(f"{'form':10s} {'what':44s} {'seconds':>9s} {'x launch':>9s}")
    for name, what, t in rows:
        print(f"{name:10s} {what:44s} {t:9.3f} {t / t_launch:9.1f}")
    print("machine:", mach.get("device_name") or mach.get("cpu_model"))
    with open(args.json, "w") as fh:
        json.dump(dict(machine=mach, cells=orb.cells, unknowns=n, periods=2, precision="float64",
                       rows=[dict(form=a, what=b, seconds=t, ratio_to_launch=t / t_launch) for a, b, t in rows]),
                  fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
